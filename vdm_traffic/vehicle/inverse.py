"""Inverse vehicle model: the controls that give a wanted motion (physics only; one vehicle, floats).

Longitudinal: the wheel force a wanted acceleration needs, from the model's own force terms
(design note section 2),
    F = m a + F_aero + F_roll + F_grade,
mapped to throttle through the full-load wheel force of the gear and the closed-throttle engine
drag, F_drive = u_t F_max(v, gear) - (1 - u_t) F_drag(v, gear), so u_t = (F + F_drag) / (F_max + F_drag);
a force below -F_drag (more than engine braking gives) maps to brake through the full-brake force
T_b / r_w: brake = (-F - F_drag) / (T_b / r_w). The friction limit is not applied: a demand
beyond it shows as a control above 1.
The dynamic bicycle adds the cornering drag of a steady turn, w F_yf sin(delta) (`cornering_drag`).
Lateral: the road-wheel angle for a yaw rate r at speed v. Kinematic bicycle (r = v tan(delta) / L):
    delta = atan(L r / v);
the dynamic bicycle adds the steady-state understeer of its linear tires (Rajamani ch. 3,
steady-state cornering: delta = L / R + K a_y, with a_y = v r):
    delta = atan(L r / v) + K v r,   K = m / L (l_r / C_f - l_f / C_r).
Below V_STEER_MIN the yaw rate says nothing about the steering (a car at rest turns its wheels
freely): the steer is 0 there.

Nothing here is clipped: a value outside the controls' range says the wanted motion is out of
reach (`model.ControlsSpec.clip` makes it applicable).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from typing import NamedTuple

from vdm_traffic.vehicle.backend import FloatOps
from vdm_traffic.vehicle.body import blend_weight
from vdm_traffic.vehicle.dynamics import engine_drag_force, max_drive_force
from vdm_traffic.vehicle.state import GRAVITY, Controls, ModelParams, Road

V_STEER_MIN = 0.5  # m/s: below this the inverse steer is 0


class Inverse(NamedTuple):
    """The controls giving a wanted acceleration and yaw rate at a speed, not clipped."""

    throttle: float  # >= 0; above 1 when the acceleration needs more than full load in this gear
    brake: float  # >= 0; above 1 when it needs more than full brake
    steer: float  # normalised (delta / max_steer_angle); outside [-1, 1] beyond the steering lock
    wheel_angle: float  # delta, rad
    force: float  # N, the wheel force needed: m a + F_aero + F_roll + F_grade (+ cornering drag; < 0: braking)

    @property
    def controls(self) -> Controls:
        return Controls(self.throttle, self.brake, self.steer)


def road_load(v: float, mp: ModelParams, road: Road) -> tuple[float, float, float]:
    """(F_aero, F_roll, F_grade) [N] at speed v: 0.5 rho A C_d v^2, f_r m g cos(alpha), m g sin(alpha)."""
    weight = mp.mass * GRAVITY
    return mp.aero * v * v, mp.rolling * weight * math.cos(road.grade), weight * math.sin(road.grade)


def required_force(v: float, accel: float, mp: ModelParams, road: Road) -> float:
    """Wheel force [N] giving `accel` at speed v: m a + F_aero + F_roll + F_grade (inverse model)."""
    f_aero, f_roll, f_grade = road_load(v, mp, road)
    return mp.mass * accel + f_aero + f_roll + f_grade


def pedals_for_force(force: float, v: float, gear: int, mp: ModelParams, drag: float | None = None,
                     full: float | None = None) -> tuple[float, float]:
    """(throttle, brake) giving wheel force `force` [N] at speed v in `gear`, not yet clipped to 1:
    through the full-load wheel force and the engine drag, or the full-brake force (throttle 1 when no
    drive force exists). drag, full: F_drag and F_max [N] if the caller has them (`engine_drag_force`,
    `max_drive_force`, or both from `pedal_forces`)."""
    if drag is None:
        drag = engine_drag_force(v, gear, mp, FloatOps)
    if force >= -drag:
        span = (max_drive_force(v, gear, mp, FloatOps) if full is None else full) + drag
        return ((force + drag) / span if span > 0.0 else 1.0), 0.0
    return 0.0, (-force - drag) / mp.brake_force


class PedalMap(NamedTuple):
    """One vehicle's longitudinal inverse model as plain floats and per-gear tuples (`pedal_map`), for a
    caller that maps a force to pedals every control period (`pedal_forces`, the driver): the operands of
    `required_force`, `engine_drag_force` and `max_drive_force` with their parameter-only products done
    once, in the order those functions compute them (so the same numbers, bit for bit)."""

    mass: float  # kg
    aero: float  # 0.5 rho A C_d, N s^2/m^2
    rolling_weight: float  # f_r m g, N (road_load's first product)
    weight: float  # m g, N
    ratios: tuple[float, ...]  # total ratio per gear
    drag_gain: tuple[float, ...]  # per gear: drag ratio / (eta r_w), 1/m (engine_drag_force's factor)
    drive_gain: tuple[float, ...]  # per gear: eta G / r_w, 1/m (max_drive_force's factor)
    wheel_radius: float  # m
    drag_omega: tuple[float, ...]  # the closed-throttle drag table (ModelParams)
    drag_table: tuple[float, ...]
    drag_slope: tuple[float, ...]
    torque_omega: tuple[float, ...]  # the full-load torque table (ModelParams)
    torque_table: tuple[float, ...]
    torque_slope: tuple[float, ...]
    brake_force: float  # N at full brake


def pedal_map(mp: ModelParams) -> PedalMap:
    """The `PedalMap` of one vehicle (float parameters)."""
    weight = mp.mass * GRAVITY
    eta_rw = mp.efficiency * mp.wheel_radius
    return PedalMap(mp.mass, mp.aero, mp.rolling * weight, weight, tuple(mp.ratios),
                    tuple(d / eta_rw for d in mp.drag_ratios),
                    tuple(mp.efficiency * g / mp.wheel_radius for g in mp.ratios), mp.wheel_radius,
                    tuple(mp.drag_omega), tuple(mp.drag_table), tuple(mp.drag_slope), tuple(mp.torque_omega),
                    tuple(mp.torque_table), tuple(mp.torque_slope), mp.brake_force)


def pedal_forces(v: float, accel: float, gear: int, grade: float, pm: PedalMap) -> tuple[float, float, float]:
    """(F, F_drag, F_max) [N] at speed v [m/s] in `gear` on `grade` [rad]: `required_force(v, accel)`,
    `engine_drag_force(v, gear)` and `max_drive_force(v, gear)` (FloatOps) in one call, the same operations
    in the same order (the table look-ups of FloatOps.interp inline)."""
    (mass, aero, rolling_weight, weight, ratios, drag_gain, drive_gain, rw, d_w, d_t, d_s, t_w, t_t, t_s,
     _) = pm
    force = mass * accel + aero * v * v + rolling_weight * math.cos(grade) + weight * math.sin(grade)
    ratio = ratios[gear]
    omega = ratio * v / rw
    i = bisect_right(d_w, omega) - 1
    drag = drag_gain[gear] * (d_t[i] + d_s[i] * (omega - d_w[i]))
    i = bisect_right(t_w, omega) - 1
    return force, drag, drive_gain[gear] * (t_t[i] + t_s[i] * (omega - t_w[i]))


def understeer_gradient(mp: ModelParams) -> float:
    """K = m/L (l_r/C_f - l_f/C_r) [rad/(m/s^2)] of the linear model."""
    return mp.mass / mp.wheelbase * (mp.lr / mp.c_front - mp.lf / mp.c_rear)


def wheel_angle_for_yaw_rate(v: float, yaw_rate: float, mp: ModelParams, understeer: float = 0.0) -> float:
    """Road-wheel angle delta [rad] giving yaw rate r [rad/s] at speed v [m/s]: atan(L r / v) (+ K v r
    with the understeer gradient K, for the dynamic bicycle); 0 below V_STEER_MIN."""
    if not v > V_STEER_MIN:
        return 0.0
    delta = math.atan(mp.wheelbase * yaw_rate / v)
    return delta + understeer * v * yaw_rate if understeer else delta


def cornering_drag(v: float, yaw_rate: float, delta: float, mp: ModelParams) -> float:
    """The dynamic bicycle's cornering drag [N] in a steady turn at v [m/s], yaw rate [rad/s] and road-wheel
    angle delta [rad]: w F_yf sin(delta), with the steady front axle force F_yf = m v r l_r / L (the yaw
    moment balance l_f F_yf = l_r F_yr with m v r = F_yf + F_yr) and w the model's low-speed blend weight."""
    w = blend_weight(v, mp.blend_speed, 1.0 / mp.blend_width, math.tanh)  # (the kernel's inv_blend_width)
    return w * mp.mass * v * yaw_rate * mp.lr / mp.wheelbase * math.sin(delta)


def inverse(mp: ModelParams, speed: float, accel: float, yaw_rate: float, road: Road, gear: int,
            understeer: float = 0.0, dynamic: bool = False) -> Inverse:
    """The controls giving body acceleration `accel` [m/s^2] and yaw rate [rad/s] at `speed` [m/s]
    in `gear` on `road`; understeer: K [rad/(m/s^2)] of the model's steady state (0: kinematic);
    dynamic: the force includes the dynamic bicycle's cornering drag (`cornering_drag`)."""
    delta = wheel_angle_for_yaw_rate(speed, yaw_rate, mp, understeer)
    force = required_force(speed, accel, mp, road)
    if dynamic:
        force += cornering_drag(speed, yaw_rate, delta, mp)
    throttle, brake = pedals_for_force(force, speed, gear, mp)
    return Inverse(throttle, brake, delta / mp.max_steer, delta, force)
