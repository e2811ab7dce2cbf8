"""Ego agents: what one SUMO vehicle taken over by vdm-traffic does each step.

Both kinds share one small interface, so the loop (`plugin.DynamicVehicles`) only sequences
SUMO and agents:
- `start(sumo, t)`: take the vehicle over (at its departure, or when added while driving);
- `before_step(sumo, t)`: read SUMO after its step; returns an end reason or None;
- `row(t)`: the trajectory row for time t (`schema.TrajectoryRow`);
- `act(sumo, t)`: decide and move for the coming step;
- `after_step(sumo)`: right after SUMO's step, before anyone reads it.
`DynamicEgo` is driver + vehicle model (nuPlan's tracker + motion model); `SumoDrivenEgo` lets
SUMO drive and records the same columns, derived where SUMO has no value (the kinematic reference).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

from vdm_traffic.driver.cdrive import control_function
from vdm_traffic.driver.driver import DriverConfig, DriverMemory, delay_line_for, drive_settings
from vdm_traffic.driver.planner import plan, plan_settings
from vdm_traffic.driver.speed_profile import cog_curvature
from vdm_traffic.driver.sumo_wish import LAND_AHEAD, allowed_speed
from vdm_traffic.recording import motion_values
from vdm_traffic.vehicle.gearbox import gear_for_speed
from vdm_traffic.schema import MotionValues, SumoContext, TrajectoryRow
from vdm_traffic.sumo.adapter import EgoReading, Handover, Sumo, SumoError
from vdm_traffic.sumo.convert import cog_from_front, front_from_cog
from vdm_traffic.vehicle.backend import FloatOps, clip
from vdm_traffic.vehicle.dynamics import derivatives, engine_rpm
from vdm_traffic.vehicle.integrate import substeps
from vdm_traffic.vehicle.inverse import road_load, understeer_gradient
from vdm_traffic.vehicle.model import KinematicBicycle, step as vehicle_step, stepper
from vdm_traffic.vehicle.params import VehicleParams
from vdm_traffic.vehicle.state import (Controls, Forces, ModelParams, Road, VehicleState, compile_params, stack_fields,
                                       stack_params, stack_states, unstack_state)

_new_tuple = tuple.__new__  # what a NamedTuple's own __new__ calls, without its Python frame
ARRIVAL_MARGIN = 0.5  # m before the end of the route's last lane counts as arrived
_CONTEXT_ORDER = ("z", "edge", "lane", "lane_pos", "lateral_offset", "v_desired", "leader", "gap", "leader_speed",
                  "slope", "grade", "in_junction", "lane_change", "curve_limited", "path_curvature", "v_curve")
if SumoContext._fields != _CONTEXT_ORDER:  # _row builds the context positionally
    raise ImportError("agents._row: schema.CONTEXT changed its columns; update _CONTEXT_ORDER and _row")
if (TrajectoryRow._fields != ("t", "ego", *MotionValues._fields, *_CONTEXT_ORDER)
        or EgoReading._fields[:16] != ("x_front", "y_front", "z", "yaw", "speed", "acceleration", "lane", "lane_index",
                                       "edge", "lane_pos", "lateral_offset", "slope", "v_desired", "leader", "gap",
                                       "leader_speed")):  # DynamicEgo.row builds the row positionally
    raise ImportError("agents.DynamicEgo.row: the row's or the reading's fields changed; update it")


@dataclass(frozen=True)
class RoadConditions:
    """What SUMO's network does not carry, and how SUMO's slope becomes the model's grade."""

    bank: Mapping[str, float]  # rad per edge, + pushes left
    friction: Mapping[str, float]  # tire-road friction per edge (0: the vehicle's own)
    grade_gain: float  # first-order low-pass gain per step on SUMO's slope (1: none)
    max_grade: float  # rad, clamp on the grade

    @classmethod
    def of(cls, bank: Mapping[str, float], friction: Mapping[str, float], filter_time: float, max_grade: float,
           dt: float) -> "RoadConditions":
        return cls(dict(bank), dict(friction), min(dt / filter_time, 1.0) if filter_time > 0 else 1.0, max_grade)

    def clamp(self, slope: float) -> float:
        """SUMO's slope [rad] within +-max_grade; level (0.0) where SUMO has none (nan: off the network)."""
        return clip(slope, -self.max_grade, self.max_grade) if slope == slope else 0.0

    def filtered(self, grade: float, slope: float) -> float:
        """The grade after one more step of SUMO's (noisy) slope, clamped and low-pass filtered; held where
        SUMO has no slope (nan: the car is off the network)."""
        if slope != slope:
            return grade
        hi = self.max_grade  # clamp() inline: once per ego and step
        slope = -hi if slope < -hi else hi if slope > hi else slope
        return grade + (slope - grade) * self.grade_gain

    def road(self, grade: float, edge: str) -> Road:
        return _new_tuple(Road, (grade, self.bank.get(edge, 0.0), self.friction.get(edge, 0.0)))


class EgoStatus(NamedTuple):
    phase: str  # "pending" (not in SUMO yet), "active", "ended"
    end_reason: str | None  # arrived, duration, teleported, removed, collision, released, not departed, error: ...
    depart_time: float | None  # s
    end_time: float | None  # s


class Command(NamedTuple):
    """`DynamicVehicles.command`: tactical decisions from outside, executed by the driver."""

    lane_change: int = 0  # +1 left, -1 right: start a lane change (once); 0: keep the lane (SUMO's wishes ignored)
    max_speed: float = math.inf  # m/s, upper bound on the speed the driver targets (SUMO's wish still bounds it)


class EgoSnapshot(NamedTuple):
    """`DynamicVehicles.state(id)`: the model state (CoG, network frame) and what acted on it last."""

    state: VehicleState
    forces: Forces
    controls: Controls


class _Agent:
    """Bookkeeping both kinds share: identity, vehicle, status, the SUMO reading and grade."""

    def __init__(self, vid: str, vehicle: VehicleParams, road: RoadConditions, dt: float) -> None:
        self.id, self.vehicle, self.road_conditions, self.dt = vid, vehicle, road, dt
        self.mp: ModelParams = compile_params(vehicle)
        self.status = EgoStatus("pending", None, None, None)
        self.reading: EgoReading | None = None
        self.grade = 0.0
        self.collisions: list[dict] = []

    def end(self, reason: str, t: float) -> None:
        if self.status.phase != "ended":
            self.status = self.status._replace(phase="ended", end_reason=reason, end_time=t)

    def _read(self, sumo: Sumo, t: float, motion: bool) -> str | None:
        try:
            self.reading = sumo.read(self.id, motion=motion)
        except SumoError:
            self.reading = None
            if sumo.exists(self.id):
                raise
            return "removed"  # by SUMO or another client, with no event we know of
        self.grade = self.road_conditions.filtered(self.grade, self.reading.slope)
        return None

    def _row(self, sumo: Sumo, t: float, motion: MotionValues, lane_change: bool, curve_limited: bool,
             path_curvature: float = math.nan, v_curve: float = math.nan) -> TrajectoryRow:
        r = self.reading
        # positional, in schema.CONTEXT's order (checked by _CONTEXT_ORDER at import): once per ego and step
        return _new_tuple(TrajectoryRow, (t, self.id, *motion, r.z, r.edge, r.lane, r.lane_pos, r.lateral_offset,
                                          r.v_desired, r.leader, r.gap, r.leader_speed, r.slope, self.grade,
                                          sumo.in_junction(r.lane), lane_change, curve_limited, path_curvature,
                                          v_curve))

    def after_step(self, sumo: Sumo) -> None:
        pass

    def on_last_edge(self) -> bool:
        """The last reading had the vehicle on its route's last edge (where SUMO lets it arrive)."""
        r = self.reading
        return r is not None and r.route_index >= len(self.route) - 1


class DynamicEgo(_Agent):
    """The driver model drives the vehicle model; its pose and speed go to SUMO each step."""

    def __init__(self, vid: str, vehicle: VehicleParams, road: RoadConditions, dt: float, driver: DriverConfig) -> None:
        super().__init__(vid, vehicle, road, dt)
        self.cfg = driver
        # read by every row and push: plain floats (a pydantic field read costs ~440 instructions, a NamedTuple's ~220)
        self._per_step = (driver.preview_time, self.mp.cog_to_front, self.mp.lr, self.mp.max_steer)
        self.k_us = understeer_gradient(self.mp)
        self.control_steps = substeps(dt, driver.control_period)  # driver decisions per SUMO step
        self.step_vehicle = stepper(self.mp, dt / self.control_steps, driver.max_substep)
        self._drive_settings = drive_settings(driver, self.mp, self.k_us)  # plan's and drive's reads, once
        self._plan_settings, self._drive = plan_settings(driver, self.mp), control_function()  # drive: C if it builds
        self._width = vehicle.width  # m (a pydantic field: read once)
        self.controls, self.memory, self.path = Controls(0.0, 0.0, 0.0), DriverMemory(), None
        self.external: Controls | None = None  # set_controls: replaces the driver for the coming step
        self.curve_limited, self.v_target, self.v_curve = False, 0.0, math.nan
        self.follow_rate = False  # the coming step's target is a rate (planner.Plan.rate; drive: feedforward only)
        self.coast = False  # no drive force in the coming step (planner.Plan.coast)
        self.published_speed = self.speed_in_last_step = math.nan  # m/s: SUMO has it now / planned the last step with
        self.follow_then = math.nan  # m/s: SUMO's followSpeed for the ego at the last step's state (planner.follow_target)
        self.leader_then = ("", math.nan, math.nan)  # the leader the last plan followed: id, speed m/s, gap m
        self.handover: Handover | None = None
        self.command: Command | None = None  # None: SUMO decides lanes and speed
        self._step_start: tuple | None = None  # (state, forces, controls, memory) before the last act

    def start(self, sumo: Sumo, t: float) -> None:
        _take_over(self, sumo, t)  # (module level: the class stays within the layout bound)

    def after_step(self, sumo: Sumo) -> None:
        """Publish the true speed and acceleration of the step just run: followers react to it."""
        vx = self.state.vx
        sumo.publish_speed(self.id, vx, self.forces.ax)
        self.speed_in_last_step, self.published_speed = self.published_speed, vx

    def before_step(self, sumo: Sumo, t: float) -> str | None:
        try:  # _read(sumo, t, motion=False) inline (once per ego and step)
            r = self.reading = sumo.read(self.id, 250.0, False)
        except SumoError:
            self.reading = None
            if sumo.exists(self.id):
                raise
            return "removed"  # by SUMO or another client, with no event we know of
        conditions = self.road_conditions
        grade = self.grade = conditions.filtered(self.grade, r.slope)
        if r.route_index >= len(self.route) - 1 and _arrives(self, sumo, r):  # (_arrives' first test first)
            return "arrived"
        edge = r.edge  # conditions.road(grade, edge) inline
        self.road = _new_tuple(Road, (grade, conditions.bank.get(edge, 0.0), conditions.friction.get(edge, 0.0)))
        cmd = self.command
        # a commanded change is binding like a route's need (the driver's discretionary hygiene,
        # e.g. no return to the lane just left within 30 s, is the commander's business then)
        seen = r if cmd is None else r._replace(lane_change_wish=cmd.lane_change, wish_urgent=bool(cmd.lane_change),
                                                wish_strategic=bool(cmd.lane_change))
        lane, leader, gap, leader_speed = r[6], r[13], r[14], r[15]  # (fields by index: checked at import)
        follow_now = sumo.follow_speed(self.id, self.state.vx, gap, leader_speed, leader) if leader else math.nan
        allowed = allowed_speed(self._allowed, sumo, lane, self.speed_factor, self.max_speed)
        if self.path is not None:  # and on the lane it reaches within LAND_AHEAD: a lower limit after a junction
            ahead = self.path.lane_at(self.memory.s + LAND_AHEAD * self.state.vx)  # (Monaco: 22.8 -> 15.2 m/s)
            if ahead != lane:
                allowed = min(allowed, allowed_speed(self._allowed, sumo, ahead, self.speed_factor, self.max_speed))
        path, memory, v_plan, self.curve_limited, v_curve, rate, self.coast, self.leader_then = plan(
            sumo, self.id, self.route, seen, self.state, self.memory, self.path, self.cfg, self.mp, t, self.dt,
            self.cf_accel, self.cf_decel, self.speed_in_last_step, self._width, self.cf_accel_mean,
            (self.follow_then, follow_now), allowed, self._plan_settings, self.leader_then, self.road)
        self.follow_then, self.path, self.memory = follow_now, path, memory
        self.v_curve = v_curve if math.isfinite(v_curve) else math.nan
        v_target = v_plan
        if cmd is not None:
            # towards a lower cap at the comfortable curve deceleration, not in one step (a step target
            # makes the jerk-limited speed loop overshoot)
            v_target = min(v_target, max(cmd.max_speed, self.state.vx - self.cfg.curve_decel * self.dt))
            if cmd.lane_change and memory.lane_change is not None:
                self.command = cmd._replace(lane_change=0)  # started: once
        self.v_target = v_target
        self.follow_rate = rate and v_target == v_plan  # (not under a command's lower cap)
        return None

    def row(self, sumo: Sumo, t: float) -> TrajectoryRow:
        """`_row(sumo, t, motion_values(...), ...)` in one positional build (the fields' orders are checked
        at import, here and in recording.motion_values): once per ego and step."""
        path, memory = self.path, self.memory
        preview_time, d, lr, max_steer = self._per_step
        state = self.state
        kappa = math.nan
        if path is not None:  # what the speed was planned for: the body and the steering's preview
            s = memory.s
            kappa = cog_curvature(path.peak_curvature(s - d, s, s + state.vx * preview_time), d, lr)
        _, _, z, _, _, _, lane, _, edge, lane_pos, lateral, slope, v_desired, leader, gap, leader_speed, *_ = \
            self.reading
        return _new_tuple(TrajectoryRow, (t, self.id, *motion_values(state, self.forces, self.controls, max_steer),
                                          z, edge, lane, lane_pos, lateral, v_desired, leader, gap,
                                          leader_speed, slope, self.grade, sumo.in_junction(lane),
                                          memory.lane_change is not None, self.curve_limited, kappa, self.v_curve))

    def decide(self, t: float, j: int) -> None:
        """The controls for control period j of the step starting at t (the driver's, or set_controls')."""
        h = self.dt / self.control_steps
        if self.external is not None:
            c = self.controls = self.external
            self.memory = self.memory._replace(throttle=c.throttle, brake=c.brake, steer=c.steer)
            return
        self.controls, self.memory, _ = self._drive(t + j * h, self.state, self.v_target, self.dt - j * h, self.path,
                                                    self.memory, self.mp, self.road, self.cfg, self.k_us, h,
                                                    self.delay_line, self.follow_rate, self._drive_settings, self.coast)

    def begin_step(self) -> None:
        self._step_start = (self.state, self.forces, self.controls, self.memory)

    def act(self, sumo: Sumo, t: float) -> None:
        state, road = self.state, self.road
        self._step_start = (state, self.forces, self.controls, self.memory)  # begin_step inline
        if self.control_steps == 1 and self.external is None:  # the default: decide(t, 0) inline (t + 0 h is t, h dt)
            self.controls, self.memory, _ = self._drive(t, state, self.v_target, self.dt, self.path, self.memory,
                                                        self.mp, road, self.cfg, self.k_us, self.dt, self.delay_line,
                                                        self.follow_rate, self._drive_settings, self.coast)
            self.state, self.forces = self.step_vehicle(state, self.controls, road)
        else:
            for j in range(self.control_steps):
                self.decide(t, j)
                self.state, self.forces = self.step_vehicle(self.state, self.controls, road)
        self.push(sumo, t)

    def override(self, sumo: Sumo, t: float, controls: Controls) -> None:
        """Redo the coming step (already integrated and placed at t) with these controls."""
        self.state, self.forces, self.controls, self.memory = self._step_start
        self.external = controls
        self.act(sumo, t)

    def push(self, sumo: Sumo, t: float) -> None:
        """The pose for the coming step into SUMO: front bumper and heading."""
        self.external = None
        x, y, yaw, vx, vy, yaw_rate, _ = self.state
        if not math.isfinite(x + y + yaw + vx + vy + yaw_rate):
            raise SumoError(f"ego {self.id!r}: vehicle state became non-finite at t = {t:.2f} s")
        d = self._per_step[1]
        sumo.move(self.id, x + d * math.cos(yaw), y + d * math.sin(yaw), yaw)  # front_from_cog inline

    def snapshot(self) -> EgoSnapshot:
        return EgoSnapshot(self.state, self.forces, self.controls)

    def now(self) -> EgoSnapshot:
        """The model state now (where SUMO shows the car after the step just run), before the coming step."""
        if self._step_start is None:
            return self.snapshot()
        return EgoSnapshot(*self._step_start[:3])


def _take_over(ego: DynamicEgo, sumo: Sumo, t: float) -> None:
    """`DynamicEgo.start`: the model state from SUMO's, SUMO's car-following limits, the handover."""
    ego.status = EgoStatus("active", None, t, None)
    ego.route = sumo.route(ego.id)
    r = sumo.read(ego.id)
    x, y = cog_from_front(r.x_front, r.y_front, r.yaw, ego.mp.cog_to_front)
    ego.state = VehicleState(x, y, r.yaw, r.speed, 0.0, 0.0, gear_for_speed(r.speed, ego.mp))
    ego.grade = ego.road_conditions.clamp(r.slope)
    ego.handover = sumo.take_control(ego.id, ego.vehicle.length, ego.vehicle.width)
    accel, ego.cf_decel, sigma = sumo.accel_limits(ego.id)
    # Krauss dawdling lowers each step's wish by up to sigma accel dt: a wish that far below the
    # bound is still SUMO accelerating (a rate, not a target: read as a target it halves every
    # acceleration, the ego answering one step late)
    sigma = min(max(sigma, 0.0), 0.9)
    ego.cf_accel, ego.cf_accel_mean = accel * (1.0 - sigma), accel * (1.0 - 0.5 * sigma)
    ego.speed_factor, ego.max_speed = sumo.speed_limits(ego.id)
    ego._allowed: dict[str, float] = {}  # m/s per lane: the speed SUMO lets the ego drive there (static)
    ego.forces = derivatives(ego.state, ego.controls, ego.mp, ego.road_conditions.road(ego.grade, r.edge))[1]
    ego.delay_line = delay_line_for(ego.cfg)
    sumo.publish_speed(ego.id, r.speed, 0.0)
    ego.speed_in_last_step = ego.published_speed = r.speed


def _arrives(ego: DynamicEgo, sumo: Sumo, r: EgoReading) -> bool:
    """The front bumper reaches the end of the route within the next step (SUMO never ends a
    moved vehicle's trip: the ego is removed and its last row is the one before the end)."""
    path = ego.path
    if r.route_index < len(ego.route) - 1 or path is None or sumo.lane_edge(path.lanes[-1]) != ego.route[-1]:
        return False
    st = ego.state
    reach = ARRIVAL_MARGIN + st.vx * ego.dt
    if path.length - ego.memory.s > 3.0 * reach:  # still far (memory.s is one step old): skip the projection
        return False
    front = front_from_cog(st.x, st.y, st.yaw, ego.mp.cog_to_front)
    return path.length - path.project(*front, ego.memory.hint).s <= reach  # the next step would pass the end


class SumoDrivenEgo(_Agent):
    """SUMO drives; the row's model columns are derived from SUMO's motion (inverse model)."""

    def start(self, sumo: Sumo, t: float) -> None:
        self.status = EgoStatus("active", None, t, None)
        self.route = sumo.route(self.id)
        self.grade = self.road_conditions.clamp(sumo.read(self.id).slope)
        self.prev_yaw: float | None = None
        self.model = KinematicBicycle(self.mp)

    def before_step(self, sumo: Sumo, t: float) -> str | None:
        return self._read(sumo, t, motion=True)

    def act(self, sumo: Sumo, t: float) -> None:
        pass

    def row(self, sumo: Sumo, t: float) -> TrajectoryRow:
        """Pedals and forces from the inverse model of SUMO's acceleration, yaw rate from the
        heading, steer from the curvature (atan(L r / v)), vy = 0."""
        mp, r = self.mp, self.reading
        x, y = cog_from_front(r.x_front, r.y_front, r.yaw, mp.cog_to_front)
        yaw_rate = 0.0 if self.prev_yaw is None else math.remainder(r.yaw - self.prev_yaw, 2 * math.pi) / self.dt
        self.prev_yaw = r.yaw
        v, a = r.speed, r.acceleration
        road = self.road_conditions.road(self.grade, r.edge)
        gear = gear_for_speed(v, mp)
        f_aero, f_roll, f_grade = road_load(v, mp, road)
        inv = self.model.inverse(v, a, yaw_rate, road, gear)  # the inverse model, as the driver uses it
        ay = v * yaw_rate
        motion = MotionValues(
            x=x, y=y, yaw=r.yaw, vx=v, vy=0.0, yaw_rate=yaw_rate, ax=a, ay=ay, throttle=min(inv.throttle, 1.0),
            brake=min(inv.brake, 1.0), steer=inv.steer, delta=inv.wheel_angle, gear=gear + 1,
            rpm=engine_rpm(mp.ratios[gear] * v / mp.wheel_radius, mp, FloatOps), f_drive=inv.force + inv.brake * mp.brake_force,
            f_brake=inv.brake * mp.brake_force, f_aero=f_aero, f_roll=f_roll, f_grade=f_grade,
            f_yf=mp.mass * ay * mp.lr / mp.wheelbase, f_yr=mp.mass * ay * mp.lf / mp.wheelbase)
        return self._row(sumo, t, motion, False, False)


def act_batch(agents: list[DynamicEgo], sumo: Sumo, t: float, cache: dict) -> list[tuple[str, Exception]]:
    """`act` for many dynamic egos with their vehicle models as one numpy batch (the same physics;
    numpy's per-call cost makes a batch step with stacking cost ~1 ms + 9 us per ego against ~20 us
    per float-kernel step: the batch wins from about 80 egos). `cache` keeps the stacked parameters.
    Returns the egos whose pose SUMO refused, with the error."""
    key = tuple(a.id for a in agents)
    params = cache.get(key)
    if params is None:
        params = cache[key] = stack_params([a.mp for a in agents])
    first = agents[0]
    h = first.dt / first.control_steps
    for a in agents:
        a.begin_step()
    for j in range(first.control_steps):
        for a in agents:
            a.decide(t, j)
        states, forces = vehicle_step(stack_states([a.state for a in agents]),
                                      stack_fields(Controls, [a.controls for a in agents]), params,
                                      stack_fields(Road, [a.road for a in agents]), h, first.cfg.max_substep)
        for i, a in enumerate(agents):
            a.state, a.forces = unstack_state(states, i), Forces(*(float(f[i]) for f in forces))
    failed = []
    for a in agents:
        try:
            a.push(sumo, t)
        except SumoError as err:
            failed.append((a.id, err))
    return failed
