"""The driver: turns SUMO's intention into throttle, brake and steering.

Composition (no class tree): longitudinal speed tracking (inverse model + PI,
`longitudinal.py`) + lateral path tracking on the lane centrelines (Stanley with
understeer-aware feedforward, `lateral.py`) + lane changes with a smooth lateral offset
profile + actuator rate limits + an optional reaction delay.
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

from pydantic import BaseModel, ConfigDict, Field, field_validator

from vdm_traffic.driver.bend_coast import HOLD_TIME
from vdm_traffic.driver.lateral import LateralConstants, LateralGains, lateral_command, lateral_constants
from vdm_traffic.driver.longitudinal import (SHAPE_MIN_SPEED, GainValues, LongitudinalCommand, LongitudinalGains,
                                             gain_values, longitudinal_command, shaped_demand)
from vdm_traffic.driver.path import LanePath, Projection
from vdm_traffic.driver.reference import DrivePath
from vdm_traffic.vehicle.inverse import PedalMap, cornering_drag, pedal_map
from vdm_traffic.vehicle.state import Controls, ModelParams, Road, VehicleState


_TWO_PI = 2.0 * math.pi
COSIM_LONGITUDINAL = {"kp": 0.5, "ki": 0.3, "max_jerk": 10.0, "coast_band": 0.3, "pedal_band": 0.15,
                      "switch_speed_error": 0.2}  # the co-simulation's speed gains (manoeuvres use the class's)


class DriverConfig(BaseModel):
    """Driver model settings (scenario `[driver]` table); the defaults drive well."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    mode: str = Field("dynamic", pattern="^(dynamic|kinematic)$",
                      description="dynamic: the vehicle model drives the ego; kinematic: SUMO drives it")
    control_period: float = Field(0.1, gt=0, le=1.0, description="longest driver update period (several per SUMO step if shorter than it), s")
    max_substep: float = Field(0.02, gt=0, le=0.05, description="vehicle-model substep, s (0.02: transient yaw-rate error < 0.5 % vs the exact linear solution; 0.01: < 0.12 %)")
    reaction_delay: float = Field(0.0, ge=0, le=2.0, description="delay between decision and actuation, s")
    steer_rate: float = Field(2.0, gt=0, description="max |d steer/dt|, normalised steer per s (2.0 = 1.2 rad/s road wheel for the 0.6 rad presets, an automated driver; SUMO junctions have 5-6 m radius turns)")
    throttle_rate: float = Field(5.0, gt=0, description="max |d throttle/dt|, 1/s")
    brake_rate: float = Field(8.0, gt=0, description="max |d brake/dt|, 1/s")
    preview_time: float = Field(0.25, ge=0, le=2.0, description="curvature feedforward preview, s")
    curve_lateral_accel: float = Field(4.0, gt=0, description="lateral acceleration the driver accepts in curves up to curve_speed_low, m/s^2 (falls linearly to curve_lateral_accel_high; SUMO's speed wish knows no lane geometry)")
    curve_lateral_accel_high: float = Field(2.0, gt=0, description="lateral acceleration accepted from curve_speed_high on, m/s^2")
    curve_speed_low: float = Field(14.0, ge=0, description="speed up to which curve_lateral_accel holds, m/s")
    curve_speed_high: float = Field(33.3, gt=0, description="speed from which curve_lateral_accel_high holds, m/s")
    curve_decel: float = Field(2.5, gt=0, description="comfortable deceleration to slow down before a curve, m/s^2 (at most the vType's decel)")
    bend_coast_loss: float = Field(0.15, ge=0, description="a bend is coasted into (off the throttle early, no brake) when that costs at most this much travel time against braking into it, s (0: never)")
    bend_hold_rise: float = Field(1.0, ge=0, description=f"braking for a bend, the car stays off the throttle for the next bend within {HOLD_TIME:g} s that needs less than its speed when it could speed up by less than this before it, m/s (0: never)")
    intent_band: float = Field(0.15, ge=0, description="SUMO's wanted speed dipping less than this below its recent top is dawdle jitter (Krauss sigma: up to sigma accel dt per step), m/s")
    intent_decay: float = Field(0.5, ge=0, description="rate at which the held intention sinks towards SUMO's wish, m/s^2")
    accel_filter_time: float = Field(0.25, ge=0, description="time constant of the low-pass on small acceleration demands, s (0: none)")
    accel_filter_band: float = Field(1.5, gt=0, description="demands within +-this are low-passed; beyond it they act at once, m/s^2")
    speed_time_constant: float = Field(0.3, ge=0, description="small speed errors (demands within accel_filter_band) above 1 m/s are closed over this time, not in one step, s (with the 0.25 s low-pass: damping ratio 0.55, not 0.25)")
    lane_change_lateral_accel: float = Field(1.5, gt=0, description="peak lateral acceleration of a lane change's offset profile, m/s^2 (sets its length with lane_change_time and lane_change_min_length)")
    lane_change_max_decel: float = Field(2.0, gt=0, description="no discretionary lane change while braking harder than this, m/s^2 (nor while curve-limited)")
    lane_change_reversal_time: float = Field(30.0, ge=0, description="a discretionary change back to the lane left less than this ago is refused, s")
    lane_change_time: float = Field(3.0, gt=0.5, le=10.0, description="duration of a lane change at speed, s")
    lane_change_min_length: float = Field(8.0, gt=0, description="shortest lane change, m (it progresses with distance; at speed lane_change_time and lane_change_lateral_accel set it)")
    lane_change_min_speed: float = Field(3.0, ge=0, description="no discretionary lane change below this speed, m/s")
    lane_change_cooldown: float = Field(3.0, ge=0, description="minimum time between lane changes, s")
    lane_change_confirm: float = Field(0.5, ge=0, description="a non-urgent lane-change wish must last this long, s")
    longitudinal: LongitudinalGains = LongitudinalGains(**COSIM_LONGITUDINAL)
    lateral: LateralGains = LateralGains()

    @field_validator("longitudinal", mode="before")
    @classmethod
    def _keep_cosim_longitudinal(cls, value: object) -> object:
        """Keys a scenario leaves out keep the co-simulation defaults, not LongitudinalGains' own."""
        return {**COSIM_LONGITUDINAL, **value} if isinstance(value, dict) else value


class LaneChange(NamedTuple):
    """A lane change progresses with distance along the target lane's path (none at standstill)."""

    start_s: float  # m, front bumper's arc length on the target path when it began
    length: float  # m
    initial_offset: float  # m, offset from the target lane centre when it began
    initial_slope: float = 0.0  # d offset / ds there: the line driven before, against the target path's heading
    initial_curvature: float = 0.0  # d^2 offset / ds^2 there (1/m): that line's curvature minus the target path's

    def done(self, s: float) -> bool:
        return s >= self.start_s + self.length


class DriverMemory(NamedTuple):
    """What the driver carries from one control period to the next."""

    lon_integral: float = 0.0
    lat_integral: float = 0.0
    throttle: float = 0.0
    brake: float = 0.0
    steer: float = 0.0
    hint: int | None = None  # path segment of the last projection
    s: float = 0.0  # m, front bumper's arc length on the path at the last projection
    lane_change: LaneChange | None = None
    last_lane_change_end: float = -math.inf
    wish: int = 0  # SUMO's lane-change wish: +1 left, -1 right, 0 none
    wish_since: float = math.inf  # s, since when that wish holds
    accel: float = 0.0  # m/s^2, the acceleration commanded last
    v_intent: float = math.nan  # m/s, SUMO's wanted speed with its dawdle jitter filtered out (planner)
    braking: bool = False  # the pedal in use is the brake (hysteresis between throttle and brake)
    accel_ff: float = 0.0  # m/s^2, the low-passed feedforward acceleration
    lc_from: str = ""  # lane the last lane change left
    lc_started: float = -math.inf  # s, when it began
    curve_limited: bool = False  # the last plan slowed below SUMO's wish for a curve
    bend_coast: bool = False  # the last plan coasted for a bend ahead (planner, `bend_coast`)


def _lane_change_profile(lc: LaneChange, s: float, order: int) -> float:
    """The `order`-th derivative in s of the offset profile: a quintic from (offset, slope,
    curvature) of the line driven when the change began to (0, 0, 0) at its end (quintic Hermite
    basis H0, H1, H2 in u = (s - start) / length): position, heading and curvature stay continuous
    when the change begins and ends."""
    u = (s - lc.start_s) / lc.length
    if u >= 1.0:
        return 0.0
    if u <= 0.0:
        return (lc.initial_offset, lc.initial_slope, lc.initial_curvature)[order]
    L = lc.length
    d0, d1, d2 = lc.initial_offset, lc.initial_slope * L, lc.initial_curvature * L * L
    u2 = u * u
    u3 = u2 * u
    if order == 0:
        return (d0 * (1.0 - u3 * (10.0 - 15.0 * u + 6.0 * u2)) + d1 * (u - u3 * (6.0 - 8.0 * u + 3.0 * u2))
                + d2 * 0.5 * u2 * (1.0 - 3.0 * u + 3.0 * u2 - u3))
    if order == 1:
        return (d0 * -30.0 * u2 * (1.0 - 2.0 * u + u2) + d1 * (1.0 - u2 * (18.0 - 32.0 * u + 15.0 * u2))
                + d2 * 0.5 * u * (2.0 - 9.0 * u + 12.0 * u2 - 5.0 * u3)) / L
    return (d0 * -60.0 * u * (1.0 - 3.0 * u + 2.0 * u2) + d1 * u * (-36.0 + 96.0 * u - 60.0 * u2)
            + d2 * 0.5 * (2.0 - 18.0 * u + 36.0 * u2 - 20.0 * u3)) / (L * L)


def lane_change_peak_curvature(lc: LaneChange, s: float) -> float:
    """The largest |d''| (1/m) the offset profile has from arc length s to its end: the quintic's
    d'' L^2 = a u^3 + b u^2 + c u + D2 (from `_lane_change_profile`), at the ends and where its
    derivative vanishes (10/sqrt(3) offset / L^2 for a change begun parallel to its lane)."""
    L = lc.length
    d0, D1, D2 = lc.initial_offset, lc.initial_slope * L, lc.initial_curvature * L * L
    a, b, c = -120.0 * d0 - 60.0 * D1 - 10.0 * D2, 180.0 * d0 + 96.0 * D1 + 18.0 * D2, -60.0 * d0 - 36.0 * D1 - 9.0 * D2
    u0 = min(max((s - lc.start_s) / L, 0.0), 1.0)
    points = [u0, 1.0]
    disc = b * b - 3.0 * a * c  # roots of 3 a u^2 + 2 b u + c
    if a != 0.0 and disc >= 0.0:
        points += [u for u in ((-b + sgn * math.sqrt(disc)) / (3.0 * a) for sgn in (1.0, -1.0)) if u0 < u < 1.0]
    return max(abs(((a * u + b) * u + c) * u + D2) for u in points) / (L * L)


def lane_change_offset(lc: LaneChange | None, s: float) -> float:
    """Reference offset from the target lane's path at arc length s, m."""
    return 0.0 if lc is None else _lane_change_profile(lc, s, 0)


def lane_change_slope_curvature(lc: LaneChange | None, s: float) -> tuple[float, float]:
    """(d', d'') of `lane_change_offset` at s: the heading (rad, small angle) and the curvature
    (1/m) the offset profile adds to the path's (feedforward: a change left to feedback alone lags
    and overshoots)."""
    if lc is None:
        return 0.0, 0.0
    return _lane_change_profile(lc, s, 1), _lane_change_profile(lc, s, 2)


class Actuation(NamedTuple):
    controls: Controls
    memory: DriverMemory
    offset: float  # m, front-bumper offset from the reference (lane centre or lane-change profile)


class DriveSettings(NamedTuple):
    """What `drive()` reads of the driver's settings and the vehicle every control period, read once
    per (driver, vehicle) by `drive_settings` and unpacked at once (a pydantic field read costs ~440
    instructions, a NamedTuple's ~220, in CPython 3.11)."""

    preview_time: float  # s
    steer_rate: float  # 1/s
    cog_to_front: float  # m
    accel_filter_band: float  # m/s^2
    accel_filter_time: float  # s
    speed_time_constant: float  # s
    hold_speed: float  # m/s
    throttle_rate: float  # 1/s
    brake_rate: float  # 1/s
    longitudinal: GainValues  # the longitudinal gains as floats (longitudinal.gain_values)
    lateral: LateralGains
    lateral_constants: LateralConstants  # of the lateral gains, the vehicle, k_us, tracked at the front bumper
    pedals: PedalMap  # the vehicle's longitudinal inverse model as floats (inverse.pedal_map)


def drive_settings(cfg: DriverConfig, mp: ModelParams, k_us: float) -> DriveSettings:
    return DriveSettings(cfg.preview_time, cfg.steer_rate, mp.cog_to_front, cfg.accel_filter_band,
                         cfg.accel_filter_time, cfg.speed_time_constant, cfg.longitudinal.hold_speed,
                         cfg.throttle_rate, cfg.brake_rate, gain_values(cfg.longitudinal), cfg.lateral,
                         lateral_constants(cfg.lateral, mp, k_us, mp.cog_to_front), pedal_map(mp))


_new_tuple = tuple.__new__  # what a NamedTuple's own __new__ calls, without its Python frame
if DriverMemory._fields != ("lon_integral", "lat_integral", "throttle", "brake", "steer", "hint", "s", "lane_change",
                            "last_lane_change_end", "wish", "wish_since", "accel", "v_intent", "braking", "accel_ff",
                            "lc_from", "lc_started", "curve_limited", "bend_coast"):  # drive() unpacks and builds it positionally
    raise ImportError("driver.drive: DriverMemory changed its fields; update drive()")
if (Projection._fields, LongitudinalCommand._fields) != (("s", "offset", "segment"),
                                                        ("throttle", "brake", "integral", "accel", "braking")):
    raise ImportError("driver.drive: Projection or LongitudinalCommand changed its fields; update drive()")


def drive(
    t: float,
    state: VehicleState,
    v_target: float,
    time_to_target: float,
    path: LanePath,
    memory: DriverMemory,
    mp: ModelParams,
    road: Road,
    cfg: DriverConfig,
    k_us: float,
    dt: float,
    delay_line: deque | None = None,
    follow_rate: bool = False,
    settings: DriveSettings | None = None,
    coast: bool = False,
) -> Actuation:
    """One control period: controls to apply from t for dt seconds (about cfg.control_period),
    to reach speed v_target [m/s] in time_to_target [s] and track `path`. `follow_rate`: v_target
    is a rate from the present speed, renewed every step (the curve cap's braking, `Plan.rate`),
    followed as asked: feedforward through the inverse model, not shaped, low-passed or fed back (only
    the integral's correction of a steady error, learnt at held speeds, applies to it as to any demand).
    `settings`: `drive_settings(cfg, mp, k_us)`, held by a caller that drives the same car every period.
    `coast`: no drive force (at most the closed throttle's; the brake if more is asked)."""
    # where the front bumper (the point SUMO measures) is relative to the reference path
    x, y, yaw, vx, _, yaw_rate, gear = state
    (lon_integral, lat_integral, throttle, brake, steer, hint, s, lc, last_lc_end, wish, wish_since, accel_before,
     v_intent, braking, accel_ff, lc_from, lc_started, curve_limited, bend_coast) = memory  # in DriverMemory's order
    (preview_time, steer_rate, d, band, filter_time, time_constant, hold_speed, throttle_rate, brake_rate, lon_gains,
     lat_gains, lat_constants, pedals) = drive_settings(cfg, mp, k_us) if settings is None else settings
    if hint is not None and isinstance(path, DrivePath):
        hint = path.node_hint(s + vx * dt)  # the node spacing is 1 m: start where the bumper will be
    s, offset, segment = path.project(x + d * math.cos(yaw), y + d * math.sin(yaw), hint)  # front_from_cog inline
    s_ahead = s + vx * preview_time
    heading, kappa = path.heading_curvature(s, s_ahead)
    if lc is None:  # the lane-change terms are 0.0 (x - 0.0 is x; + 0.0 kept: it turns -0.0 into 0.0)
        heading_error = math.remainder(yaw - heading, _TWO_PI)
        kappa = kappa + 0.0
    else:
        offset = offset - lane_change_offset(lc, s)
        slope, _ = lane_change_slope_curvature(lc, s)
        heading_error = math.remainder(yaw - heading - slope, _TWO_PI)
        kappa = kappa + lane_change_slope_curvature(lc, s_ahead)[1]

    steer_wanted, lat_integral_new = lateral_command(offset, heading_error, kappa, vx, yaw_rate, lat_integral, dt, mp,
                                                     lat_gains, k_us, d, lat_constants)
    reach = time_to_target if time_to_target > dt else dt
    accel = (v_target - vx) / reach
    # small demands are low-passed (SUMO's wish jitters with its leader's dawdling, and a one-step
    # dead-beat demand against the actuators' lag rings); larger ones pass at once (safety), and so
    # does the speed profile's (smooth already: a lag would brake past a curve's speed)
    if filter_time > 0.0 and not curve_limited and not follow_rate:
        small = -band < accel < band and -band < accel_ff < band
        # small errors closed over speed_time_constant, not in one step (shaped_demand: a lightly damped
        # loop otherwise); not when stopping or moving off: there SUMO's wish is followed closely
        if vx > SHAPE_MIN_SPEED:
            accel = shaped_demand(accel, reach, time_constant, band)
        if small:
            gain = dt / filter_time  # min(., 1.0) inline
            accel = accel_ff + (accel - accel_ff) * (gain if gain <= 1.0 else 1.0)
    # a rate's target is always a dt ahead: as a speed error the PI adds k_p a dt and a growing integral
    # (the cap's 3.5 and 6.0 m/s^2 became 3.7-3.9 and 6.4)
    v_track = vx if follow_rate and vx > hold_speed else v_target
    # the tires' cornering drag slows the car too (the steady turn's at this yaw rate and steer): braked for
    # in full, a bend's braking at the vType's decel came out 0.2-0.3 m/s^2 harder
    turn = cornering_drag(vx, yaw_rate, steer * mp.max_steer, mp) if yaw_rate else 0.0
    throttle_wanted, brake_wanted, lon_integral, lon_accel, braking = longitudinal_command(
        vx, v_track, accel, gear, lon_integral, dt, mp, road, lon_gains, accel_before, braking, coast, pedals, turn)
    if delay_line is not None:  # reaction delay: act on the decision of `delay` seconds ago
        delay_line.append(_new_tuple(Controls, (throttle_wanted, brake_wanted, steer_wanted)))
        throttle_wanted, brake_wanted, steer_wanted = delay_line.popleft()
    # rate_limit inline, the three of them: previous + clip(wanted - previous, -step, step)
    step, change = throttle_rate * dt, throttle_wanted - throttle
    throttle = throttle + (-step if change < -step else step if change > step else change)
    step, change = brake_rate * dt, brake_wanted - brake
    brake = brake + (-step if change < -step else step if change > step else change)
    step, change = steer_rate * dt, steer_wanted - steer
    steer = steer + (-step if change < -step else step if change > step else change)
    # no integral action while the reference itself moves (lane change): it would wind up
    new_memory = _new_tuple(DriverMemory, (lon_integral, lat_integral if lc is not None else lat_integral_new,
                                           throttle, brake, steer, segment, s, lc, last_lc_end, wish, wish_since,
                                           lon_accel, v_intent, braking, accel, lc_from, lc_started, curve_limited,
                                           bend_coast))
    return _new_tuple(Actuation, (_new_tuple(Controls, (throttle, brake, steer)), new_memory, offset))


def delay_line_for(cfg: DriverConfig) -> deque | None:
    n = round(cfg.reaction_delay / cfg.control_period)
    return deque([Controls(0.0, 0.0, 0.0)] * n) if n > 0 else None


def config_table() -> str:
    """The `[driver]` table of docs/scenario-format.md, from DriverConfig's fields (the docs carry it as is)."""
    def esc(text: str | None) -> str:
        return (text or "").replace("|", "\\|")
    rows = ["| field | default | meaning |", "|---|---|---|"]
    cfg = DriverConfig()
    for name, field in DriverConfig.model_fields.items():
        gains = getattr(cfg, name)
        if isinstance(gains, BaseModel):  # longitudinal, lateral: their fields in one row
            fields = type(gains).model_fields
            rows.append(f"| {name} | {', '.join(f'{k} {getattr(gains, k)}' for k in fields)} | "
                        + "; ".join(f"{k}: {esc(f.description)}" for k, f in fields.items()) + " |")
        else:
            rows.append(f"| {name} | {field.default} | {esc(field.description)} |")
    return "\n".join(rows)
