"""The only module that talks to SUMO (libsumo in-process, or the socket TraCI client: sumo-gui, users' loops).

Everything SUMO-specific stays here: camelCase calls, degrees, SUMO's angle convention,
the keepRoute bits, lane-change state bits, caching of the (static) network geometry.
Callers work in the model's frame: positions in the network frame (m), yaw in rad
counter-clockwise from +x, slopes in rad.

SUMO facts this relies on (libsumo 1.28, checked by experiment, see docs/cosim.md):
- a vehicle's position is its front-bumper centre; its angle is degrees clockwise from north;
- moveToXY acts for one step; keepRoute=3 (map onto the route, keep the exact position)
  keeps the route and maps onto junction-internal lanes;
- setPreviousSpeed after simulationStep makes the ego's speed and acceleration what the
  other vehicles see next step (moveToXY alone infers a speed capped at the lane limit);
- getSpeedWithoutTraCI is the speed the car-following model wants next step;
- libsumo is one SUMO per process.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Sequence

import traci  # noqa: E402 - first: the socket client (sumo-gui, users' loops); the variable below would make it libsumo
import traci.connection  # noqa: E402
from traci.step import StepListener  # noqa: E402,F401  (libsumo and traci share this base class)

_USER_SET = "LIBSUMO_AS_TRACI" in os.environ
os.environ.setdefault("LIBSUMO_AS_TRACI", "quiet")  # only for libsumo's import-time pyarrow version chatter
import libsumo  # noqa: E402
import sumo as _sumo_pkg  # noqa: E402

if not _USER_SET:
    del os.environ["LIBSUMO_AS_TRACI"]  # a user's later `import traci` must get the socket client

from vdm_traffic.sumo.convert import yaw_from_sumo_angle  # noqa: E402
from vdm_traffic.sumo.network import SumoNetwork  # noqa: E402
from vdm_traffic.sumo.records import BestLane, Collision, EgoReading, Handover, StepEvents  # noqa: E402,F401

# m: SUMO clamps a moveToXY position beyond a lane's end to its length - POSITION_EPS (0.1 m; libsumo's
# Helper::moveToXYMap_matchingRoutePosition) and measures the lateral offset off that end point
LANE_END_CLAMP = 0.1 + 1e-6
KEEP_ROUTE_EXACT = 3  # moveToXY: bit 0 = stay on the route's edges, bit 1 = keep the exact x, y
SPEED_MODE_CAR_FOLLOWING = 31  # safe speed, accel/decel limits, right of way, red lights: the intention
LANE_CHANGE_MODE_WISH_ONLY = 0  # SUMO changes no lane itself; its model still computes its wish
LCA_STAY, LCA_LEFT, LCA_RIGHT = 1, 2, 4
LCA_BLOCKED = 512 | 1024 | 2048 | 4096 | 8192 | 16384  # blocked by leader/follower, overlapping, no space
LCA_BLOCKED_BY_FOLLOWER = 1024 | 4096  # (left, right): the target lane's follower would have to brake too hard
LCA_URGENT = 256
LCA_STRATEGIC = 8


class SumoError(Exception):
    """SUMO refused or failed an operation during a run (mapping failure, unknown vehicle, ...)."""


def sumo_binary(name: str = "sumo") -> str:
    """Path of a SUMO program (sumo, sumo-gui, netconvert, ...) shipped by the eclipse-sumo wheel."""
    return str(Path(_sumo_pkg.SUMO_HOME) / "bin" / name)


def blocked_bits(left: int, right: int) -> int:
    """`EgoReading.blocked` from getLaneChangeState(veh, +1)[0] and (veh, -1)[0]: 1 left, 2 right (blocked for
    any reason), 4 left, 8 right (blocked by the target lane's follower alone)."""
    out = (1 if left & LCA_BLOCKED else 0) | (2 if right & LCA_BLOCKED else 0)
    if left & LCA_BLOCKED and not left & LCA_BLOCKED & ~LCA_BLOCKED_BY_FOLLOWER:
        out |= 4
    if right & LCA_BLOCKED and not right & LCA_BLOCKED & ~LCA_BLOCKED_BY_FOLLOWER:
        out |= 8
    return out


def lane_change_wish(left: int, right: int) -> tuple[int, bool, bool]:
    """(direction +1/-1/0, urgent, strategic) of the lane-change states getLaneChangeState(veh, +1)[0]
    and (veh, -1)[0]: a wish SUMO would act on - that direction, not blocked, not outweighed by a
    reason to stay (43 = stay|left|strategic|speedGain is a left wish for speed with a strategic
    reason to stay: no wish). With wishes both ways the strategic one wins."""
    wants_left = bool(left & LCA_LEFT) and not left & (LCA_BLOCKED | LCA_STAY)
    wants_right = bool(right & LCA_RIGHT) and not right & (LCA_BLOCKED | LCA_STAY)
    if wants_left and wants_right:
        wants_left = bool(left & LCA_STRATEGIC) or not right & LCA_STRATEGIC
        wants_right = not wants_left
    state = left if wants_left else (right if wants_right else 0)
    return (1 if wants_left else (-1 if wants_right else 0)), bool(state & LCA_URGENT), bool(state & LCA_STRATEGIC)


TRACI_ERRORS = (libsumo.TraCIException, traci.connection.TraCIException)  # per-call errors of either client
# libsumo's per-step calls whose Python wrapper only passes its arguments on (`def getSpeed(vehID): return
# _libsumo.vehicle_getSpeed(vehID)`, libsumo 1.28; getLeader's turns ("", -1) into None, which `read` treats alike)
_DIRECT = {"vehicle": ("getPosition3D", "getLaneID", "getLeader", "getSpeed", "getLaneChangeState", "getAngle",
                       "getAcceleration", "getLaneIndex", "getLanePosition", "getLateralLanePosition", "getRoadID",
                       "getSlope", "getSpeedWithoutTraCI", "getRouteIndex", "moveToXY", "setPreviousSpeed",
                       "getFollowSpeed", "getDecel", "getIDList"),
           "simulation": ("getTime", "getCollisions", "getDepartedIDList", "getArrivedIDList",
                          "getStartingTeleportIDList")}


class _Direct:
    """A libsumo domain with the per-step calls of `_DIRECT` bound to the C functions its wrappers call (a
    Python frame less per call, and no *args/**kwargs packing for some); every other name is the domain's,
    copied at construction (not through `__getattr__`: with one, CPython 3.11 specialises none of the
    instance's attribute reads, ~4x slower each, ~15 per ego-step)."""

    def __init__(self, domain: Any, name: str) -> None:
        self._domain = domain
        for attr in dir(domain):
            if not attr.startswith("__"):
                setattr(self, attr, getattr(domain, attr))
        for call in _DIRECT[name]:
            setattr(self, call, getattr(libsumo._libsumo, f"{name}_{call}", None) or getattr(domain, call))


def start_sumo(args: Sequence[str], gui: bool = False, label: str = "vdm") -> "Sumo":
    """Start SUMO with the command-line arguments for `sumo` (without the binary): libsumo in this
    process, or sumo-gui through the socket TraCI client."""
    if gui:
        traci.start([sumo_binary("sumo-gui"), *args, "--start", "--quit-on-end"], label=label)
        return Sumo(traci.getConnection(label), owned=True)
    try:
        libsumo.start([sumo_binary(), *args])
    except libsumo.TraCIException as err:
        raise SumoError(f"SUMO did not start: {err}") from None
    return Sumo(libsumo, owned=True)


class SumoSession(SumoNetwork):
    """One running SUMO, through whichever TraCI API it was started with: the libsumo module, the
    traci module (its current connection) or a `traci.Connection`: its lifecycle, steps, events,
    options and listeners. `owned`: close() closes SUMO."""

    def __init__(self, sim: Any, owned: bool = False) -> None:
        super().__init__(sim)
        self._sim = sim
        self._v = _Direct(sim.vehicle, "vehicle") if sim is libsumo else sim.vehicle
        self._simulation = _Direct(sim.simulation, "simulation") if sim is libsumo else sim.simulation
        self._error = TRACI_ERRORS
        self._seen_collisions: set[tuple[str, str]] = set()
        self._listeners: list[int] = []
        self._move_pending = False  # a moveToXY since the last step
        self._leader_decel: dict[str, float] = {}  # m/s^2, a leader's vType decel (follow_speed)
        self._open = owned

    # -- lifecycle -----------------------------------------------------------------------
    def close(self) -> None:
        """Remove the listeners added here (libsumo keeps them across runs in one process), close SUMO if owned."""
        self._remove_listeners()
        if self._open:
            self._open = False
            try:
                if self._move_pending and self._sim is libsumo:
                    # libsumo keeps moveToXY'd vehicles in a static list until the next step: closing
                    # with one pending makes the next SUMO of this process crash (libsumo 1.28)
                    self._sim.simulationStep()
                self._sim.close()
            except Exception:  # noqa: BLE001 - closing a crashed SUMO must not mask the real error
                pass

    def _remove_listeners(self) -> None:
        for listener_id in self._listeners:
            try:
                self._sim.removeStepListener(listener_id)
            except Exception:  # noqa: BLE001 - a dead connection has none left
                pass
        self._listeners.clear()

    def reload(self, args: Sequence[str]) -> None:
        """Restart this SUMO with new command-line arguments (without the binary) in the same process
        (TraCI `load`): the listeners added here are removed, a pending moveToXY is consumed first
        (libsumo 1.28 crashes on a load with one pending), per-run state and network caches are reset."""
        self._remove_listeners()
        try:
            if self._move_pending:
                self._sim.simulationStep()
            self._sim.load(list(args))
        except self._error as err:
            raise SumoError(f"SUMO did not load: {err}") from None
        self._move_pending = False
        self._seen_collisions.clear()
        self._leader_decel.clear()
        SumoNetwork.__init__(self, self._sim)

    def __enter__(self) -> "SumoSession":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def time(self) -> float:
        return self._simulation.getTime()

    def step(self) -> None:
        """Advance one step (the step listeners run at its end)."""
        self._move_pending = False
        try:
            self._sim.simulationStep()
        except self._error as err:
            raise SumoError(f"SUMO step failed: {err}") from None

    def events(self) -> StepEvents:
        """Who departed, arrived and started a teleport in the step just run, and its new collisions."""
        sim = self._simulation
        collisions = []
        for c in sim.getCollisions():  # SUMO repeats a collision record every step: report it once
            key = (c.collider, c.victim)
            if key not in self._seen_collisions:
                self._seen_collisions.add(key)
                collisions.append(Collision(c.collider, c.victim, c.type, c.lane))
        return StepEvents(tuple(sim.getDepartedIDList()), tuple(sim.getArrivedIDList()),
                          tuple(sim.getStartingTeleportIDList()), tuple(collisions))

    def step_length(self) -> float:
        return float(self._sim.simulation.getDeltaT())

    def option(self, name: str) -> str:
        """A SUMO option's value as SUMO prints it ('' when SUMO does not know it)."""
        try:
            return str(self._sim.simulation.getOption(name))
        except self._error:
            return ""

    def option_warnings(self) -> list[str]:
        """What in SUMO's options works against vehicles moved by moveToXY."""
        out = []
        action = self.option("collision.action")
        if action and action not in ("warn", "remove"):
            out.append(f"SUMO runs with --collision.action {action}: collisions of moved vehicles are not reported "
                       "(use warn)")
        if self.option("collision.check-junctions") in ("false", "0"):
            out.append("SUMO runs with --collision.check-junctions false: collisions inside junctions are not detected")
        return out

    def add_listener(self, listener: StepListener) -> int:
        listener_id = self._sim.addStepListener(listener)
        self._listeners.append(listener_id)
        return listener_id

    def vehicle_ids(self) -> tuple[str, ...]:
        return tuple(self._v.getIDList())

    def exists(self, veh: str) -> bool:
        return veh in self._v.getIDList()

    def version(self) -> str:
        return str(self._sim.getVersion()[1])


class Sumo(SumoSession):
    """A running SUMO and its vehicles: insertion, handover to and from the model, per-step reads
    and writes (model frame and units)."""

    def add_vehicle(self, veh: str, edges: Sequence[str], depart: float, type_id: str,
                    depart_lane: str = "best", depart_speed: str = "max") -> None:
        route_id = f"vdm_route_{veh}"
        try:
            self._sim.route.add(route_id, list(edges))
            self._v.add(veh, route_id, typeID=type_id, depart=f"{depart:.3f}", departLane=depart_lane,
                        departSpeed=depart_speed)
        except self._error as err:
            raise SumoError(f"cannot insert ego {veh!r}: {err}") from None

    def ego_type(self, type_id: str, length: float, width: float, base: str = "DEFAULT_VEHTYPE") -> str:
        """A vehicle type for an inserted ego: SUMO defaults, our dimensions, no driver imperfection."""
        vt = self._sim.vehicletype
        if type_id not in vt.getIDList():
            vt.copy(base, type_id)
            vt.setLength(type_id, length)
            vt.setWidth(type_id, width)
            vt.setImperfection(type_id, 0.0)
            vt.setSpeedFactor(type_id, 1.0)
            vt.setSpeedDeviation(type_id, 0.0)  # else each inserted ego draws its own speed factor
        return type_id

    def route_is_valid(self, veh: str) -> bool:
        return bool(self._v.isRouteValid(veh))

    def take_control(self, veh: str, length: float, width: float) -> "Handover":
        """SUMO keeps computing the vehicle's intention but no longer moves it or changes its lane.
        Returns what `release` restores."""
        v = self._v
        before = Handover(v.getSpeedMode(veh), v.getLaneChangeMode(veh), v.getLength(veh), v.getWidth(veh))
        v.setLength(veh, length)
        v.setWidth(veh, width)
        v.setSpeedMode(veh, SPEED_MODE_CAR_FOLLOWING)
        v.setLaneChangeMode(veh, LANE_CHANGE_MODE_WISH_ONLY)
        return before

    def release(self, veh: str, before: "Handover") -> None:
        """SUMO drives the vehicle again, with the settings it had before `take_control`."""
        v = self._v
        try:
            v.setSpeed(veh, -1.0)
            v.setSpeedMode(veh, before.speed_mode)
            v.setLaneChangeMode(veh, before.lane_change_mode)
            v.setLength(veh, before.length)
            v.setWidth(veh, before.width)
        except self._error as err:
            raise SumoError(f"cannot hand {veh!r} back to SUMO: {err}") from None

    # -- per-step reads --------------------------------------------------------------------
    def read(self, veh: str, leader_range: float = 250.0, motion: bool = True) -> EgoReading:
        """The vehicle's state in SUMO. motion=False skips heading, speed and acceleration (nan):
        for an ego whose motion the model knows."""
        v = self._v
        try:
            x, y, z = v.getPosition3D(veh)
        except self._error as err:
            raise SumoError(f"cannot read {veh!r}: {err}") from None
        lane = v.getLaneID(veh)
        leader = v.getLeader(veh, leader_range)
        if leader and leader[0]:
            leader_id, gap = leader[0], float(leader[1])
            leader_speed = v.getSpeed(leader_id)
        else:
            leader_id, gap, leader_speed = "", math.nan, math.nan
        if lane:
            left = v.getLaneChangeState(veh, 1)[0]
            right = v.getLaneChangeState(veh, -1)[0]
        else:
            left = right = 0
        wish, urgent, strategic = (lane_change_wish(left, right) if left & LCA_LEFT or right & LCA_RIGHT  # most steps
                                   else (0, False, False))  # no wish either way: no call (what it would answer)
        if motion:
            yaw, speed, accel = yaw_from_sumo_angle(v.getAngle(veh)), v.getSpeed(veh), v.getAcceleration(veh)
        else:
            yaw = speed = accel = math.nan
        if lane:
            index = self._lane_index.get(lane)  # a lane's index on its edge is static: read once per lane
            if index is None:
                index = self._lane_index[lane] = v.getLaneIndex(veh)
            edge, lane_pos, lateral = self.lane_edge(lane), v.getLanePosition(veh), v.getLateralLanePosition(veh)
            if lane_pos >= self.lane_length(lane) - LANE_END_CLAMP:
                lateral = math.nan  # a position beyond the lane's end: SUMO's offset is then off the end point
            slope = math.radians(v.getSlope(veh))
        else:  # off the network SUMO has no slope (its getSlope answers INVALID_DOUBLE_VALUE, -2^30 degrees)
            index, edge, lane_pos, lateral, slope = -1, v.getRoadID(veh), math.nan, math.nan, math.nan
        return tuple.__new__(EgoReading, (  # in EgoReading's order (a NamedTuple's __new__ without its frame)
            x, y, z, yaw, speed, accel, lane, index, edge, lane_pos, lateral,
            slope, v.getSpeedWithoutTraCI(veh), leader_id, gap, leader_speed,
            wish, urgent, strategic, v.getRouteIndex(veh),
            blocked_bits(left, right),
        ))

    def accel_limits(self, veh: str) -> tuple[float, float, float]:
        """(accel, decel, sigma) of the vehicle's car-following model: m/s^2 (both > 0), and its
        imperfection (Krauss' dawdling, 0..1)."""
        return float(self._v.getAccel(veh)), float(self._v.getDecel(veh)), float(self._v.getImperfection(veh))

    def speed_limits(self, veh: str) -> tuple[float, float]:
        """(speed factor, vType maxSpeed m/s): SUMO lets the vehicle drive min(lane limit x factor, maxSpeed)."""
        try:
            return float(self._v.getSpeedFactor(veh)), float(self._v.getMaxSpeed(veh))
        except self._error as err:
            raise SumoError(f"cannot read the speed limits of {veh!r}: {err}") from None

    def follow_speed(self, veh: str, speed: float, gap: float, leader_speed: float, leader: str) -> float:
        """The speed [m/s] the vehicle's car-following model wants next step behind `leader` at `gap` m
        (bumper to bumper, minGap excluded, as getLeader gives it) when it drives at `speed`: SUMO's
        followSpeed (Krauss: the safe speed, at most speed + accel dt), without dawdling. The leader's
        decel is read once per leader."""
        decel = self._leader_decel.get(leader)
        try:
            if decel is None:
                decel = self._leader_decel[leader] = float(self._v.getDecel(leader))
            return float(self._v.getFollowSpeed(veh, speed, gap, leader_speed, decel, leader))
        except self._error as err:
            raise SumoError(f"cannot read the follow speed of {veh!r} behind {leader!r}: {err}") from None

    def best_lanes(self, veh: str) -> dict[str, BestLane]:
        """SUMO's view of the lanes of the vehicle's current edge for its route (2.8 us: not per step)."""
        return {str(b[0]): BestLane(float(b[1]), int(b[3]), bool(b[4]), tuple(str(x) for x in b[5]))
                for b in self._v.getBestLanes(veh)}

    def route(self, veh: str) -> tuple[str, ...]:
        return tuple(self._v.getRoute(veh))

    # -- per-step writes -------------------------------------------------------------------
    def move(self, veh: str, x_front: float, y_front: float, yaw: float) -> None:
        """Place the vehicle's front bumper at (x, y) with heading yaw for the next step."""
        self._move_pending = True
        try:  # sumo_angle(yaw) inline (once per ego and step)
            self._v.moveToXY(veh, "", -1, x_front, y_front, (90.0 - math.degrees(yaw)) % 360.0, KEEP_ROUTE_EXACT, 100.0)
        except self._error as err:
            raise SumoError(f"moveToXY of {veh!r} failed: {err}") from None

    def publish_speed(self, veh: str, speed: float, acceleration: float) -> None:
        """Call after the step: the speed and acceleration the others see next step."""
        try:
            self._v.setPreviousSpeed(veh, speed, acceleration)
        except self._error:
            pass  # the vehicle is gone: the next read reports it

    def remove(self, veh: str) -> None:
        try:
            self._v.remove(veh)
        except self._error:
            pass
