"""Lateral control: Stanley path tracking at the front axle with curvature feedforward.

Hoffmann et al. (2007), "Autonomous automobile trajectory tracking for off-road driving",
eq. (1): delta = psi_e + atan(k e_fa / v), plus feedforward atan(L kappa), yaw-rate damping
and a small integral on the offset that removes the understeer-induced steady offset.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from pydantic import BaseModel, ConfigDict, Field

from vdm_traffic.vehicle.state import ModelParams


_new_tuple = tuple.__new__  # what a NamedTuple's own __new__ calls, without its Python frame


class LateralGains(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    k_offset: float = Field(2.5, ge=0, description="Stanley gain on the tracked point's offset, 1/s")
    k_heading: float = Field(1.0, ge=0, description="gain on the heading error")
    k_yaw_damping: float = Field(0.05, ge=0, description="yaw-rate damping, s (delta -= k (r - v kappa))")
    k_integral: float = Field(0.02, ge=0, description="integral gain on the offset, rad/(m s) (small: the feedforward is exact for the linear model)")
    integral_limit: float = Field(0.05, gt=0, description="bound of the integral term, rad")
    integral_zone: float = Field(0.3, gt=0, description="integrate only while |offset| is below this, m")
    soft_speed: float = Field(1.0, gt=0, description="softening speed in atan(k e / (v + v_s)), m/s")


class LateralCommand(NamedTuple):
    steer: float  # [-1, 1]
    integral: float  # integral of the offset, m s


def lateral_command(
    offset: float,
    heading_error: float,
    curvature: float,
    v: float,
    yaw_rate: float,
    integral: float,
    dt: float,
    mp: ModelParams,
    gains: LateralGains,
    understeer_gradient: float = 0.0,
    point_ahead: float | None = None,
    constants: "LateralConstants | None" = None,
) -> LateralCommand:
    """Normalised steer for the offset of a tracked point `point_ahead` m ahead of the CoG
    (default: the front axle) [m, + = left of the path], heading error
    [rad, vehicle minus path, + = CCW], path curvature [1/m, + = left turn] at speed v [m/s].

    Feedforward: the steady-state steer of the linear model, delta = L kappa + K v^2 kappa
    (K the understeer gradient, rad/(m/s^2); 0 gives the kinematic atan(L kappa)). With the
    tracked point (d ahead of the CoG) on the path in steady cornering the body is not tangent
    to it: the point moves at (v_y + d r)/v_x to the body axis, so the heading error is
    -kappa (l_r + d - m l_f v^2 / (L C_r)) (Rajamani 2.27-2.28 with the steady axle forces);
    the heading feedback acts on the deviation from that, not on the raw error. `constants`:
    `lateral_constants(gains, mp, understeer_gradient, point_ahead)`, computed once by a caller that
    steers the same vehicle with the same gains every period (else here, per call)."""
    (k_integral, limit, rear_slip, lr_plus_d, wheelbase, k_heading, k_offset, soft_speed, k_yaw_damping,
     max_steer, integral_zone) = (lateral_constants(gains, mp, understeer_gradient, point_ahead)
                                  if constants is None else constants)
    integral_term = k_integral * integral  # clip() inline: once per control step
    integral_term = -limit if integral_term < -limit else limit if integral_term > limit else integral_term
    steady_heading_error = -curvature * (lr_plus_d - rear_slip * v * v)
    delta = (
        math.atan(wheelbase * curvature)
        + understeer_gradient * v * v * curvature
        - k_heading * (heading_error - steady_heading_error)
        - math.atan(k_offset * offset / (abs(v) + soft_speed))
        - k_yaw_damping * (yaw_rate - v * curvature)
        - integral_term
    )
    steer = delta / max_steer
    if -1.0 < steer < 1.0 and v > soft_speed and abs(offset) < integral_zone:
        integral += offset * dt
    return _new_tuple(LateralCommand, (-1.0 if steer < -1.0 else 1.0 if steer > 1.0 else steer, integral))


class LateralConstants(NamedTuple):
    """What `lateral_command` reads from its gains and the vehicle (a pydantic field read costs ~440
    instructions and a NamedTuple field ~220 in CPython 3.11, 17 of them per control period otherwise;
    these are unpacked at once). l_r + d is the first sum of l_r + d - s v^2: the same number."""

    k_integral: float  # rad/(m s)
    integral_limit: float  # rad
    rear_slip: float  # m l_f / (L C_r), s^2/m (0 without understeer feedforward)
    lr_plus_d: float  # m, rear axle to the tracked point
    wheelbase: float  # m
    k_heading: float
    k_offset: float  # 1/s
    soft_speed: float  # m/s
    k_yaw_damping: float  # s
    max_steer: float  # rad
    integral_zone: float  # m


def lateral_constants(gains: LateralGains, mp: ModelParams, understeer_gradient: float = 0.0,
                      point_ahead: float | None = None) -> LateralConstants:
    """`lateral_command`'s constants for these gains and this vehicle (point_ahead None: the front axle)."""
    rear_slip = mp.mass * mp.lf / (mp.wheelbase * mp.c_rear) if understeer_gradient else 0.0
    d = mp.lf if point_ahead is None else point_ahead
    return LateralConstants(gains.k_integral, gains.integral_limit, rear_slip, mp.lr + d, mp.wheelbase,
                            gains.k_heading, gains.k_offset, gains.soft_speed, gains.k_yaw_damping, mp.max_steer,
                            gains.integral_zone)
