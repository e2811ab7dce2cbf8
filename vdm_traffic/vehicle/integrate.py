"""Integration of the bicycle model over one outer (SUMO) step with fixed substeps.

Per substep h (<= max_substep, default 10 ms):
- gear: automatic shift schedule;
- lateral (v_y, r): linearly implicit trapezoidal rule, x1 = x0 + (I - h/2 J)^-1 h f(x0),
  with J the analytic lateral Jacobian. A-stable: the stiff low-speed eigenvalues
  (~ -(C_f + C_r)/(m v_x)) cannot explode; second order for the linear tire model;
- longitudinal v_x: explicit Euler, clamped at 0 (brake and rolling resistance stop the
  car, they never push it backwards); at rest v_y and r are zero;
- pose: trapezoidal on yaw, midpoint velocities and heading for x, y.
One derivative evaluation per substep. The outer step only sets how many substeps are
taken, so any step from 0.01 s to 1 s gives the same physics up to integration error.
Controls and road are held over the outer step.
"""

from __future__ import annotations

import math

from vdm_traffic.vehicle.backend import ops_for
from vdm_traffic.vehicle.dynamics import V_REST, forces_of, make_rates, step_constants
from vdm_traffic.vehicle.state import Controls, Forces, ModelParams, Road, VehicleState

DEFAULT_MAX_SUBSTEP = 0.01  # s


def substeps(dt: float, max_substep: float = DEFAULT_MAX_SUBSTEP) -> int:
    """Number of equal substeps of at most max_substep covering dt."""
    if not dt > 0.0:
        raise ValueError(f"step must be > 0 s, got {dt}")
    return max(1, math.ceil(dt / max_substep - 1e-9))


def step(
    state: VehicleState,
    controls: Controls,
    params: ModelParams,
    road: Road,
    dt: float,
    max_substep: float = DEFAULT_MAX_SUBSTEP,
    kinematic: bool = False,
) -> tuple[VehicleState, Forces]:
    """Advance `state` by dt seconds; returns the new state and the forces of the last substep."""
    xp = ops_for(state.vx)
    cos, sin, maximum = xp.cos, xp.sin, xp.maximum
    n = substeps(dt, max_substep)
    h = dt / n
    half = 0.5 * h
    k = step_constants(controls, params, road, xp, kinematic)
    rates = make_rates(params, k, xp)
    x, y, yaw, vx, vy, r, gear = state
    for _ in range(n):
        out = rates(vx, vy, r, gear)
        dvx, dvy, dr, j11, j12, j21, j22, next_gear = out[:8]
        # (I - h/2 J) d = h f, solved in closed form (2x2)
        a11, a22 = 1.0 - half * j11, 1.0 - half * j22
        a12, a21 = half * j12, half * j21  # off-diagonals with their sign flipped
        inv_det = h / (a11 * a22 - a12 * a21)
        vy1 = vy + (a22 * dvy + a12 * dr) * inv_det
        r1 = r + (a11 * dr + a21 * dvy) * inv_det
        vx1 = maximum(vx + h * dvx, 0.0)
        moving = vx1 > V_REST  # a car standing on its tires neither slides nor turns
        vy1, r1 = vy1 * moving, r1 * moving
        yaw1 = yaw + half * (r + r1)
        heading = 0.5 * (yaw + yaw1)
        c, sn = cos(heading), sin(heading)
        u, v = vx + vx1, vy + vy1
        x = x + half * (u * c - v * sn)
        y = y + half * (u * sn + v * c)
        r0, vx0, vy0 = r, vx, vy
        yaw, vx, vy, r, gear = yaw1, vx1, vy1, r1, next_gear
    return VehicleState(x, y, yaw, vx, vy, r, gear), forces_of(out, k, params, r0, vx0, vy0, xp)
