"""Standard open-/closed-loop manoeuvres on a flat (or graded/banked) plane, no SUMO needed.

ISO 7401 step steer and sine steer, ISO 4138 steady-state circular driving (constant
radius, slowly increasing speed), full-throttle acceleration, braking, coast-down.
Each returns the per-step table (SI units, radians; gear 1 = first) and a summary of
the figures the manoeuvre is for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from vdm_traffic.driver.lateral import LateralGains, lateral_command
from vdm_traffic.driver.longitudinal import LongitudinalGains, longitudinal_command
from vdm_traffic.vehicle.dynamics import derivatives
from vdm_traffic.vehicle.gearbox import gear_for_speed
from vdm_traffic.vehicle.integrate import DEFAULT_MAX_SUBSTEP
from vdm_traffic.vehicle.inverse import cornering_drag, understeer_gradient, wheel_angle_for_yaw_rate
from vdm_traffic.vehicle.model import step
from vdm_traffic.vehicle.state import GRAVITY, Controls, Forces, ModelParams, Road, VehicleState, without_engine_drag
from vdm_traffic.errors import InputError
from vdm_traffic.recording import motion_values
from vdm_traffic.schema import MANEUVER_COLUMNS

KMH = 1.0 / 3.6
COLUMNS = MANEUVER_COLUMNS

# controller(t, state) -> Controls; a manoeuvre's driver, may keep its own state
Controller = Callable[[float, VehicleState], Controls]
# stop(t, state) -> True to end the run early
StopCondition = Callable[[float, VehicleState], bool]


@dataclass(frozen=True)
class ManeuverResult:
    name: str
    table: dict[str, np.ndarray]
    summary: dict[str, Any]


def simulate(
    mp: ModelParams,
    state: VehicleState,
    controller: Controller,
    duration: float,
    dt: float,
    road: Road = Road(),
    stop: StopCondition | None = None,
    max_substep: float = DEFAULT_MAX_SUBSTEP,
) -> dict[str, np.ndarray]:
    """Run the model under `controller` for `duration` s at outer step dt; one row per step (t = 0 first)."""
    rows: list[tuple] = []

    def record(t: float, s: VehicleState, c: Controls, f: Forces) -> None:
        rows.append((t, *motion_values(s, f, c, mp.max_steer)))

    controls = controller(0.0, state)
    record(0.0, state, controls, derivatives(state, controls, mp, road)[1])
    n = int(round(duration / dt))
    for i in range(1, n + 1):
        state, forces = step(state, controls, mp, road, dt, max_substep)
        t = i * dt
        record(t, state, controls, forces)
        if not all(math.isfinite(v) for v in state[:6]):
            raise FloatingPointError(f"state became non-finite at t = {t:.3f} s")
        if stop is not None and stop(t, state):
            break
        controls = controller(t, state)
    data = np.array(rows, dtype=float)
    table = {name: data[:, i] for i, name in enumerate(COLUMNS)}
    table["gear"] = table["gear"].astype(int)
    return table


def _crossing_time(t: np.ndarray, y: np.ndarray, level: float, start: int = 0) -> float:
    """First time after index `start` where y reaches `level` (linear interpolation); nan if never."""
    rising = y[start] < level
    for i in range(max(start, 1), len(y)):
        if (y[i] >= level) if rising else (y[i] <= level):
            y0, y1 = y[i - 1], y[i]
            return float(t[i - 1] + (t[i] - t[i - 1]) * ((level - y0) / (y1 - y0) if y1 != y0 else 0.0))
    return math.nan


def _speed_holder(speed: float, mp: ModelParams, road: Road, dt: float) -> Callable[[VehicleState], tuple[float, float]]:
    gains = LongitudinalGains()
    integral = 0.0
    k_us = understeer_gradient(mp)

    def pedals(s: VehicleState) -> tuple[float, float]:
        nonlocal integral
        # feedforward: the turn's cornering drag at the present yaw rate (steady state), the PI the rest
        drag = cornering_drag(s.vx, s.yaw_rate, wheel_angle_for_yaw_rate(s.vx, s.yaw_rate, mp, k_us), mp)
        cmd = longitudinal_command(s.vx, speed, drag / mp.mass, s.gear, integral, dt, mp, road, gains)
        integral = cmd.integral
        return cmd.throttle, cmd.brake

    return pedals


def _start(speed: float, mp: ModelParams) -> VehicleState:
    return VehicleState(0.0, 0.0, 0.0, float(speed), 0.0, 0.0, gear_for_speed(speed, mp))


def _check_positive(**values: float) -> None:
    for name, value in values.items():
        if not (value > 0 and math.isfinite(value)):
            raise InputError(f"--{name.replace('_', '-')} must be > 0, got {value}")


def _check_steer(steer: float) -> None:
    if not (-1.0 <= steer <= 1.0) or steer == 0.0:
        raise InputError(f"--steer must be in [-1, 1] and non-zero (normalised steering), got {steer}")


def step_steer(mp: ModelParams, speed: float, steer: float, duration: float = 6.0, dt: float = 0.01,
               road: Road = Road(), t_step: float = 1.0, ramp_time: float = 0.05) -> ManeuverResult:
    """ISO 7401 step steer at constant speed: steer ramps to `steer` at t_step over ramp_time."""
    _check_positive(speed=speed, duration=duration, dt=dt)
    _check_steer(steer)
    pedals = _speed_holder(speed, mp, road, dt)

    def driver(t: float, s: VehicleState) -> Controls:
        u = steer * min(max((t - t_step) / ramp_time, 0.0), 1.0)
        return Controls(*pedals(s), u)

    tab = simulate(mp, _start(speed, mp), driver, duration, dt, road)
    t, r = tab["t"], tab["yaw_rate"]
    last = t >= t[-1] - 1.0
    r_ss = float(np.mean(r[last]))
    d_ss = steer * mp.max_steer
    beta_ss = float(np.mean(np.arctan2(tab["vy"][last], tab["vx"][last])))
    i0 = int(np.searchsorted(t, t_step))
    t_half_steer = t_step + 0.5 * ramp_time
    t90 = _crossing_time(t, r / r_ss, 0.9, i0)
    i_peak = int(np.argmax(np.abs(r)))
    return ManeuverResult("step-steer", tab, {
        "speed_mps": speed,
        "road_wheel_angle_rad": d_ss,
        "steady_yaw_rate_radps": r_ss,
        "yaw_rate_gain_per_s": r_ss / d_ss,
        "steady_sideslip_rad": beta_ss,
        "sideslip_gain": beta_ss / d_ss,
        "steady_lateral_acceleration_mps2": float(np.mean(tab["ay"][last])),
        "response_time_s": t90 - t_half_steer,
        "peak_response_time_s": float(t[i_peak]) - t_half_steer,
        "overshoot_percent": 100.0 * (abs(float(r[i_peak])) / abs(r_ss) - 1.0),
    })


def sine_steer(mp: ModelParams, speed: float, steer: float, frequency: float, periods: int = 6,
               dt: float = 0.01, road: Road = Road(), t_start: float = 1.0) -> ManeuverResult:
    """Sinusoidal steer at constant speed; gains and phase lag from a fit over the last periods."""
    _check_positive(speed=speed, frequency=frequency, dt=dt)
    _check_steer(steer)
    pedals = _speed_holder(speed, mp, road, dt)
    omega = 2.0 * math.pi * frequency

    def driver(t: float, s: VehicleState) -> Controls:
        return Controls(*pedals(s), steer * math.sin(omega * (t - t_start)) if t >= t_start else 0.0)

    duration = t_start + periods / frequency
    tab = simulate(mp, _start(speed, mp), driver, duration, dt, road)
    t = tab["t"]
    fit = t >= t_start + max(periods - 3, 1) / frequency  # the last (up to) 3 periods: transient gone

    def amplitude_phase(y: np.ndarray) -> tuple[float, float]:
        basis = np.column_stack([np.sin(omega * (t[fit] - t_start)), np.cos(omega * (t[fit] - t_start)),
                                 np.ones(fit.sum())])
        a, b, _ = np.linalg.lstsq(basis, y[fit], rcond=None)[0]
        return math.hypot(a, b), math.atan2(b, a)

    d_amp, d_phase = amplitude_phase(tab["delta"])
    r_amp, r_phase = amplitude_phase(tab["yaw_rate"])
    ay_amp, ay_phase = amplitude_phase(tab["ay"])
    lag = lambda p: math.degrees((d_phase - p + math.pi) % (2 * math.pi) - math.pi)  # noqa: E731
    return ManeuverResult("sine-steer", tab, {
        "speed_mps": speed,
        "frequency_hz": frequency,
        "road_wheel_amplitude_rad": d_amp,
        "yaw_rate_gain_per_s": r_amp / d_amp,
        "yaw_rate_phase_lag_deg": lag(r_phase),
        "lateral_acceleration_gain_mps2_per_rad": ay_amp / d_amp,
        "lateral_acceleration_phase_lag_deg": lag(ay_phase),
    })


def steady_circle(mp: ModelParams, radius: float, start_speed: float = 5.0, speed_rate: float = 0.1,
                  max_lateral_g: float = 0.5, dt: float = 0.01, road: Road = Road(),
                  settle_time: float = 10.0) -> ManeuverResult:
    """ISO 4138 constant-radius method: follow a circle of `radius` (left turn) while the speed
    ramps slowly; steer vs lateral acceleration gives the understeer gradient."""
    _check_positive(radius=radius, start_speed=start_speed, speed_rate=speed_rate, dt=dt)
    centre = (0.0, radius)
    lon = LongitudinalGains()
    lat = LateralGains()
    ints = [0.0, 0.0]
    front = mp.lf

    def driver(t: float, s: VehicleState) -> Controls:
        v_target = start_speed + speed_rate * t
        cmd = longitudinal_command(s.vx, v_target, speed_rate, s.gear, ints[0], dt, mp, road, lon)
        fx, fy = s.x + front * math.cos(s.yaw), s.y + front * math.sin(s.yaw)  # front axle
        dx, dy = fx - centre[0], fy - centre[1]
        offset = radius - math.hypot(dx, dy)  # + = inside the circle = left of the path
        path_heading = math.atan2(dy, dx) + 0.5 * math.pi
        heading_error = (s.yaw - path_heading + math.pi) % (2.0 * math.pi) - math.pi
        steer_cmd = lateral_command(offset, heading_error, 1.0 / radius, s.vx, s.yaw_rate, ints[1], dt, mp, lat)
        ints[0], ints[1] = cmd.integral, steer_cmd.integral
        return Controls(cmd.throttle, cmd.brake, steer_cmd.steer)

    ay_stop = max_lateral_g * GRAVITY
    v_end = math.sqrt(ay_stop * radius)
    duration = (v_end - start_speed) / speed_rate + settle_time if v_end > start_speed else settle_time
    s0 = VehicleState(0.0, 0.0, 0.0, start_speed, 0.0, 0.0, gear_for_speed(start_speed, mp))
    tab = simulate(mp, s0, driver, duration, dt, road,
                   stop=lambda t, s: s.vx * s.yaw_rate > ay_stop)
    use = (tab["t"] > settle_time) & (np.abs(tab["steer"]) < 0.999)
    if use.sum() < 10:
        raise InputError(f"radius {radius} m: the circle could not be held long enough to measure (steer saturated?)")
    ay = tab["ay"][use]
    delta = tab["delta"][use]
    # delta = L/R + K a_y: with R the actually driven radius v_x / r (exact for the linear model)
    dynamic_part = delta - mp.wheelbase * tab["yaw_rate"][use] / tab["vx"][use]
    k_path = float(np.polyfit(ay, dynamic_part, 1)[0])
    k_iso = float(np.polyfit(ay, delta, 1)[0])
    to_deg_per_g = math.degrees(1.0) * GRAVITY
    offset = radius - np.hypot(tab["x"] - centre[0], tab["y"] - centre[1])
    return ManeuverResult("steady-circle", tab, {
        "radius_m": radius,
        "understeer_gradient_deg_per_g": k_path * to_deg_per_g,
        "understeer_gradient_constant_radius_deg_per_g": k_iso * to_deg_per_g,
        "max_lateral_acceleration_mps2": float(np.max(tab["ay"])),
        "speed_range_mps": [float(tab["vx"][use][0]), float(tab["vx"][use][-1])],
        "radius_error_rms_m": float(np.sqrt(np.mean(offset[use] ** 2))),
    })


def accel(mp: ModelParams, duration: float = 60.0, dt: float = 0.01, road: Road = Road()) -> ManeuverResult:
    """Full throttle from rest, straight: 0-100 km/h, top speed reached, shift points."""
    _check_positive(duration=duration, dt=dt)
    tab = simulate(mp, VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0),
                   lambda t, s: Controls(1.0, 0.0, 0.0), duration, dt, road)
    t, v, gear, rpm = tab["t"], tab["vx"], tab["gear"], tab["rpm"]
    shifts = [{"t_s": float(t[i]), "speed_mps": float(v[i]), "from_gear": int(gear[i - 1]), "to_gear": int(gear[i]),
               "rpm_before": float(rpm[i - 1])} for i in np.flatnonzero(np.diff(gear)) + 1]
    return ManeuverResult("accel", tab, {
        "time_0_100_kmh_s": _crossing_time(t, v, 100.0 * KMH),
        "time_0_60_mph_s": _crossing_time(t, v, 26.8224),
        "top_speed_reached_mps": float(np.max(v)),
        "final_acceleration_mps2": float(tab["ax"][-1]),
        "distance_m": float(np.sum(np.hypot(np.diff(tab["x"]), np.diff(tab["y"])))),
        "shifts": shifts,
    })


def _to_speed(mp: ModelParams, speed: float, controls: Controls, to_speed: float, dt: float, road: Road,
              max_duration: float) -> dict[str, np.ndarray]:
    end = max(to_speed, 1e-9)
    return simulate(mp, _start(speed, mp), lambda t, s: controls, max_duration, dt, road,
                    stop=lambda t, s: s.vx <= end)


def brake(mp: ModelParams, speed: float, dt: float = 0.01, road: Road = Road(), max_duration: float = 120.0
          ) -> ManeuverResult:
    """Full brake from `speed` to standstill: stopping distance and time."""
    _check_positive(speed=speed, dt=dt)
    tab = _to_speed(mp, speed, Controls(0.0, 1.0, 0.0), 0.0, dt, road, max_duration)
    return ManeuverResult("brake", tab, _stop_summary(tab, speed, 0.0))


def coastdown(mp: ModelParams, speed: float, to_speed: float = 0.0, dt: float = 0.01, road: Road = Road(),
              max_duration: float = 3600.0, in_gear: bool = False) -> ManeuverResult:
    """Throttle and brake released from `speed` until `to_speed` (default: stop): in neutral, as a
    coast-down test is driven (SAE J2263: road load only), or in gear with the engine's drag."""
    _check_positive(speed=speed, dt=dt)
    if not 0.0 <= to_speed < speed:
        raise InputError(f"--to must be in [0, --speed), got {to_speed}")
    tab = _to_speed(mp if in_gear else without_engine_drag(mp), speed, Controls(0.0, 0.0, 0.0), to_speed, dt, road,
                    max_duration)
    return ManeuverResult("coastdown", tab, _stop_summary(tab, speed, to_speed))


def _stop_summary(tab: dict[str, np.ndarray], speed: float, to_speed: float) -> dict[str, Any]:
    t, v = tab["t"], tab["vx"]
    reached = bool(v[-1] <= to_speed + 1e-9)
    dist = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(tab["x"]), np.diff(tab["y"])))])
    if not reached:
        t_end = d_end = math.nan
    elif to_speed <= 0.0:  # v is clamped at 0 inside the last step: extrapolate its deceleration
        t_end, d_end = _stop_time(t, v), float(dist[-1])
    else:  # interpolate time and distance to the crossing of to_speed
        t_end = _crossing_time(t, v, to_speed)
        d_end = float(np.interp(t_end, t, dist))
    return {"initial_speed_mps": speed, "final_speed_mps": to_speed, "reached": reached,
            "time_s": t_end, "distance_m": d_end,
            "mean_deceleration_mps2": (speed - to_speed) / t_end if reached else math.nan}


def _stop_time(t: np.ndarray, v: np.ndarray) -> float:
    """Time the speed reaches zero: extrapolate the last step's deceleration to v = 0."""
    i = int(np.argmax(v <= 1e-9))
    if i == 0:
        return 0.0
    # v fell from v[i-1] to 0 within the last step at the deceleration of the step before
    decel = (v[i - 2] - v[i - 1]) / (t[i - 1] - t[i - 2]) if i >= 2 else v[i - 1] / (t[i] - t[i - 1])
    return float(t[i - 1] + (v[i - 1] / decel if decel > 0 else t[i] - t[i - 1]))


MANEUVERS = {
    "step-steer": step_steer,
    "steady-circle": steady_circle,
    "sine-steer": sine_steer,
    "accel": accel,
    "brake": brake,
    "coastdown": coastdown,
}
