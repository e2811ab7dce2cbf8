"""The reference path a planned step drives on: built from the lanes SUMO rates best along the route,
smoothed within the lane corridors with its speed profile (`reference_path`), extended before it runs
short, rebuilt for a lane change and for one called off (`update_path`, once per step from `planner.plan`).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from typing import Protocol, Sequence

from vdm_traffic.driver.bend_coast import bend_minima
from vdm_traffic.driver.driver import DriverConfig, DriverMemory, LaneChange, lane_change_slope_curvature
from vdm_traffic.driver.lane_choice import discretionary_ok, keeps_route, lane_change_length
from vdm_traffic.driver.path import LanePath, build_path, plan_lanes, shape_length
from vdm_traffic.driver.reference import DrivePath, drive_path
from vdm_traffic.driver.speed_profile import (accelerating_profile, body_window_min, braking_profile,
                                              curve_speed, drivable_curvature, full_lock_curvature)
from vdm_traffic.sumo.adapter import EgoReading, SumoError
from vdm_traffic.sumo.convert import front_from_cog
from vdm_traffic.vehicle.state import ModelParams, VehicleState

PATH_AHEAD_TIME = 8.0  # s of driving a path covers beyond the look-ahead (rebuilt about this often)
PATH_AHEAD_MIN = 120.0  # m
PATH_BEHIND = 30.0  # m of the current lane behind the ego kept in the smoothed path
LOOKAHEAD_TIME = 2.0  # s: the look-ahead is the braking distance at curve_decel plus this much driving
LOOKAHEAD_EXTRA = 50.0  # m on top
KERNEL_TIME, KERNEL_MIN = 4.0, 30.0  # s, m: corners are spread over at most this much driving (no more cutting than needed)
BLEND_TIME, BLEND_MIN = 3.0, 40.0  # s, m: a rebuilt path returns from the ego's offset over this
PROFILE_WINDOW = 5.0  # m: the allowed speed is the lowest over this window (about a car length)
PROFILE_ACCEL = 2.6  # m/s^2: the profile rises no faster than this (out of and between curves)
CURVE_BRAKE_MAX = 1.4  # x curve_decel: the hardest braking for a curve (a path rebuilt with a tighter line)
CREEP_END = 3.0  # m: this close to its lane's end the car is held there by SUMO
LC_COMMITTED = 0.35  # of a lane change's length: from here its body reaches into the target lane (quintic: 24 % of
# the offset), and a follower there that SUMO finds too close is left to brake for it (no abort mid-change)
DEFAULT_LANE_WIDTH = 3.2  # m, when the network does not say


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
    def exists(self, veh: str) -> bool: ...
    def follow_speed(self, veh: str, speed: float, gap: float, leader_speed: float, leader: str) -> float: ...


def held_at_end(net: PlanNetwork, r: EgoReading) -> bool:
    """SUMO holds the car at its lane's end (a lane that ends on its route: it waits for a change)."""
    return bool(r.lane) and net.lane_length(r.lane) - r.lane_pos < CREEP_END


def update_path(net: PlanNetwork, ego_id: str, route: Sequence[str], r: EgoReading, state: VehicleState,
                 memory: DriverMemory, path: LanePath | None, cfg: DriverConfig, mp: ModelParams,
                 t: float, decel: float, width: float, confirm: float, min_speed: float
                 ) -> tuple[LanePath, DriverMemory, bool]:
    v = state.vx
    v = v if v > 0.0 else 0.0
    need = lookahead(v, decel)
    ahead = max(need + v * PATH_AHEAD_TIME, PATH_AHEAD_MIN)
    lc = memory.lane_change
    if lc is not None and lc.done(memory.s):
        memory = memory._replace(lane_change=None, last_lane_change_end=t)
    elif (lc is not None and r.lane and r.blocked & (1 if lc.initial_offset < 0.0 else 2)
          and r.lane != path.lane_at(memory.s) and not held_at_end(net, r)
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
        confirmed = wish and (r.wish_urgent or t - memory.wish_since >= confirm)
        moving = wish and (r.wish_strategic or state.vx >= min_speed)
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
    # held at its lane's end the car creeps through the change (planner: CREEP_SPEED): the shortest one. Planned
    # for the acceleration of a creep pulse before it (1.97 m/s^2 up to the lane's limit) a change there was
    # 48.8 m long, and the car left the network beyond the lane's end, SUMO's wish decaying to 0 (Bologna, seed 1)
    accel = 0.0 if held_at_end(net, r) else max(memory.accel, 0.0)
    length = lane_change_length(abs(proj.offset), v, cfg, accel, v_limit(net, raw))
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
