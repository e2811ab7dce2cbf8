"""The speed the reference path allows: a comfortable lateral acceleration that falls with
speed, and comfortable braking into curves.

Drivers accept less lateral acceleration the faster they go: the envelope of naturalistic and
test-track driving falls roughly linearly with speed (Reymond et al. 2001, "Role of lateral
acceleration in curve driving", Human Factors 43(3); Bosetti, Da Lio, Saroldi 2014, "On the
human control of vehicles: an experimental study of acceleration", European Transport Research
Review 6). Here: `curve_lateral_accel` (4 m/s^2) up to `curve_speed_low` (14 m/s, 50 km/h),
falling linearly to `curve_lateral_accel_high` (2 m/s^2) at `curve_speed_high` (33.3 m/s,
120 km/h), constant beyond. Braking into curves at `curve_decel` (2.5 m/s^2, a comfortable
service braking; never more than the vType's decel) is a backward pass over the path.
"""

from __future__ import annotations

import math

import numpy as np


def comfortable_lateral_accel(v, a_low: float, a_high: float, v_low: float, v_high: float):
    """a_y [m/s^2] drivers accept at speed v [m/s] (scalar or array)."""
    f = np.clip((np.asarray(v, float) - v_low) / max(v_high - v_low, 1e-9), 0.0, 1.0)
    return a_low + f * (a_high - a_low)


def curve_speed(kappa: np.ndarray, a_low: float, a_high: float, v_low: float, v_high: float) -> np.ndarray:
    """Highest v with v^2 |kappa| <= a_y(v) per node (a_y falling linearly between v_low and v_high)."""
    k = np.maximum(np.abs(np.asarray(kappa, float)), 1e-9)
    v = np.sqrt(a_low / k)  # where a_y(v) = a_low
    slope = (a_low - a_high) / max(v_high - v_low, 1e-9)
    # in the linear part: k v^2 + slope v - (a_low + slope v_low) = 0
    c = a_low + slope * v_low
    v_lin = (-slope + np.sqrt(slope * slope + 4.0 * k * c)) / (2.0 * k)
    v = np.where(v > v_low, v_lin, v)
    v = np.where(v > v_high, np.sqrt(a_high / k), v)
    return v


def cog_curvature(kappa, cog_to_front: float, lr: float):
    """Curvature [1/m] of the CoG's circle when the front bumper drives a circle of curvature kappa:
    at low speed the car turns about a point on the rear axle's line, so with the bumper
    lr + d ahead of the rear axle and the CoG lr ahead of it (d = cog_to_front),
    R_cog^2 = R^2 - d^2 - 2 lr d (Rajamani 2.1, the kinematic bicycle's geometry). At R = 7 m the
    CoG turns 15 % tighter than the line the bumper follows; capped at 2x (a line tighter than the
    car can follow)."""
    k2 = kappa * kappa * (cog_to_front * cog_to_front + 2.0 * lr * cog_to_front)
    room = np.maximum(1.0 - k2, 0.25) if isinstance(kappa, np.ndarray) else max(1.0 - k2, 0.25)  # floats: no numpy call
    return kappa * room ** -0.5


def full_lock_curvature(wheelbase: float, max_steer: float) -> float:
    """Curvature [1/m] of the tightest turn the car drives, as yaw rate per forward speed: at full lock
    delta_max it turns about a point on the rear axle's line at R = L / tan(delta_max) (kinematic
    bicycle, Rajamani 2.1; at speed understeer only widens it), and the CoG's lateral acceleration in
    the body frame is then r vx = vx^2 tan(delta_max) / L. A lane drawn tighter (netconvert's junction
    turns, R 1-4 m) is planned for this turn, not for the drawing: no more is realised."""
    return math.tan(max_steer) / wheelbase


def drivable_curvature(kappa: np.ndarray, cog_to_front: float, lr: float, max_curvature: float) -> np.ndarray:
    """|curvature| [1/m] the CoG drives where the front bumper follows a line of curvature kappa: the
    CoG's circle (cog_curvature), capped at the full-lock circle (full_lock_curvature)."""
    return np.minimum(np.abs(cog_curvature(np.asarray(kappa, float), cog_to_front, lr)), max_curvature)


def turn_speed(yaw_rate: float, v: float, vy: float, accel: float, a_low: float, a_high: float, v_low: float,
               v_high: float) -> float:
    """Highest speed [m/s] at which the circle the car turns now (curvature |r| / v) gives no more than
    a_y(v) while it accelerates at up to `accel` (floats, per step; inf when not turning).

    Off its line - out of a lane drawn tighter than full lock, steering back at lock - the car turns
    tighter than its path says, and the profile alone would let it accelerate there. The CoG's
    lateral acceleration is vy' + r vx (body frame); at the (kinematic) sideslip of a tight turn
    vy = vx tan(beta), so accelerating adds tan(beta) ax to it (at full lock tan(beta) = lr tan(delta)
    / L ~ 0.4: +0.8 m/s^2 at 2 m/s^2): the allowance is a_y - |vy / vx| accel."""
    r = yaw_rate if yaw_rate >= 0.0 else -yaw_rate
    if r * v < 1e-3:
        return math.inf
    f = (v - v_low) / max(v_high - v_low, 1e-9)
    a_y = a_low + (0.0 if f < 0.0 else 1.0 if f > 1.0 else f) * (a_high - a_low)
    a_y = max(a_y - abs(vy) / v * accel, 0.5 * a_y)
    return math.sqrt(a_y * v / r)


def body_window_min(v: np.ndarray, ds: float, length: float) -> np.ndarray:
    """Lowest allowed speed within +-length/2 around each node (the car's body spans it; ripples of
    the path's curvature do not reach the speed as pulses)."""
    k = max(int(round(0.5 * length / ds)), 0)
    out = np.asarray(v, float).copy()
    for j in range(1, k + 1):
        out[:-j] = np.minimum(out[:-j], v[j:])
        out[j:] = np.minimum(out[j:], v[:-j])
    return out


def accelerating_profile(v: np.ndarray, ds: float, accel: float) -> np.ndarray:
    """v_j^2 <= v_i^2 + 2 accel (s_j - s_i) for j >= i: no more than `accel` out of a curve or
    between two (a driver does not speed up for a few metres between corners)."""
    v2 = np.asarray(v, float) ** 2
    ramp = 2.0 * accel * ds * np.arange(v2.size)
    return np.sqrt(np.maximum(np.minimum.accumulate(v2 - ramp) + ramp, 0.0))


def braking_profile(v_allowed: np.ndarray, ds: float, decel: float) -> np.ndarray:
    """v_i^2 <= v_j^2 + 2 decel (s_j - s_i) for all j >= i: reach every node's speed by braking at decel."""
    v2 = np.asarray(v_allowed, float) ** 2
    ramp = 2.0 * decel * ds * np.arange(v2.size)
    return np.sqrt(np.maximum(np.minimum.accumulate((v2 + ramp)[::-1])[::-1] - ramp, 0.0))
