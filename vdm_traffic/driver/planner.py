"""Planning, once per SUMO step and ego: the reference path ahead (lanes SUMO rates best),
lane changes on it, and the speed to reach by the end of the step.

`plan()` is the one driver-side entry the co-simulation loop calls before the control periods
of a step (`drive()` then runs per control period). It reads SUMO only through `net` (the
adapter's cached network reads and `best_lanes`) and the step's `EgoReading`.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol, Sequence

from vdm_traffic.driver.driver import DriverConfig, DriverMemory, LaneChange
from vdm_traffic.driver.path import LanePath, build_path, plan_lanes
from vdm_traffic.sumo.adapter import EgoReading, SumoError
from vdm_traffic.sumo.convert import front_from_cog
from vdm_traffic.vehicle.state import ModelParams, VehicleState

PATH_AHEAD_TIME = 8.0  # s of driving the reference path covers (at least PATH_AHEAD_MIN m)
PATH_AHEAD_MIN = 120.0  # m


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


def next_target_speed(v_wanted: float, v_then: float, v_now: float, accel: float, decel: float, dt: float) -> float:
    """The speed to reach one step from now, from SUMO's wanted speed.

    SUMO computed `v_wanted` (getSpeedWithoutTraCI) during the last step from the state it had
    then (speed `v_then`): Krauss-style, v_wanted = clip(v_free, v_then - decel dt, v_then + accel dt).
    Where it is inside that band it is an absolute target (speed limit, safe speed behind a
    leader) and is followed as such; where it sits at a bound SUMO is accelerating or braking
    as hard as it allows, and that rate is applied from the present speed. (Taking the value
    as the next target everywhere halves every braking; taking its rate everywhere
    oscillates at speed limits.)
    """
    band = 1e-3
    if v_wanted >= v_then + accel * dt - band:
        return v_now + (v_wanted - v_then)
    if v_wanted <= v_then - decel * dt + band:
        v = v_now + (v_wanted - v_then)
        return v if v > 0.0 else 0.0
    return v_wanted


def plan(net: PlanNetwork, ego_id: str, route: Sequence[str], reading: EgoReading, state: VehicleState, memory: DriverMemory,
         path: LanePath | None, cfg: DriverConfig, mp: ModelParams, t: float, dt: float, cf_accel: float,
         cf_decel: float, speed_in_last_step: float) -> Plan:
    """The plan for the coming step of ego `ego_id` at time t: path, memory, v_target."""
    path, memory = _update_path(net, ego_id, route, reading, state, memory, path, cfg, mp, t)
    v_sumo = next_target_speed(reading.v_desired, speed_in_last_step, state.vx, cf_accel, cf_decel, dt)
    cap = path.speed_cap(memory.s, cfg.curve_lateral_accel, cfg.curve_decel)
    curve_limited = cap < v_sumo
    return Plan(path, memory, cap if curve_limited else v_sumo, curve_limited)


def _update_path(net: PlanNetwork, ego_id: str, route: Sequence[str], r: EgoReading, state: VehicleState,
                 memory: DriverMemory, path: LanePath | None, cfg: DriverConfig, mp: ModelParams,
                 t: float) -> tuple[LanePath, DriverMemory]:
    ahead = state.vx * PATH_AHEAD_TIME
    ahead = ahead if ahead > PATH_AHEAD_MIN else PATH_AHEAD_MIN
    lc = memory.lane_change
    if lc is not None and lc.done(memory.s):
        memory = memory._replace(lane_change=None, last_lane_change_end=t)
    on_normal_lane = bool(r.lane) and not r.lane.startswith(":")
    wish = r.lane_change_wish
    if wish != memory.wish:
        memory = memory._replace(wish=wish, wish_since=t)
    if memory.lane_change is None:
        target = r.lane_index + wish
        confirmed = r.wish_urgent or t - memory.wish_since >= cfg.lane_change_confirm
        moving = r.wish_strategic or state.vx >= cfg.lane_change_min_speed
        if (wish and confirmed and moving and on_normal_lane
                and t - memory.last_lane_change_end >= cfg.lane_change_cooldown
                and 0 <= target < net.edge_lane_count(r.edge)):
            best = net.best_lanes(ego_id)
            target_lane = f"{r.edge}_{target}"
            if r.wish_strategic or keeps_route(best, r.lane, target_lane, ahead):
                path = path_from(net, ego_id, route, target_lane, r.route_index, ahead + r.lane_pos,
                                 best.get(target_lane))
                proj = path.project(*front_from_cog(state.x, state.y, state.yaw, mp.cog_to_front))
                length = max(cfg.lane_change_min_length, state.vx * cfg.lane_change_time)
                memory = memory._replace(lane_change=LaneChange(proj.s, length, proj.offset),
                                         hint=proj.segment, s=proj.s, lat_integral=0.0)
        elif path is None or (on_normal_lane and net.lane_edge(r.lane) not in path.edges):
            # a new edge the path does not cover (a neighbour lane of a covered edge is only a deviation)
            path = path_from(net, ego_id, route, r.lane, r.route_index, ahead + max(r.lane_pos, 0.0))
            memory = memory._replace(hint=None)
    if path is not None and memory.hint is not None:
        remaining = path.length - memory.s
        if remaining < 0.5 * ahead and net.lane_edge(path.lanes[-1]) != route[-1]:
            lane = path.lane_at(memory.s)
            start = path.lane_starts[path.lanes.index(lane)]
            path = path_from(net, ego_id, route, lane, r.route_index, ahead + memory.s - start)
            memory = memory._replace(hint=None)
    if path is None:
        raise SumoError(f"ego {ego_id!r}: no reference path")
    return path, memory


def keeps_route(best: dict, lane: str, target: str, ahead: float) -> bool:
    """A discretionary lane change may not lead into a lane that ends on the route soon
    (SUMO would then stop the ego at its end, waiting for a change back)."""
    if target not in best or lane not in best:
        return False
    return best[target].length >= min(best[lane].length, ahead + 100.0)


def path_from(net: PlanNetwork, ego_id: str, route: Sequence[str], lane: str, route_index: int, ahead: float,
              best=None) -> LanePath:
    """The reference path from the start of `lane` along the route, `ahead` m long (or to the
    route end), through the lanes SUMO rates best for the route where it says."""
    if not lane:
        raise SumoError(f"ego {ego_id!r} is off the road network")
    if best is None and not lane.startswith(":"):
        best = net.best_lanes(ego_id).get(lane)
    lanes = plan_lanes(net, lane, route, route_index, ahead, best.lanes if best else ())
    return build_path(net, lanes)
