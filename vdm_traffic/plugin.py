"""`DynamicVehicles`: the plug-in for any libsumo / TraCI loop, a TraCI `StepListener`.

    import libsumo as traci          # or: import traci  (socket client, sumo or sumo-gui)
    import vdm_traffic
    traci.start(["sumo", "-c", "my.sumocfg"])
    plugin = vdm_traffic.DynamicVehicles(traci, {"veh42": "midsize-sedan"})
    traci.addStepListener(plugin)
    while traci.simulation.getMinExpectedNumber() > 0:
        traci.simulationStep()
    plugin.write("runs/mine")

At the end of every simulationStep (listener order, per SUMO step):
1. events of the step just run: departures (vehicles of ours are taken over), collisions,
   teleports (the ego ends and is removed), arrivals;
2. each dynamic ego publishes its true speed and acceleration (setPreviousSpeed) so that
   followers react to it in the next step;
3. each ego reads SUMO, records its row for now, plans, drives and integrates its model over
   the coming step and places itself for it (moveToXY); with BATCH_MIN_EGOS or more dynamic
   egos the vehicle models are integrated as one numpy batch.
The plug-in changes no SUMO option and no other vehicle; on its own vehicles it sets speed mode,
lane-change mode, length and width (restored on `release`).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any, Mapping, Union

from vdm_traffic.agents import Command, DynamicEgo, EgoSnapshot, EgoStatus, RoadConditions, SumoDrivenEgo, act_batch
from vdm_traffic.driver.driver import DriverConfig
from vdm_traffic.errors import one_line
from vdm_traffic.outputs import write_run_files
from vdm_traffic.recording import Recorder
from vdm_traffic.sumo.adapter import StepEvents, StepListener, Sumo, SumoError
from vdm_traffic.vehicle.params import VehicleParams, load_params, load_preset, names_a_file
from vdm_traffic.vehicle.state import Controls

BATCH_MIN_EGOS = 80  # dynamic egos from which one numpy batch beats per-ego float kernels (agents.act_batch)
VehicleLike = Union[str, Path, VehicleParams]  # a preset name, a parameter file, or parameters


def vehicle_params(vehicle: VehicleLike) -> VehicleParams:
    """The parameters of a VehicleParams, a parameter file or a preset name."""
    if isinstance(vehicle, VehicleParams):
        return vehicle
    if names_a_file(vehicle):
        return load_params(Path(vehicle))
    return load_preset(str(vehicle))


def checked_controls(vid: str, throttle: float, brake: float, steer: float) -> Controls:
    for name, value, lo in (("throttle", throttle, 0.0), ("brake", brake, 0.0), ("steer", steer, -1.0)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= 1.0):
            raise ValueError(f"set_controls({vid!r}): {name} must be in [{lo:g}, 1], got {value!r}")
    return Controls(float(throttle), float(brake), float(steer))


class DynamicVehicles(StepListener):
    """Hands SUMO vehicles to the dynamics model. `traci_api`: the libsumo module, the traci
    module, a `traci.Connection` (or a `sumo.adapter.Sumo`); `vehicles`: id -> preset name,
    parameter file or VehicleParams; `driver.mode = "kinematic"` lets SUMO drive them and
    records the same columns (the reference of `compare`)."""

    def __init__(self, traci_api: Any, vehicles: Mapping[str, VehicleLike] | None = None,
                 driver: DriverConfig | None = None, road: RoadConditions | None = None) -> None:
        self.sumo = traci_api if isinstance(traci_api, Sumo) else Sumo(traci_api)
        self.dt = self.sumo.step_length()
        self.sumo_version = self.sumo.version()
        self.teleports_remove = self.sumo.option("time-to-teleport.remove") in ("true", "1")
        self.driver = driver or DriverConfig()
        self.road = road or RoadConditions.of({}, {}, 0.5, 0.35, self.dt)
        self.dynamic = self.driver.mode == "dynamic"
        self.agents: dict[str, DynamicEgo | SumoDrivenEgo] = {}
        self.recorder = Recorder()
        self.events: list[dict[str, Any]] = []
        self.steps = 0
        self.hold = False  # True: the next listener call records but moves nothing (the run's last step)
        self._stacked: dict[tuple[str, ...], Any] = {}
        for message in self.sumo.option_warnings():
            warnings.warn(message, stacklevel=2)
        for vid, vehicle in (vehicles or {}).items():
            self.add(vid, vehicle)

    # -- the listener -------------------------------------------------------------------
    def step(self, t: float = 0.0) -> bool:
        """Called by SUMO at the end of every simulationStep (never call simulationStep here)."""
        now = self.sumo.time
        self.steps += 1
        handle_events(self, self.sumo.events(), now)
        active = [a for a in self.agents.values() if a.status.phase == "active"]
        for agent in active:
            agent.after_step(self.sumo)
        self._drive(active, now)
        return True

    def _drive(self, agents: list, t: float) -> None:
        driving = []
        sumo, rows = self.sumo, self.recorder.rows
        for agent in agents:
            try:
                reason = agent.before_step(sumo, t)
                if agent.reading is not None:
                    rows.append(agent.row(sumo, t))  # Recorder.add
            except (SumoError, ArithmeticError, ValueError) as err:
                self.end_vehicle(agent.id, f"error: {one_line(err)}", t, remove=True)
                continue
            if reason is not None:
                self.end_vehicle(agent.id, reason, t, remove=reason == "arrived")
            elif not self.hold:
                driving.append(agent)
        if self.dynamic and len(driving) >= BATCH_MIN_EGOS:
            for vid, err in act_batch(driving, self.sumo, t, self._stacked):
                self.end_vehicle(vid, f"error: {one_line(err)}", t, remove=True)
            return
        for agent in driving:
            try:
                agent.act(self.sumo, t)
            except (SumoError, ArithmeticError, ValueError) as err:
                self.end_vehicle(agent.id, f"error: {one_line(err)}", t, remove=True)

    # -- the user's handles ------------------------------------------------------------------
    def add(self, vid: str, vehicle: VehicleLike = "midsize-sedan") -> None:
        """Take over vehicle `vid` now if it is driving, else when it departs."""
        if vid in self.agents and self.agents[vid].status.phase != "ended":
            raise ValueError(f"vehicle {vid!r} is already handled by the plug-in")
        params = vehicle_params(vehicle)
        agent = (DynamicEgo(vid, params, self.road, self.dt, self.driver) if self.dynamic
                 else SumoDrivenEgo(vid, params, self.road, self.dt))
        self.agents[vid] = agent
        if self.sumo.exists(vid):
            t = self.sumo.time
            agent.start(self.sumo, t)
            self._drive([agent], t)

    def release(self, vid: str) -> None:
        """Hand `vid` back to SUMO (its own speed and lane-change modes and size); end reason "released"."""
        agent = self._agent(vid)
        if agent.status.phase == "active" and isinstance(agent, DynamicEgo):
            self.sumo.release(vid, agent.handover)
        agent.end("released", self.sumo.time)

    def set_controls(self, vid: str, throttle: float = 0.0, brake: float = 0.0, steer: float = 0.0) -> None:
        """Replace the driver for the coming step: throttle, brake in [0, 1], steer in [-1, 1]
        (normalised road wheel angle). The step SUMO runs next is re-integrated with them."""
        agent = self._agent(vid)
        if not isinstance(agent, DynamicEgo) or agent.status.phase != "active":
            raise ValueError(f"vehicle {vid!r} is not driven by the model now ({agent.status.phase})")
        agent.override(self.sumo, self.sumo.time, checked_controls(vid, throttle, brake, steer))

    def command(self, vid: str, lane_change: int = 0, max_speed: float | None = None) -> None:
        """Tactical decisions from outside (from now on SUMO's lane-change wishes are ignored for
        `vid`): lane_change +1 / -1 starts a change to the left / right lane when there is one;
        max_speed [m/s] caps the speed the driver targets (below SUMO's safe speed); None: no cap."""
        agent = self._agent(vid)
        if not isinstance(agent, DynamicEgo) or lane_change not in (-1, 0, 1):
            raise ValueError(f"command({vid!r}): a dynamic vehicle and lane_change -1, 0 or 1")
        agent.command = Command(lane_change, math.inf if max_speed is None else float(max_speed))

    def state(self, vid: str) -> EgoSnapshot:
        """The model state at the end of the coming step (where SUMO shows the car after the next
        simulationStep), the forces of its last substep and the controls that produced it."""
        agent = self._agent(vid)
        if not isinstance(agent, DynamicEgo) or agent.status.depart_time is None:
            raise ValueError(f"vehicle {vid!r} has no model state ({agent.status.phase})")
        return agent.snapshot()

    def status(self, vid: str) -> EgoStatus:
        return self._agent(vid).status

    def finish(self, reason: str = "duration", pending_reason: str = "not departed") -> None:
        """End the run: vehicles still driven end with `reason`, those not departed with `pending_reason`."""
        t = self._time()
        for agent in self.agents.values():
            agent.end(reason if agent.status.phase == "active" else pending_reason, t)

    def _time(self) -> float:
        try:
            return self.sumo.time
        except Exception:  # noqa: BLE001 - SUMO may be gone after a fatal error
            return math.nan

    def write(self, out_dir: str | Path, meta: Mapping[str, Any] | None = None, failure: str | None = None,
              sumo_log: Path | None = None) -> dict[str, Any]:
        """trajectory.parquet, fcd.xml and summary.json into out_dir, as `vdm-traffic run` writes
        them (vehicles still driven end with "duration"); returns the summary."""
        self.finish()
        return write_run_files(self, Path(out_dir), dict(meta or {}), failure, sumo_log)

    # -- helpers --------------------------------------------------------------------------
    def _agent(self, vid: str):
        try:
            return self.agents[vid]
        except KeyError:
            raise ValueError(f"vehicle {vid!r} is not handled by the plug-in") from None

    def is_active(self, vid: str) -> bool:
        agent = self.agents.get(vid)
        return agent is not None and agent.status.phase == "active"

    def end_vehicle(self, vid: str, reason: str, t: float, remove: bool = False) -> None:
        """End `vid`'s run with `reason` (and remove it from SUMO)."""
        if remove:
            self.sumo.remove(vid)
        self.agents[vid].end(reason, t)


def handle_events(plugin: "DynamicVehicles", ev: StepEvents, t: float) -> None:
    """Departures (vehicles of the plug-in are taken over), collisions, teleports, arrivals of the step just run."""
    for vid in ev.departed:
        agent = plugin.agents.get(vid)
        if agent is not None and agent.status.phase == "pending":
            agent.start(plugin.sumo, t)
    for c in ev.collisions:
        event = {"t": t, "collider": c.collider, "victim": c.victim, "type": c.kind, "lane": c.lane}
        plugin.events.append({"event": "collision", **event})
        for vid in (c.collider, c.victim):
            if plugin.is_active(vid):
                plugin.agents[vid].collisions.append(event)
                plugin.end_vehicle(vid, "collision", t, remove=True)
    for vid in ev.teleported:
        plugin.events.append({"event": "teleport", "t": t, "vehicle": vid})
        if plugin.is_active(vid):
            plugin.end_vehicle(vid, "teleported", t, remove=True)
    for vid in ev.arrived:  # SUMO also lists vehicles it removed (--time-to-teleport.remove): not on the last edge
        if plugin.is_active(vid):
            arrived = plugin.agents[vid].on_last_edge()
            if not arrived:
                plugin.events.append({"event": "removed", "t": t, "vehicle": vid})
            plugin.end_vehicle(vid, "arrived" if arrived else "removed", t)
