"""Limit manoeuvres at constant speed or on a circle, no SUMO needed: ramp steer and braking in a turn.

- `ramp_steer`: ISO 4138 constant-speed variable-steer method (the steer rises slowly at a held
  speed until the limit): the handling diagram, the understeer gradient from its linear part,
  the maximum lateral acceleration.
- `brake_in_turn`: ISO 7975 open-loop braking in a turn: a steady circle, then a brake step with
  the steer held; the figures at t_n = 1 s after brake onset against the steady values.

The model is used only through its public interface (`maneuvers.simulate`, `ModelParams`), so
the manoeuvres run unchanged with every tire model. Tables have the columns of
`schema.MANEUVER_COLUMNS`; units SI, angles rad (summaries also give deg where the standards do).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vdm_traffic.driver.lateral import LateralGains, lateral_command
from vdm_traffic.errors import InputError
from vdm_traffic.maneuvers import ManeuverResult, _check_positive, _speed_holder, _start, simulate
from vdm_traffic.vehicle.inverse import cornering_drag, understeer_gradient, wheel_angle_for_yaw_rate
from vdm_traffic.vehicle.state import GRAVITY, Controls, ModelParams, Road, VehicleState, without_engine_drag

DEG_PER_G = math.degrees(1.0) * GRAVITY  # rad/(m/s^2) -> deg/g
FIT_MAX_LATERAL = 4.0  # m/s^2: the linear range of the ramp-steer fit ends here (or at half the maximum)
TRANSIENT = 0.5  # s: the fit starts at least this long after the ramp, and TRANSIENT_TAUS lateral time constants
TRANSIENT_TAUS = 6.0  # e^-6: the ramp's start transient is gone to 0.25 %
MIN_FIT_POINTS = 10
PLATEAU_TIME = 1.0  # s without a new maximum of a_y (by PLATEAU_GAIN) while the steer rises: the limit
PLATEAU_GAIN = 0.005  # relative rise of a_y that counts as still rising
PAST_PEAK = 0.9  # a_y below this fraction of its maximum: past the limit
SPIN_SIDESLIP = 0.25  # rad (14 deg) of body sideslip: the yaw motion has diverged
SPIN_YAW_RATIO = 1.5  # r v_x above this multiple of the peak a_y: yaw rate diverging


def closed_form_understeer(mp: ModelParams) -> float:
    """K = m / L (l_r / C_f - l_f / C_r) [rad/(m/s^2)] of linear tires, axle stiffnesses (Rajamani eq. 3.15)."""
    return mp.mass / mp.wheelbase * (mp.lr / mp.c_front - mp.lf / mp.c_rear)


def lateral_time_constant(mp: ModelParams, speed: float) -> float:
    """1 / (zeta w_n) [s] of the linear lateral dynamics at `speed` (DESIGN.md section 2:
    2 zeta w_n = (C_f + C_r) / (m u) + (C_f l_f^2 + C_r l_r^2) / (I_z u)): the decay time of transients."""
    two_zeta_wn = ((mp.c_front + mp.c_rear) / mp.mass + (mp.c_front * mp.lf ** 2 + mp.c_rear * mp.lr ** 2)
                   / mp.inertia_z) / speed
    return 2.0 / two_zeta_wn


def ramp_steer(mp: ModelParams, speed: float, steer_rate_deg: float = 1.0, dt: float = 0.01, road: Road = Road(),
               t_start: float = 1.0, left: bool = True) -> ManeuverResult:
    """ISO 4138 constant speed, variable steer: the road-wheel angle rises at `steer_rate_deg` [deg/s]
    from t_start at `speed` [m/s] (held by the speed controller) until the limit: a_y stops rising
    (no new maximum for PLATEAU_TIME, or below PAST_PEAK of it), the yaw rate diverges (sideslip
    beyond SPIN_SIDESLIP, or r v_x beyond SPIN_YAW_RATIO x the peak a_y), or the steering lock.

    Understeer gradient: least-squares fit delta - L / R = K a_y + c over the linear part
    (from max(TRANSIENT, TRANSIENT_TAUS / (zeta w_n)) after the ramp's start up to
    |a_y| = min(FIT_MAX_LATERAL, max |a_y| / 2)), with R = v_x / r the
    radius actually driven (Rajamani eq. 3.15, delta = L / R + K a_y). The constant c takes up the
    lag of a steady ramp, so for linear tires the fit returns K exactly."""
    _check_positive(speed=speed, steer_rate=steer_rate_deg, dt=dt)
    sign = 1.0 if left else -1.0
    rate = math.radians(steer_rate_deg) / mp.max_steer  # normalised steer per s
    pedals = _speed_holder(speed, mp, road, dt)
    peak = {"ay": 0.0, "t": 0.0, "reason": "steering lock"}

    def driver(t: float, s: VehicleState) -> Controls:
        return Controls(*pedals(s), sign * min(max(t - t_start, 0.0) * rate, 1.0))

    def limit(t: float, s: VehicleState) -> bool:
        ay = sign * s.vx * s.yaw_rate  # the steady a_y; the table has the measured one
        if ay > peak["ay"] * (1.0 + PLATEAU_GAIN):
            peak["ay"], peak["t"] = ay, t
        beta = math.atan2(s.vy, max(s.vx, 0.1))
        if abs(beta) > SPIN_SIDESLIP or (peak["ay"] > 1.0 and ay > SPIN_YAW_RATIO * peak["ay"] * 1.0001
                                          and t - peak["t"] > 0.2):
            peak["reason"] = "yaw rate diverged"
            return True
        if t > t_start + 1.0 and peak["ay"] > 0.5 and (t - peak["t"] > PLATEAU_TIME or ay < PAST_PEAK * peak["ay"]):
            peak["reason"] = "lateral acceleration stopped rising"
            return True
        return (t - t_start) * rate >= 1.0 + 0.5 * rate  # half a second at the lock

    duration = t_start + 1.0 / rate + 0.5 + 2 * dt
    tab = simulate(mp, _start(speed, mp), driver, duration, dt, road, stop=limit)
    return ManeuverResult("ramp-steer", tab, _ramp_summary(tab, mp, speed, steer_rate_deg, t_start, sign,
                                                           peak["reason"]))


def _ramp_summary(tab: dict[str, np.ndarray], mp: ModelParams, speed: float, rate_deg: float, t_start: float,
                  sign: float, reason: str) -> dict[str, Any]:
    t, ay, delta = tab["t"], sign * tab["ay"], sign * tab["delta"]
    r, vx = sign * tab["yaw_rate"], tab["vx"]
    i_max = int(np.argmax(ay))
    ay_max = float(ay[i_max])
    fit_top = min(FIT_MAX_LATERAL, 0.5 * ay_max)
    settle = max(TRANSIENT, TRANSIENT_TAUS * lateral_time_constant(mp, speed))
    use = (t >= t_start + settle) & (ay <= fit_top) & (np.arange(len(t)) <= i_max)
    ackermann = mp.wheelbase * r / np.maximum(vx, 0.1)  # L / R with R = v_x / r
    if use.sum() >= MIN_FIT_POINTS:
        k = float(np.polyfit(ay[use], (delta - ackermann)[use], 1)[0])
        fit = "ok"
    else:  # e.g. an oversteering car above its critical speed diverges at once: the limit is the finding
        k = math.nan
        fit = (f"not fitted: a_y passed {fit_top:.2f} m/s^2 (the end of the linear range) before the start transient "
               f"had gone ({settle:.2f} s); lower --steer-rate, unless the car has no steady state at this speed "
               "(oversteer above its critical speed)")
    beta = np.arctan2(sign * tab["vy"], np.maximum(vx, 0.1))
    diagram = []
    for level in np.arange(1.0, ay_max, 1.0):  # the handling diagram at whole m/s^2, rising branch
        j = int(np.argmax(ay[: i_max + 1] >= level))
        diagram.append({"ay_mps2": float(level), "delta_deg": math.degrees(delta[j]),
                        "ackermann_deg": math.degrees(ackermann[j]),
                        "understeer_deg": math.degrees(delta[j] - ackermann[j]), "sideslip_deg": math.degrees(beta[j])})
    return {
        "speed_mps": speed,
        "steer_rate_deg_per_s": rate_deg,
        "understeer_gradient_deg_per_g": k * DEG_PER_G,
        "understeer_gradient_rad_per_mps2": k,
        "understeer_fit": fit,
        "understeer_gradient_linear_tires_deg_per_g": closed_form_understeer(mp) * DEG_PER_G,
        "fit_lateral_acceleration_range_mps2": [float(np.min(ay[use])), float(np.max(ay[use]))] if use.any() else [],
        "max_lateral_acceleration_mps2": ay_max,
        "max_lateral_acceleration_g": ay_max / GRAVITY,
        "road_wheel_angle_at_max_lateral_deg": math.degrees(delta[i_max]),
        "steer_at_max_lateral": float(sign * tab["steer"][i_max]),
        "road_wheel_angle_at_end_deg": math.degrees(delta[-1]),
        "limit": reason,
        "end_time_s": float(t[-1]),
        "handling_diagram": diagram,
    }


def brake_pedal_for(mp: ModelParams, speed: float, decel: float, road: Road = Road(), yaw_rate: float = 0.0) -> float:
    """The brake pedal whose force plus rolling resistance, drag and the cornering drag of a steady turn at
    `yaw_rate` [rad/s] gives `decel` [m/s^2] at `speed` on the flat: u_b = (m a - F_aero - F_roll - F_c) /
    (T_b / r_w) (F_c: `inverse.cornering_drag` at the linear tires' steady steer), not clipped."""
    f_roll = mp.rolling * mp.mass * GRAVITY * math.cos(road.grade)
    f_turn = cornering_drag(speed, yaw_rate, wheel_angle_for_yaw_rate(speed, yaw_rate, mp, understeer_gradient(mp)), mp)
    return (mp.mass * decel - mp.aero * speed * speed - f_roll - f_turn) / mp.brake_force


def brake_in_turn(mp: ModelParams, radius: float = 100.0, lateral_accel: float = 5.0, decel: float | None = 4.0,
                  brake: float | None = None, dt: float = 0.01, road: Road = Road(), settle_time: float = 10.0,
                  t_n: float = 1.0, after: float = 3.0) -> ManeuverResult:
    """ISO 7975 braking in a turn: drive the circle of `radius` [m] (left) at v0 = sqrt(a_y0 R) for
    `settle_time`, then release the throttle and hold the brake pedal (`brake` in [0, 1], or the
    pedal giving `decel` [m/s^2] at v0), the steer held at its steady value; `after` s of braking.
    Driven without engine braking (the clutch disengaged at brake onset): the pedal alone sets the
    deceleration."""
    _check_positive(radius=radius, lateral_accel=lateral_accel, dt=dt, settle_time=settle_time)
    mp = without_engine_drag(mp)
    v0 = math.sqrt(lateral_accel * radius)
    if brake is None:
        if decel is None or not decel > 0:
            raise InputError(f"--decel must be > 0, got {decel}")
        brake = brake_pedal_for(mp, v0, decel, road, v0 / radius)
        if not 0.0 < brake <= 1.0:
            raise InputError(f"--decel {decel} m/s^2 at {v0:.2f} m/s needs brake pedal {brake:.3f}, outside (0, 1]")
    elif not 0.0 < brake <= 1.0:
        raise InputError(f"--brake must be in (0, 1], got {brake}")
    pedals = _speed_holder(v0, mp, road, dt)
    gains, held = LateralGains(), {"integral": 0.0, "steers": [], "steer": None}

    def driver(t: float, s: VehicleState) -> Controls:
        if t >= settle_time - 1e-9:  # brake onset: throttle off, pedal on, steer held
            if held["steer"] is None:
                held["steer"] = float(np.mean(held["steers"][-int(round(1.0 / dt)):]))
            return Controls(0.0, brake, held["steer"])
        fx, fy = s.x + mp.lf * math.cos(s.yaw), s.y + mp.lf * math.sin(s.yaw)  # front axle
        dx, dy = fx, fy - radius
        offset = radius - math.hypot(dx, dy)  # + = inside the circle = left of the path
        heading_error = (s.yaw - math.atan2(dy, dx) - 0.5 * math.pi + math.pi) % (2.0 * math.pi) - math.pi
        cmd = lateral_command(offset, heading_error, 1.0 / radius, s.vx, s.yaw_rate, held["integral"], dt, mp, gains)
        held["integral"] = cmd.integral
        held["steers"].append(cmd.steer)
        return Controls(*pedals(s), cmd.steer)

    tab = simulate(mp, _start(v0, mp), driver, settle_time + max(after, t_n + dt), dt, road,
                   stop=lambda t, s: t > settle_time and s.vx < 0.5)
    return ManeuverResult("brake-in-turn", tab, _brake_turn_summary(tab, radius, settle_time, t_n, brake, lateral_accel))


def _brake_turn_summary(tab: dict[str, np.ndarray], radius: float, t_b: float, t_n: float, brake: float,
                        lateral_accel: float) -> dict[str, Any]:
    t = tab["t"]
    i_b = int(np.searchsorted(t, t_b - 1e-9))
    steady = (t >= t_b - 1.0) & (t < t_b - 1e-9)
    r0, ay0, v0 = (float(np.mean(tab[k][steady])) for k in ("yaw_rate", "ay", "vx"))
    path_radius = float(np.mean(tab["vx"][steady] / tab["yaw_rate"][steady]))  # R = v_x / r driven
    offset = radius - np.hypot(tab["x"], tab["y"] - radius)
    if abs(path_radius - radius) > 0.05 * radius or abs(ay0 - lateral_accel) > 0.1 * lateral_accel:
        raise InputError(f"brake-in-turn: the circle of {radius} m at {lateral_accel} m/s^2 could not be held "
                         f"(driven radius {path_radius:.1f} m, a_y {ay0:.2f} m/s^2): beyond the tires' grip?")
    t_end = t_b + t_n
    if t[-1] < t_end:
        raise InputError(f"brake-in-turn: the car stopped {t[-1] - t_b:.2f} s after brake onset, before t_n = {t_n} s")
    at = {k: float(np.interp(t_end, t, tab[k])) for k in ("yaw_rate", "ay", "vx", "vy", "yaw", "x", "y")}
    # the steady circle through the onset point: centre one driven radius to the left of the course
    course = tab["yaw"][i_b] + math.atan2(tab["vy"][i_b], tab["vx"][i_b])
    cx = tab["x"][i_b] - path_radius * math.sin(course)
    cy = tab["y"][i_b] + path_radius * math.cos(course)
    path_dev = path_radius - math.hypot(at["x"] - cx, at["y"] - cy)  # + = inside the steady circle
    braking = t >= t_b
    v_ref = np.interp(np.linspace(t_b, t_end, 101), t, tab["vx"])  # heading of the steady radius at the speed driven
    yaw_ref = float(tab["yaw"][i_b]) + float(np.trapezoid(v_ref, dx=t_n / 100) / path_radius)
    return {
        "radius_m": radius,
        "driven_radius_m": path_radius,
        "radius_error_at_onset_m": float(offset[i_b]),
        "brake_pedal": brake,
        "brake_onset_s": float(t[i_b]),
        "t_n_s": t_n,
        "initial_speed_mps": v0,
        "initial_yaw_rate_radps": r0,
        "initial_lateral_acceleration_mps2": ay0,
        "speed_at_t_n_mps": at["vx"],
        "yaw_rate_at_t_n_radps": at["yaw_rate"],
        "yaw_rate_ratio": at["yaw_rate"] / r0,
        "yaw_rate_ratio_to_steady_path": at["yaw_rate"] * path_radius / at["vx"],
        "lateral_acceleration_at_t_n_mps2": at["ay"],
        "lateral_acceleration_ratio": at["ay"] / ay0,
        "path_curvature_ratio": (at["yaw_rate"] / at["vx"]) * path_radius,
        "yaw_angle_deviation_rad": at["yaw"] - float(tab["yaw"][i_b]) - r0 * t_n,
        "yaw_angle_deviation_to_steady_path_rad": at["yaw"] - yaw_ref,
        "path_deviation_m": path_dev,
        "sideslip_at_t_n_rad": math.atan2(at["vy"], at["vx"]),
        "mean_deceleration_to_t_n_mps2": (v0 - at["vx"]) / t_n,
        "mean_deceleration_mps2": float((tab["vx"][i_b] - tab["vx"][braking][-1]) / (t[braking][-1] - t[i_b]))
        if t[braking][-1] > t[i_b] else math.nan,
    }
