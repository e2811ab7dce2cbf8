"""Planning, once per SUMO step and ego: the reference path ahead (lanes SUMO rates best),
lane changes on it, and the speed to reach by the end of the step.

`plan()` is the one driver-side entry the co-simulation loop calls before the control periods
of a step (`drive()` then runs per control period). It reads SUMO only through `net` (the
adapter's cached network reads and `best_lanes`) and the step's `EgoReading`.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from typing import NamedTuple, Protocol, Sequence

from vdm_traffic.driver.bend_coast import bend_minima, coast_decel, coast_for_bend
from vdm_traffic.driver.driver import (DriverConfig, DriverMemory, LaneChange, lane_change_peak_curvature,
                                       lane_change_slope_curvature)
from vdm_traffic.driver.lane_choice import discretionary_ok, keeps_route, lane_change_length, lane_change_speed
from vdm_traffic.driver.longitudinal import COAST_MIN_SPEED
from vdm_traffic.driver.path import LanePath, build_path, plan_lanes, shape_length
from vdm_traffic.driver.reference import DrivePath, drive_path
from vdm_traffic.driver.sumo_wish import follow_target, intention, land_on, sumo_target
from vdm_traffic.driver.speed_profile import (accelerating_profile, body_window_min, braking_profile,
                                              curve_speed, drivable_curvature, full_lock_curvature,
                                              turn_speed)
from vdm_traffic.sumo.adapter import EgoReading, SumoError
from vdm_traffic.sumo.convert import front_from_cog
from vdm_traffic.vehicle.state import ModelParams, Road, VehicleState

PATH_AHEAD_TIME = 8.0  # s of driving a path covers beyond the look-ahead (rebuilt about this often)
PATH_AHEAD_MIN = 120.0  # m
PATH_BEHIND = 30.0  # m of the current lane behind the ego kept in the smoothed path
LOOKAHEAD_TIME = 2.0  # s: the look-ahead is the braking distance at curve_decel plus this much driving
LOOKAHEAD_EXTRA = 50.0  # m on top
KERNEL_TIME, KERNEL_MIN = 4.0, 30.0  # s, m: corners are spread over at most this much driving (no more cutting than needed)
BLEND_TIME, BLEND_MIN = 3.0, 40.0  # s, m: a rebuilt path returns from the ego's offset over this
PROFILE_WINDOW = 5.0  # m: the allowed speed is the lowest over this window (about a car length)
PROFILE_ACCEL = 2.6  # m/s^2: the profile rises no faster than this (out of and between curves)
PROFILE_LEAD = 0.5  # s: the profile is read this far ahead (the longitudinal filters' lag)
LOCK_STEER = 0.9  # |steer| from which the car is at (near) full lock and may turn tighter than its path
LOCK_EASE = 1.0  # m/s^2: above the speed its own turn allows at lock, the car slows at this (easing off, no brake pulse)
CURVE_BRAKE_MAX = 1.4  # x curve_decel: the hardest braking for a curve (a path rebuilt with a tighter line)
STANDSTILL_GAP = 1.0  # m (beyond SUMO's minGap): a car at standstill this close to a standing leader waits
STANDSTILL_LEADER_SPEED = 0.5  # m/s: a leader slower than this stands (or creeps)
LEADER_BRAKING = 2.0  # m/s^2: a leader slowing harder than this brakes (Krauss' dawdling slows by <= sigma accel)
CREEP_SPEED = 1.5  # m/s: a lane change SUMO waits for at standstill rolls on at this speed
CREEP_ROOM = 2.0  # m of path, and of gap to a leader, the creep needs
CREEP_END = 3.0  # m: this close to its lane's end the car is held there by SUMO
LC_COMMITTED = 0.35  # of a lane change's length: from here its body reaches into the target lane (quintic: 24 % of
# the offset), and a follower there that SUMO finds too close is left to brake for it (no abort mid-change)
DEFAULT_LANE_WIDTH = 3.2  # m, when the network does not say
DEFAULT_VEHICLE_WIDTH = 1.8  # m


def lookahead(v: float, decel: float) -> float:
    """Distance [m] the speed profile must cover: v^2/(2 decel) + LOOKAHEAD_TIME v + LOOKAHEAD_EXTRA."""
    return v * v / (2.0 * decel) + LOOKAHEAD_TIME * v + LOOKAHEAD_EXTRA


class PlanNetwork(Protocol):
    """What planning reads from SUMO (see `sumo.adapter.Sumo`)."""

    def lane_shape(self, lane: str) -> tuple[tuple[float, float], ...]: ...
    def lane_links(self, lane: str) -> tuple[tuple[str, str], ...]: ...
    def lane_edge(self, lane: str) -> str: ...
    def lane_length(self, lane: str) -> float: ...
    def edge_lane_count(self, edge: str) -> int: ...
    def best_lanes(self, veh: str) -> dict: ...


class Plan(NamedTuple):
    path: LanePath  # the reference path for the coming step
    memory: DriverMemory
    v_target: float  # m/s, speed to reach by the end of the coming step
    curve_limited: bool  # the driver slows below SUMO's wish for a curve ahead
    v_curve: float = float("inf")  # m/s, the speed the path allows at the end of the step
    rate: bool = False  # v_target is a rate from the present speed (drive: follow_rate), not a speed to hold
    coast: bool = False  # no drive force in the coming step (closing in on a braking leader): at most coasting


class PlanSettings(NamedTuple):
    """What `plan()` reads of the driver's settings and the vehicle every step, read once per (driver,
    vehicle) by `plan_settings` (a pydantic field read costs ~440 instructions in CPython 3.11)."""

    curve_decel: float  # m/s^2
    max_jerk: float | None  # m/s^3 (the longitudinal gains')
    accel_filter_time: float  # s
    hold_speed: float  # m/s
    cog_to_front: float  # m
    lane_change_confirm: float  # s
    lane_change_min_speed: float  # m/s
    bend_coast_loss: float  # s
    intent: tuple[float, float]  # (intent_decay m/s^2, intent_band m/s): sumo_wish.intention's


def plan_settings(cfg: DriverConfig, mp: ModelParams) -> PlanSettings:
    return PlanSettings(cfg.curve_decel, cfg.longitudinal.max_jerk, cfg.accel_filter_time, cfg.longitudinal.hold_speed,
                        mp.cog_to_front, cfg.lane_change_confirm, cfg.lane_change_min_speed, cfg.bend_coast_loss,
                        (cfg.intent_decay, cfg.intent_band))


_new_tuple = tuple.__new__  # what a NamedTuple's own __new__ calls, without its Python frame
if (DriverMemory._fields[12] != "v_intent" or DriverMemory._fields[17:] != ("curve_limited", "bend_coast")
        or [DriverMemory._fields[i] for i in (4, 6, 7, 14)] != ["steer", "s", "lane_change", "accel_ff"]
        or len(DriverMemory._fields) != 19 or len(EgoReading._fields) != 21
        or EgoReading._fields[12:16] != ("v_desired", "leader", "gap", "leader_speed")):  # plan() builds and unpacks them
    raise ImportError("planner.plan: DriverMemory or EgoReading changed its fields; update plan()")


def plan(net: PlanNetwork, ego_id: str, route: Sequence[str], reading: EgoReading, state: VehicleState,
         memory: DriverMemory, path: LanePath | None, cfg: DriverConfig, mp: ModelParams, t: float, dt: float,
         cf_accel: float, cf_decel: float, speed_in_last_step: float,
         vehicle_width: float = DEFAULT_VEHICLE_WIDTH, cf_accel_mean: float | None = None,
         follow: tuple[float, float] = (math.nan, math.nan), allowed_speed: float = math.inf,
         settings: PlanSettings | None = None, leader_then: tuple[str, float] = ("", math.nan),
         road: Road = Road()) -> Plan:
    """The plan for the coming step of ego `ego_id` at time t: path, memory, v_target.

    The speed to reach is SUMO's (next_target_speed), capped by the path's speed profile read
    at the front bumper's position at the end of the step, on the path it was built for; the
    cap never brakes harder than the vType's decel (SUMO itself may). `follow`: SUMO's followSpeed
    for the ego behind its leader at the state of the last step and now (nan: no leader; see
    follow_target). `allowed_speed`: the speed SUMO lets the ego drive on its lane, m/s (lane limit x
    speed factor, at most the vType's maxSpeed), on which an acceleration lands (land_on). `settings`:
    `plan_settings(cfg, mp)`, held by a caller that plans for the same car every step. `leader_then`:
    the leader's id and speed [m/s] at the last step (a braking leader is not sped up to). `road`: the
    grade the car is on (for its coasting deceleration into a bend, `bend_coast`)."""
    settings = plan_settings(cfg, mp) if settings is None else settings
    curve_decel, max_jerk, accel_filter_time, hold_speed, cog_to_front, _, _, bend_coast_loss, intent_of = settings
    decel = min(curve_decel, cf_decel)
    path, memory, fresh = _update_path(net, ego_id, route, reading, state, memory, path, cfg, mp, t, decel,
                                       vehicle_width, dt, settings)
    # the fields read below at once (a NamedTuple field read costs ~220 instructions, an unpacking ~10 per
    # field); the copy of memory made further down changes only v_intent, curve_limited and bend_coast
    vx = state.vx
    _, _, _, _, _, _, _, _, _, _, _, _, v_wanted, leader, gap, leader_speed, _, _, _, _, _ = reading
    (_, _, _, _, steer_then, _, s_then, lc, _, _, _, _, v_intent_then, _, accel_ff, _, _, limited_then,
     coasted_then) = memory
    v = vx if vx > 0.0 else 0.0
    # next_target_speed, and whether the wish is at a bound (wish_bound != 0: a rate, not a target)
    v_sumo, at_bound = sumo_target(v_wanted, speed_in_last_step, vx, cf_accel, cf_decel, dt, cf_accel_mean)
    v_follow = follow_target(v_wanted, speed_in_last_step, vx, follow[0], follow[1], cf_accel, cf_decel, dt,
                             cf_accel_mean)
    if v_follow is not None:  # the leader bound SUMO's wish: its model, asked for now
        v_sumo, at_bound = v_follow
    v_sumo = intent = intention(v_sumo, memory, cfg, dt, at_bound, gap, intent_of)
    # memory.s is the last control period's projection (one step old) unless the path is new
    s_end = s_then + (1.0 if fresh else 2.0) * v * dt
    smoothed = isinstance(path, DrivePath)
    if smoothed:  # the body from the CoG to the front bumper is in what it allows
        v_end, v_body, v_lead, v_firm = path.profile_speeds(s_end, s_end - cog_to_front, s_end + PROFILE_LEAD * v)
        v_here = min(v_end, v_body)
        # the speed read PROFILE_LEAD ahead is due then, not by the end of this step: on the profile's
        # braking ramp that asks for the ramp's own deceleration (curve_decel), not a step to it
        v_step = v + (v_lead - v) * dt / (dt + PROFILE_LEAD) if v_lead < v else v_lead
        v_curve = min(v_here, v_step)
        if abs(steer_then) >= LOCK_STEER:
            # at full lock the car may turn tighter than its path (steering back onto a line drawn tighter
            # than it can turn): no faster than the turn it drives allows; a step over it is eased off at
            # LOCK_EASE, not braked away (holding the present speed was not enough: the speed loop's lag
            # let it creep up at ~1 m/s^2, a_y 4.8 m/s^2)
            v_turn = turn_speed(state.yaw_rate, v, state.vy, PROFILE_ACCEL, cfg.curve_lateral_accel,
                                cfg.curve_lateral_accel_high, cfg.curve_speed_low, cfg.curve_speed_high)
            v_curve = min(v_curve, max(v_turn, v - LOCK_EASE * dt))
    else:
        v_curve = path.speed_cap(s_end, cfg.curve_lateral_accel, decel)
    # a late-seen curve (a path rebuilt with a tighter line: firm, not harsh); too fast for firm braking
    # to reach the curve's speed in time (above the profile braked at that rate, e.g. inserted by SUMO
    # just before a corner): as hard as the vType's decel allows, until firm braking will do
    late = vx > v_firm if smoothed else False
    firm = cf_decel if late else CURVE_BRAKE_MAX * decel
    floor = vx - min(cf_decel, firm) * dt
    capped = v_curve < floor
    if capped:
        v_curve = floor
    curve_limited = v_curve < v_sumo
    v_target = v_curve if curve_limited else v_sumo
    # the cap's braking, and SUMO accelerating at its bound: rates from the present speed, not speeds to
    # hold (fed back as speed errors they came out k_p a dt stronger, or shaped as small errors weaker:
    # a dawdling SUMO's 1.95 m/s^2 became 1.71)
    rate = (capped and curve_limited) or (not curve_limited and at_bound and v_sumo > vx)
    # a bend that needs a little less speed: off the throttle early enough to roll into it (no brake, no
    # two pedal switches), where that costs little time
    bend = smoothed and v > COAST_MIN_SPEED and bend_coast_loss > 0.0 and coast_for_bend(
        s_end, v, path.bends, lambda: coast_decel(v, state.gear, mp, road), decel, bend_coast_loss, coasted_then)
    if bend and v_target > vx:
        curve_limited = True  # slower than SUMO's wish, for a curve ahead
    if curve_limited != limited_then or intent != v_intent_then or bend != coasted_then:
        # _replace(v_intent=.., curve_limited=.., bend_coast=..) positionally (one copy; the fields' order checked at import)
        memory = _new_tuple(DriverMemory, (*memory[:12], intent, *memory[13:17], curve_limited, bend))
    coast = bend or (v_follow is not None and leader == leader_then[0]
                     and leader_speed < leader_then[1] - LEADER_BRAKING * dt)
    if coast:
        # behind a braking leader that binds SUMO's wish: Krauss alternates its bounds there (brake hard, accelerate
        # a few tenths of a second, brake again: the roundabout's entry); a driver seeing the brake lights keeps off
        # (and one rolling into a bend)
        if v_target > vx:
            v_target, rate = vx, False
    peak = lane_change_peak_curvature(lc, s_then) if lc is not None else 0.0
    if peak > 0.0:  # no faster than the change's profile allows (begun in a queue: 8 m long, ~2.8 m/s), landing on it
        v_lc = lane_change_speed(peak, v_curve, cfg.lane_change_lateral_accel, cfg.curve_lateral_accel)
        allowed_speed = min(allowed_speed, v_lc)
        if v_target > v_lc:  # (above it: eased off, as at full lock)
            v_target, rate = max(v_lc, min(v_target, vx - LOCK_EASE * dt)), False
    if max_jerk is not None:
        lag = 0.5 * dt if rate else accel_filter_time  # a rate is not low-passed: only its own steps' half step
        v_target = land_on(v_target, allowed_speed, vx, accel_ff, lag, max_jerk, dt)
    if vx <= hold_speed and gap < STANDSTILL_GAP and leader_speed < STANDSTILL_LEADER_SPEED:
        # at standstill close behind a leader that (nearly) stands: SUMO's safe speed nudges the car a
        # few centimetres each time the leader rolls a little (0.1 m/s for a step: a throttle pulse, then
        # the brake again; Hamburg's queues, 2.6 pedal switches per minute); a driver waits for room
        v_target, rate = 0.0, False
    if lc is not None and v_target < CREEP_SPEED and _may_creep(net, reading, path, memory):
        # SUMO holds a car at its lane's end until it has changed lanes (at once, for SUMO); a change
        # that progresses with distance needs the car to roll: creep on along the target lane's path,
        # so SUMO moves it over at mid-change
        v_target, rate = min(CREEP_SPEED, vx + cf_accel * dt), False
    return _new_tuple(Plan, (path, memory, v_target, curve_limited, v_curve, rate, coast))


def _may_creep(net: PlanNetwork, r: EgoReading, path: LanePath, memory: DriverMemory) -> bool:
    """Held at the end of the lane it leaves for a change the route needs, with the target lane's
    path ahead and no leader close."""
    return (_held_at_end(net, r) and r.wish_strategic and path.length - memory.s > CREEP_ROOM
            and not r.gap < CREEP_ROOM)


def _held_at_end(net: PlanNetwork, r: EgoReading) -> bool:
    """SUMO holds the car at its lane's end (a lane that ends on its route: it waits for a change)."""
    return bool(r.lane) and net.lane_length(r.lane) - r.lane_pos < CREEP_END


def _update_path(net: PlanNetwork, ego_id: str, route: Sequence[str], r: EgoReading, state: VehicleState,
                 memory: DriverMemory, path: LanePath | None, cfg: DriverConfig, mp: ModelParams,
                 t: float, decel: float, width: float, dt: float, settings: PlanSettings
                 ) -> tuple[LanePath, DriverMemory, bool]:
    v = state.vx
    v = v if v > 0.0 else 0.0
    need = lookahead(v, decel)
    ahead = max(need + v * PATH_AHEAD_TIME, PATH_AHEAD_MIN)
    lc = memory.lane_change
    if lc is not None and lc.done(memory.s):
        memory = memory._replace(lane_change=None, last_lane_change_end=t)
    elif (lc is not None and r.lane and r.blocked & (1 if lc.initial_offset < 0.0 else 2)
          and r.lane != path.lane_at(memory.s) and not _held_at_end(net, r)
          and not (r.blocked & (4 if lc.initial_offset < 0.0 else 8)
                   and memory.s - lc.start_s >= LC_COMMITTED * lc.length)):
        # SUMO still has the ego on the lane it leaves and a change now would be blocked (a car
        # alongside, no gap; SUMO changes lanes only into a gap): back to the lane it leaves, the
        # same way (SUMO asks again when there is a gap, after the cooldown). Not where SUMO holds
        # the car at the end of its lane: there the change waits (standing, it does not progress)
        # and creeps on when SUMO sees a gap again; going back and starting anew each time, the
        # 8 m from standstill never fitted a gap of dense traffic (highway_merge, seed 1: the ego
        # stood at the merge lane's end for 200 s). Nor past LC_COMMITTED of the change when only
        # the target lane's follower blocks it (SUMO judges an instantaneous change): a merge
        # called off half-way swerved back at 2.7 m/s^2 and stopped at the merge lane's end (seed 3)
        path, memory = _change_to(net, ego_id, route, r, r.lane, None, path, memory, _front(state, mp), cfg, mp,
                                  decel, width, v, ahead)
        return path, memory._replace(last_lane_change_end=t), True
    lane = r.lane
    on_normal_lane = bool(lane) and not lane.startswith(":")
    wish = r.lane_change_wish
    if wish != memory.wish:
        memory = memory._replace(wish=wish, wish_since=t)
    fresh = False
    if memory.lane_change is None:
        target = r.lane_index + wish
        # (read only for a wish: without one the test below fails on `wish` first)
        confirmed = wish and (r.wish_urgent or t - memory.wish_since >= settings.lane_change_confirm)
        moving = wish and (r.wish_strategic or state.vx >= settings.lane_change_min_speed)
        if (wish and confirmed and moving and on_normal_lane
                and t - memory.last_lane_change_end >= cfg.lane_change_cooldown
                and 0 <= target < net.edge_lane_count(r.edge)):
            best = net.best_lanes(ego_id)
            target_lane = f"{r.edge}_{target}"
            if r.wish_strategic or (keeps_route(best, r.lane, target_lane, ahead)
                                    and discretionary_ok(memory, cfg, target_lane, t, path, v)):
                path, memory = _change_to(net, ego_id, route, r, target_lane, best.get(target_lane), path, memory,
                                          _front(state, mp), cfg, mp, decel, width, v, ahead)
                memory, fresh = memory._replace(lc_from=r.lane, lc_started=t), True
        elif path is None or (on_normal_lane and r.edge not in path.edges):  # (r.edge: its lane's edge, as read)
            # a new edge the path does not cover (a neighbour lane of a covered edge is only a deviation)
            raw = path_from(net, ego_id, route, r.lane, r.route_index, ahead + max(r.lane_pos, 0.0))
            front = _front(state, mp)
            path = reference_path(net, raw, front, "here", cfg, decel, width, v, **_body(mp))
            memory, fresh = _on(path, front, memory, max(r.lane_pos, 0.0)), True
    if not fresh and path is not None and memory.hint is not None:
        remaining = path.length - memory.s
        if remaining < need and net.lane_edge(path.lanes[-1]) != route[-1]:
            # from the lane PATH_BEHIND back on the old path: the line the ego drives now (a junction's
            # turn spread beyond it) stays in the new one, not only the lanes ahead of it
            here = path.lanes.index(path.lane_at(memory.s))
            first = path.lanes.index(path.lane_at(max(memory.s - PATH_BEHIND, path.lane_starts[0])))
            start = path.lane_starts[first]
            raw = path_from(net, ego_id, route, path.lanes[here], r.route_index, ahead + memory.s - start,
                            behind=path.lanes[first:here])
            previous = path if isinstance(path, DrivePath) else None
            old_offset = path.offset_at(memory.s) if previous is not None else 0.0
            front = _front(state, mp)
            path = reference_path(net, raw, front, old_offset, cfg, decel, width, v, previous, start, **_body(mp))
            memory, fresh = _on(path, front, memory, memory.s - start), True
    if path is None:
        raise SumoError(f"ego {ego_id!r}: no reference path")
    return path, memory, fresh


def _change_to(net: PlanNetwork, ego_id: str, route: Sequence[str], r: EgoReading, lane: str, best,
               path: LanePath | None, memory: DriverMemory, front: tuple[float, float], cfg: DriverConfig,
               mp: ModelParams, decel: float, width: float, v: float, ahead: float) -> tuple["DrivePath", DriverMemory]:
    """A lane change to `lane` (of the ego's edge, or the lane it is on, to abort one): the path along
    it and the offset profile from where the ego drives now, starting along the line driven so far."""
    raw = path_from(net, ego_id, route, lane, r.route_index, ahead + max(r.lane_pos, 0.0), best)
    new = reference_path(net, raw, front, None, cfg, decel, width, v, **_body(mp))
    proj = new.project(*front, new.node_hint(r.lane_pos))
    length = lane_change_length(abs(proj.offset), v, cfg, max(memory.accel, 0.0), v_limit(net, raw))
    slope = bend = 0.0
    if path is not None:
        slope = math.remainder(path.heading(memory.s) + lane_change_slope_curvature(memory.lane_change, memory.s)[0]
                               - new.heading(proj.s), 2.0 * math.pi)
        bend = (path.curvature(memory.s) + lane_change_slope_curvature(memory.lane_change, memory.s)[1]
                - new.curvature(proj.s))
    change = LaneChange(proj.s, length, proj.offset, slope, bend)
    return new, memory._replace(lane_change=change, hint=proj.segment, s=proj.s, lat_integral=0.0)


def _body(mp: ModelParams) -> dict[str, float]:
    return {"cog_to_front": mp.cog_to_front, "lr": mp.lr,
            "max_curvature": full_lock_curvature(mp.wheelbase, mp.max_steer)}


def _front(state: VehicleState, mp: ModelParams) -> tuple[float, float]:
    """The front bumper's position (computed only when a path is (re)built: no object per step)."""
    return front_from_cog(state.x, state.y, state.yaw, mp.cog_to_front)


def _on(path: "DrivePath", front: tuple[float, float], memory: DriverMemory, s_guess: float) -> DriverMemory:
    """Memory with the projection of the front bumper onto the new path (no stale arc length)."""
    proj = path.project(*front, path.node_hint(s_guess))
    return memory._replace(hint=proj.segment, s=proj.s)


def reference_path(net: PlanNetwork, raw: LanePath, front: tuple[float, float], offset, cfg: DriverConfig,
                   decel: float, width: float, v: float, previous: DrivePath | None = None,
                   shift: float = 0.0, cog_to_front: float = 0.0, lr: float = 0.0,
                   max_curvature: float = math.inf) -> "DrivePath":
    """The smoothed path over the centreline path `raw`, with its speed profile. `offset`: the
    offset from the centreline the line keeps at the ego (a number: the reference driven so far;
    "here": where the ego is, within the corridor; None: the centreline, for a lane change).
    `previous`: the path driven so far over the same lanes (arc length = raw's + shift), which the
    new one continues (see `drive_path`)."""
    proj = raw.project(*front)
    widths = [lane_width(net, lane) for lane in raw.lanes]
    corridor = [max(0.5 * (w - width), 0.0) for w in widths]
    s_car = proj.s
    if offset == "here":
        lane_e = corridor[max(bisect_right(raw.lane_starts, s_car) - 1, 0)]
        offset = min(max(proj.offset, -lane_e), lane_e)
    blend = max(BLEND_MIN, BLEND_TIME * v)
    longest = max(KERNEL_MIN, KERNEL_TIME * max(v, v_limit(net, raw)))
    path = drive_path(raw, corridor, s_car - PATH_BEHIND, s_car, float(offset or 0.0), blend, longest,
                      previous=previous, shift=shift)
    # the CoG's circle is tighter than the line the front bumper follows (it is the CoG's a_y that is felt),
    # but never tighter than the car's full-lock circle
    v_allowed = curve_speed(drivable_curvature(path.kappa, cog_to_front, lr, max_curvature), cfg.curve_lateral_accel, cfg.curve_lateral_accel_high, cfg.curve_speed_low,
                            cfg.curve_speed_high)
    ds = path.node_spacing
    v_allowed = accelerating_profile(body_window_min(v_allowed, ds, PROFILE_WINDOW), ds, PROFILE_ACCEL)
    profile = braking_profile(v_allowed, ds, decel)
    path.profile = profile.tolist()
    path.bends = bend_minima(profile, path.s[0], ds)
    path.firm_profile = braking_profile(v_allowed, ds, CURVE_BRAKE_MAX * decel).tolist()
    return path


def v_limit(net: PlanNetwork, raw: LanePath) -> float:
    """The highest lane speed limit on the path (0 when the network does not say)."""
    get = getattr(net, "lane_max_speed", None)
    return max((get(lane) for lane in raw.lanes), default=0.0) if get is not None else 0.0


def lane_width(net: PlanNetwork, lane: str) -> float:
    get = getattr(net, "lane_width", None)
    if get is None:
        return DEFAULT_LANE_WIDTH
    w = get(lane)
    return w if w > 0.0 else DEFAULT_LANE_WIDTH


def path_from(net: PlanNetwork, ego_id: str, route: Sequence[str], lane: str, route_index: int, ahead: float,
              best=None, behind: Sequence[str] = ()) -> LanePath:
    """The reference path from the start of `lane` (or of the lanes `behind` it, which lead to it)
    along the route, `ahead` m long from its start (or to the route end), through the lanes SUMO
    rates best for the route where it says."""
    if not lane:
        raise SumoError(f"ego {ego_id!r} is off the road network")
    if best is None and not lane.startswith(":"):
        best = net.best_lanes(ego_id).get(lane)
    back = sum(shape_length(net.lane_shape(b)) for b in behind)
    lanes = plan_lanes(net, lane, route, route_index, ahead - back, best.lanes if best else ())
    return build_path(net, [*behind, *lanes])
