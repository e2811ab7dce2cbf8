"""The records the SUMO adapter returns (model frame and units; see `sumo.adapter`)."""

from __future__ import annotations

from typing import NamedTuple


class EgoReading(NamedTuple):
    """What SUMO says about one vehicle after a step (model frame and units)."""

    x_front: float  # m, front-bumper centre
    y_front: float
    z: float  # m
    yaw: float  # rad, CCW from +x
    speed: float  # m/s
    acceleration: float  # m/s^2 (meaningful only when SUMO drives)
    lane: str  # '' when off the road network
    lane_index: int
    edge: str
    lane_pos: float  # m along the lane, front bumper
    lateral_offset: float  # m, front bumper from the lane centre, + left (nan off the network and at a lane's end clamp)
    slope: float  # rad, + uphill (nan off the network)
    v_desired: float  # m/s, the car-following model's speed for the next step
    leader: str  # '' when none
    gap: float  # m, nan when no leader
    leader_speed: float  # m/s, nan when no leader
    lane_change_wish: int  # SUMO's lane-change model: +1 left, -1 right, 0 none (or blocked)
    wish_urgent: bool
    wish_strategic: bool  # the wish serves the route (not speed gain, keep-right or cooperation)
    route_index: int
    blocked: int = 0  # a change now would be blocked (by a leader, follower or no space): 1 left, 2 right; + 4 left,
    # + 8 right where only the target lane's follower blocks it (`adapter.blocked_bits`)


class BestLane(NamedTuple):
    """One lane of the current edge as SUMO rates it for the vehicle's route (getBestLanes)."""

    length: float  # m that can be driven along the route from this lane without changing lane
    offset: int  # lane changes to the best lane: -1 = one to the right
    continues: bool  # the lane continues on the route
    lanes: tuple[str, ...]  # the lanes to follow (normal lanes, this one first)


class Collision(NamedTuple):
    collider: str
    victim: str
    kind: str
    lane: str


class Handover(NamedTuple):
    """A vehicle's SUMO settings before the plug-in took control (restored on release)."""

    speed_mode: int
    lane_change_mode: int
    length: float  # m
    width: float  # m


class StepEvents(NamedTuple):
    departed: tuple[str, ...]
    arrived: tuple[str, ...]
    teleported: tuple[str, ...]
    collisions: tuple[Collision, ...]
