"""Planning, once per SUMO step and ego: the reference path ahead (lanes SUMO rates best),
lane changes on it, and the speed to reach by the end of the step.

`plan()` is the one driver-side entry the co-simulation loop calls before the control periods
of a step (`drive()` then runs per control period). It reads SUMO only through `net` (the
adapter's cached network reads and `best_lanes`) and the step's `EgoReading`.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

from vdm_traffic.driver.bend_coast import HOLD_TIME, coast_decel, coast_for_bend, hold_for_bend
from vdm_traffic.driver.driver import DriverConfig, DriverMemory, lane_change_peak_curvature
from vdm_traffic.driver.lane_choice import lane_change_speed
from vdm_traffic.driver.longitudinal import COAST_MIN_SPEED
from vdm_traffic.driver.path import LanePath
from vdm_traffic.driver.path_update import (CURVE_BRAKE_MAX, PROFILE_ACCEL, PlanNetwork, held_at_end,
                                            update_path)
from vdm_traffic.driver.reference import DrivePath
from vdm_traffic.driver.sumo_wish import follow_target, intention, land_on, sumo_target
from vdm_traffic.driver.speed_profile import turn_speed
from vdm_traffic.sumo.adapter import EgoReading
from vdm_traffic.vehicle.state import ModelParams, Road, VehicleState

PROFILE_LEAD = 0.5  # s: the profile is read this far ahead (the longitudinal filters' lag)
LOCK_STEER = 0.9  # |steer| from which the car is at (near) full lock and may turn tighter than its path
LOCK_EASE = 1.0  # m/s^2: above the speed its own turn allows at lock, the car slows at this (easing off, no brake pulse)
STANDSTILL_GAP = 1.0  # m (beyond SUMO's minGap): a car at standstill this close to a standing leader waits
STANDSTILL_LEADER_SPEED = 0.5  # m/s: a leader slower than this stands (or creeps)
LEADER_BRAKING = 2.0  # m/s^2: a leader slowing harder than this brakes (Krauss' dawdling slows by <= sigma accel)
CREEP_SPEED = 1.5  # m/s: a lane change SUMO waits for at standstill rolls on at this speed
CREEP_ROOM = 2.0  # m of path, and of gap to a leader, the creep needs
DEFAULT_VEHICLE_WIDTH = 1.8  # m


class Plan(NamedTuple):
    path: LanePath  # the reference path for the coming step
    memory: DriverMemory
    v_target: float  # m/s, speed to reach by the end of the coming step
    curve_limited: bool  # the driver slows below SUMO's wish for a curve ahead
    v_curve: float = float("inf")  # m/s, the speed the path allows at the end of the step
    rate: bool = False  # v_target is a rate from the present speed (drive: follow_rate), not a speed to hold
    coast: bool = False  # no drive force in the coming step (closing in on a braking leader): at most coasting
    leader: tuple[str, float, float] = ("", float("nan"), float("nan"))  # the leader followed: id, speed m/s, gap m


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
    bend_hold_rise: float  # m/s


def plan_settings(cfg: DriverConfig, mp: ModelParams) -> PlanSettings:
    return PlanSettings(cfg.curve_decel, cfg.longitudinal.max_jerk, cfg.accel_filter_time, cfg.longitudinal.hold_speed,
                        mp.cog_to_front, cfg.lane_change_confirm, cfg.lane_change_min_speed, cfg.bend_coast_loss,
                        (cfg.intent_decay, cfg.intent_band), cfg.bend_hold_rise)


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
         settings: PlanSettings | None = None, leader_then: tuple[str, float, float] = ("", math.nan, math.nan),
         road: Road = Road()) -> Plan:
    """The plan for the coming step of ego `ego_id` at time t: path, memory, v_target.

    The speed to reach is SUMO's (next_target_speed), capped by the path's speed profile read
    at the front bumper's position at the end of the step, on the path it was built for; the
    cap never brakes harder than the vType's decel (SUMO itself may). `follow`: SUMO's followSpeed
    for the ego behind its leader at the state of the last step and now (nan: no leader; see
    follow_target). `allowed_speed`: the speed SUMO lets the ego drive on its lane, m/s (lane limit x
    speed factor, at most the vType's maxSpeed), on which an acceleration lands (land_on). `settings`:
    `plan_settings(cfg, mp)`, held by a caller that plans for the same car every step. `leader_then`:
    the leader the last plan followed, its id, speed [m/s] and gap [m] (a braking leader is not sped up to;
    one SUMO drops while it has the car on a lane off its path is kept: `Plan.leader`). `road`: the
    grade the car is on (for its coasting deceleration into a bend, `bend_coast`)."""
    settings = plan_settings(cfg, mp) if settings is None else settings
    curve_decel, max_jerk, accel_filter_time, hold_speed, cog_to_front, _, _, bend_coast_loss, intent_of, hold_rise = \
        settings
    decel = min(curve_decel, cf_decel)
    path, memory, fresh = update_path(net, ego_id, route, reading, state, memory, path, cfg, mp, t, decel,
                                      vehicle_width, settings.lane_change_confirm, settings.lane_change_min_speed)
    # the fields read below at once (a NamedTuple field read costs ~220 instructions, an unpacking ~10 per
    # field); the copy of memory made further down changes only v_intent, curve_limited and bend_coast
    vx = state.vx
    _, _, _, _, _, _, _, _, _, _, _, _, v_wanted, leader, gap, leader_speed, _, _, _, _, _ = reading
    (_, _, _, _, steer_then, _, s_then, lc, _, _, _, _, v_intent_then, braking_then, accel_ff, _, _, limited_then,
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
    # braking for a bend, with the next one close and slower than the car now: no throttle for the profile's
    # small rise between them (brake, throttle, brake: two switches for ~0.03 s; Monaco's S-bends)
    hold = (not bend and braking_then and smoothed and v > COAST_MIN_SPEED and hold_rise > 0.0
            and hold_for_bend(s_end, v, path.bends, path.top_speed, HOLD_TIME * v, hold_rise, v_sumo))
    if (bend or hold) and v_target > vx:
        curve_limited = True  # slower than SUMO's wish, for a curve ahead
    if curve_limited != limited_then or intent != v_intent_then or bend != coasted_then:
        # _replace(v_intent=.., curve_limited=.., bend_coast=..) positionally (one copy; the fields' order checked at import)
        memory = _new_tuple(DriverMemory, (*memory[:12], intent, *memory[13:17], curve_limited, bend))
    coast = bend or hold or (v_follow is not None and leader == leader_then[0]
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
    if v_target < CREEP_SPEED and (lc is not None and _may_creep(net, reading, path, memory) or (
            v_target <= vx and not reading.lane and path.length - memory.s > CREEP_ROOM)):
        # SUMO holds a car at its lane's end until it has changed lanes (at once, for SUMO); a change
        # that progresses with distance needs the car to roll: creep on along the target lane's path,
        # so SUMO moves it over at mid-change. And off the network SUMO's wish may decay to 0 (Monaco
        # veh500, seed 3, stood 217 s there after a change begun at a short lane's end): creep on along the
        # path until SUMO has the car on a lane again (not where SUMO still accelerates it: a rate there)
        v_target, rate = min(CREEP_SPEED, vx + cf_accel * dt), False
    followed = (leader, leader_speed, gap)
    if leader_then[0] and leader != leader_then[0] and reading.lane not in path.lanes:
        # SUMO has the car on a lane its path does not take (a lane split in a junction: both internal lanes
        # start where the car is, SUMO takes the first), so its leader there is not the car's: the one last
        # followed is kept, at its gap dead-reckoned, until SUMO has the car on its path again (Ingolstadt,
        # seed 1: a car standing 11 m ahead was dropped for one 103 m ahead, and the ego drove into it)
        kept_id, kept_speed, kept_gap = leader_then
        kept_gap -= (v - kept_speed) * dt
        if not gap <= kept_gap and net.exists(kept_id):  # (no leader now: gap nan)
            v_kept = net.follow_speed(ego_id, vx, kept_gap if kept_gap > 0.0 else 0.0, kept_speed, kept_id)
            if v_kept < v_target:
                v_target, rate = v_kept, False
            followed = (kept_id, kept_speed, kept_gap)
    return _new_tuple(Plan, (path, memory, v_target, curve_limited, v_curve, rate, coast, followed))


def _may_creep(net: PlanNetwork, r: EgoReading, path: LanePath, memory: DriverMemory) -> bool:
    """Held at the end of the lane it leaves for a change the route needs, with the target lane's
    path ahead and no leader close."""
    return (held_at_end(net, r) and r.wish_strategic and path.length - memory.s > CREEP_ROOM
            and not r.gap < CREEP_ROOM)
