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

from vdm_traffic.agents import DynamicEgo, EgoSnapshot, EgoStatus, RoadConditions, SumoDrivenEgo
from vdm_traffic.driver.driver import DriverConfig
from vdm_traffic.errors import one_line
from vdm_traffic.outputs import run_summary, write_run_files
from vdm_traffic.recording import Recorder
from vdm_traffic.sumo.adapter import StepEvents, StepListener, Sumo, SumoError
from vdm_traffic.vehicle.integrate import step as vehicle_step
from vdm_traffic.vehicle.params import VehicleParams, load_params, load_preset
from vdm_traffic.vehicle.state import Controls, Forces, Road, stack_fields, stack_params, stack_states, unstack_state

# numpy's per-call cost makes a batch step (with stacking and unstacking) cost ~1 ms + 9 us per
# ego, one float-kernel step ~20 us (0.1 s step of 5 substeps): the batch wins from about 80 egos
BATCH_MIN_EGOS = 80
VehicleLike = Union[str, Path, VehicleParams]  # a preset name, a parameter file, or parameters


def vehicle_params(vehicle: VehicleLike) -> VehicleParams:
    if isinstance(vehicle, VehicleParams):
        return vehicle
    if isinstance(vehicle, Path) or str(vehicle).endswith(".toml"):
        return load_params(Path(vehicle))
    return load_preset(str(vehicle))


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
        self.driver = driver or DriverConfig()
        self.road = road or RoadConditions.of({}, {}, 0.5, 0.35, self.dt)
        self.dynamic = self.driver.mode == "dynamic"
        self.agents: dict[str, DynamicEgo | SumoDrivenEgo] = {}
        self.recorder = Recorder()
        self.events: list[dict[str, Any]] = []
        self.steps = 0
        self.hold = False  # True: the next listener call records but moves nothing (the run's last step)
        self._stacked: dict[tuple[str, ...], Any] = {}
        self._warn_about_options()
        for vid, vehicle in (vehicles or {}).items():
            self.add(vid, vehicle)

    # -- the listener -------------------------------------------------------------------
    def step(self, t: float = 0.0) -> bool:
        """Called by SUMO at the end of every simulationStep (never call simulationStep here)."""
        now = self.sumo.time
        self.steps += 1
        self._handle(self.sumo.events(), now)
        active = [a for a in self.agents.values() if a.status.phase == "active"]
        for agent in active:
            agent.after_step(self.sumo)
        self._drive(active, now)
        return True

    def _handle(self, ev: StepEvents, t: float) -> None:
        for vid in ev.departed:
            agent = self.agents.get(vid)
            if agent is not None and agent.status.phase == "pending":
                agent.start(self.sumo, t)
        for c in ev.collisions:
            event = {"t": t, "collider": c.collider, "victim": c.victim, "type": c.kind, "lane": c.lane}
            self.events.append({"event": "collision", **event})
            for vid in (c.collider, c.victim):
                if self._active(vid):
                    self.agents[vid].collisions.append(event)
                    self._end(vid, "collision", t, remove=True)
        for vid in ev.teleported:
            self.events.append({"event": "teleport", "t": t, "vehicle": vid})
            if self._active(vid):
                self._end(vid, "teleported", t, remove=True)
        for vid in ev.arrived:
            if self._active(vid):
                self._end(vid, "arrived", t)

    def _drive(self, agents: list, t: float) -> None:
        driving = []
        for agent in agents:
            try:
                reason = agent.before_step(self.sumo, t)
                if agent.reading is not None:
                    self.recorder.add(agent.row(self.sumo, t))
            except (SumoError, ArithmeticError, ValueError) as err:
                self._end(agent.id, f"error: {one_line(err)}", t, remove=True)
                continue
            if reason is not None:
                self._end(agent.id, reason, t, remove=reason == "arrived")
            elif not self.hold:
                driving.append(agent)
        if self.dynamic and len(driving) >= BATCH_MIN_EGOS:
            self._act_batch(driving, t)
            return
        for agent in driving:
            try:
                agent.act(self.sumo, t)
            except (SumoError, ArithmeticError, ValueError) as err:
                self._end(agent.id, f"error: {one_line(err)}", t, remove=True)

    def _act_batch(self, agents: list[DynamicEgo], t: float) -> None:
        """The vehicle models of many egos as one numpy batch (same physics, one call per substep set)."""
        key = tuple(a.id for a in agents)
        params = self._stacked.get(key)
        if params is None:
            params = self._stacked[key] = stack_params([a.mp for a in agents])
        first = agents[0]
        h = self.dt / first.control_steps
        for a in agents:
            a.begin_step()
        for j in range(first.control_steps):
            for a in agents:
                a.decide(t, j)
            states, forces = vehicle_step(stack_states([a.state for a in agents]),
                                          stack_fields(Controls, [a.controls for a in agents]), params,
                                          stack_fields(Road, [a.road for a in agents]), h, self.driver.max_substep)
            for i, a in enumerate(agents):
                a.state, a.forces = unstack_state(states, i), Forces(*(float(f[i]) for f in forces))
        for a in agents:
            try:
                a.push(self.sumo, t)
            except SumoError as err:
                self._end(a.id, f"error: {one_line(err)}", t, remove=True)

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
        for name, value, lo in (("throttle", throttle, 0.0), ("brake", brake, 0.0), ("steer", steer, -1.0)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= 1.0):
                raise ValueError(f"set_controls({vid!r}): {name} must be in [{lo:g}, 1], got {value!r}")
        agent.override(self.sumo, self.sumo.time, Controls(float(throttle), float(brake), float(steer)))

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

    def summary(self, failure: str | None = None, sumo_log: Path | None = None) -> dict[str, Any]:
        return run_summary(self, failure, sumo_log)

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

    def _active(self, vid: str) -> bool:
        agent = self.agents.get(vid)
        return agent is not None and agent.status.phase == "active"

    def _end(self, vid: str, reason: str, t: float, remove: bool = False) -> None:
        if remove:
            self.sumo.remove(vid)
        self.agents[vid].end(reason, t)

    def _warn_about_options(self) -> None:
        action = self.sumo.option("collision.action")
        if action and action not in ("warn", "remove"):
            warnings.warn(f"SUMO runs with --collision.action {action}: collisions of the plug-in's vehicles are not "
                          "reported (use warn)", stacklevel=3)
        if self.sumo.option("collision.check-junctions") in ("false", "0"):
            warnings.warn("SUMO runs with --collision.check-junctions false: collisions inside junctions are not "
                          "detected", stacklevel=3)

