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

from vdm_traffic.driver.lateral import LateralGains, lateral_command
from vdm_traffic.driver.longitudinal import LongitudinalGains, longitudinal_command
from vdm_traffic.driver.path import LanePath
from vdm_traffic.sumo.convert import front_from_cog
from vdm_traffic.vehicle.backend import rate_limit
from vdm_traffic.vehicle.state import Controls, ModelParams, Road, VehicleState


COSIM_LONGITUDINAL = {"kp": 0.5, "ki": 0.3}  # the co-simulation's speed gains (manoeuvres use the class's)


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
    curve_lateral_accel: float = Field(3.0, gt=0, description="the driver slows for curves so that v^2 |kappa| stays below this, m/s^2 (SUMO's speed wish knows no lane geometry)")
    curve_decel: float = Field(3.0, gt=0, description="deceleration used to slow down before a curve, m/s^2")
    lane_change_time: float = Field(3.0, gt=0.5, le=10.0, description="duration of a lane change at speed, s")
    lane_change_min_length: float = Field(15.0, gt=0, description="shortest lane change, m (it progresses with distance)")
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


def lane_change_offset(lc: LaneChange | None, s: float) -> float:
    """Reference offset from the target lane centre at arc length s: quintic smoothstep to 0."""
    if lc is None:
        return 0.0
    u = min(max((s - lc.start_s) / lc.length, 0.0), 1.0)
    return lc.initial_offset * (1.0 - u * u * u * (10.0 - 15.0 * u + 6.0 * u * u))


class Actuation(NamedTuple):
    controls: Controls
    memory: DriverMemory
    offset: float  # m, front-bumper offset from the reference (lane centre or lane-change profile)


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
) -> Actuation:
    """One control period: controls to apply from t for dt seconds (about cfg.control_period),
    to reach speed v_target [m/s] in time_to_target [s] and track `path`."""
    # where the front bumper (the point SUMO measures) is relative to the reference path
    proj = path.project(*front_from_cog(state.x, state.y, state.yaw, mp.cog_to_front), memory.hint)
    offset = proj.offset - lane_change_offset(memory.lane_change, proj.s)
    heading_error = math.remainder(state.yaw - path.heading(proj.s), 2.0 * math.pi)
    kappa = path.curvature(proj.s + state.vx * cfg.preview_time)

    lat = lateral_command(offset, heading_error, kappa, state.vx, state.yaw_rate, memory.lat_integral, dt, mp,
                          cfg.lateral, k_us, mp.cog_to_front)
    accel = (v_target - state.vx) / (time_to_target if time_to_target > dt else dt)
    lon = longitudinal_command(state.vx, v_target, accel, state.gear, memory.lon_integral, dt, mp, road,
                               cfg.longitudinal, memory.accel)
    wanted = lon.throttle, lon.brake, lat.steer
    if delay_line is not None:  # reaction delay: act on the decision of `delay` seconds ago
        delay_line.append(Controls(*wanted))
        wanted = delay_line.popleft()
    throttle = rate_limit(memory.throttle, wanted[0], cfg.throttle_rate * dt)
    brake = rate_limit(memory.brake, wanted[1], cfg.brake_rate * dt)
    steer = rate_limit(memory.steer, wanted[2], cfg.steer_rate * dt)
    # no integral action while the reference itself moves (lane change): it would wind up
    lat_integral = memory.lat_integral if memory.lane_change is not None else lat.integral
    new_memory = DriverMemory(lon.integral, lat_integral, throttle, brake, steer, proj.segment, proj.s,
                              memory.lane_change, memory.last_lane_change_end, memory.wish, memory.wish_since,
                              lon.accel)
    return Actuation(Controls(throttle, brake, steer), new_memory, offset)


def delay_line_for(cfg: DriverConfig) -> deque | None:
    n = round(cfg.reaction_delay / cfg.control_period)
    return deque([Controls(0.0, 0.0, 0.0)] * n) if n > 0 else None
