"""The lockstep loop: SUMO's intention -> driver -> vehicle substeps -> pose back into SUMO -> step -> record.

Per SUMO step and active ego (dynamic mode):
1. read SUMO (after the last step): wanted speed `getSpeedWithoutTraCI`, lane-change wish,
   lane, lateral offset, leader, slope; record the row for this time;
2. keep the reference path (lanes ahead on the route) and start a lane change when SUMO's
   lane-change model wants one;
3. driver + vehicle model over the step, in control periods of `control_period` (default one
   step, 0.1 s; vehicle substeps <= `max_substep`, 20 ms);
4. push the pose: front bumper and SUMO angle via moveToXY;
5. simulationStep; events (departures, arrivals, teleports, collisions);
6. publish the true speed and acceleration with setPreviousSpeed, so followers react to it.
Kinematic mode lets SUMO drive the ego and records the same columns, derived where SUMO
has no value (inverse model for pedals and forces, yaw rate from the heading).
"""

from __future__ import annotations

import math
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from vdm_traffic import __version__
from vdm_traffic.errors import one_line
from vdm_traffic.driver.driver import DriverMemory, delay_line_for, drive, understeer_gradient
from vdm_traffic.driver.longitudinal import pedals_for_force, required_force, road_load
from vdm_traffic.driver.path import LanePath
from vdm_traffic.driver.planner import next_target_speed, plan  # noqa: F401 - next_target_speed re-exported
from vdm_traffic.maneuvers import gear_for_speed
from vdm_traffic.metrics import ego_metrics, finite, metrics_row, parse_emergency_brakings
from vdm_traffic.recording import Recorder, rows_of, table_columns, write_fcd, write_json, write_table
from vdm_traffic.scenario import Ego, Scenario
from vdm_traffic.sumo.adapter import EgoReading, Sumo, SumoError
from vdm_traffic.sumo.convert import cog_from_front, front_from_cog
from vdm_traffic.vehicle.backend import FloatOps, clip
from vdm_traffic.vehicle.dynamics import derivatives, engine_rpm
from vdm_traffic.vehicle.integrate import step as vehicle_step, stepper, substeps
from vdm_traffic.vehicle.state import (Controls, Forces, ModelParams, Road, VehicleState, compile_params,
                                       stack_fields, stack_params, stack_states, unstack_state)

ARRIVAL_MARGIN = 0.5  # m before the end of the route's last lane counts as arrived
# numpy's per-call cost makes a batch step (with stacking and unstacking) cost ~1 ms + 9 us per
# ego, one float-kernel step ~20 us (0.1 s step of 5 substeps): the batch wins from about 80 egos
BATCH_MIN_EGOS = 80
JUNCTION_LANE_LENGTH = 10.0  # m: shorter normal lanes count as part of the junction around them


def _in_junction(sumo: Sumo, lane: str) -> bool:
    """On a junction-internal lane, or a normal lane shorter than JUNCTION_LANE_LENGTH (OSM-derived
    nets split junction clusters into such connector lanes)."""
    if lane.startswith(":"):
        return True
    return bool(lane) and sumo.lane_length(lane) < JUNCTION_LANE_LENGTH


@dataclass
class EgoRun:
    """Loop bookkeeping of one ego (physics state is the immutable `state`)."""

    ego: Ego
    mp: ModelParams
    k_us: float
    status: str = "pending"  # pending -> active -> ended
    end_reason: str | None = None
    depart_time: float | None = None
    end_time: float | None = None
    state: VehicleState | None = None
    forces: Forces | None = None
    controls: Controls = Controls(0.0, 0.0, 0.0)
    memory: DriverMemory = DriverMemory()
    path: LanePath | None = None
    route: tuple[str, ...] = ()
    grade: float = 0.0
    published_speed: float = math.nan  # m/s, the ego speed SUMO has now
    speed_in_last_step: float = math.nan  # m/s, the ego speed SUMO planned the last step with
    cf_accel: float = 2.6  # m/s^2, the car-following model's acceleration and deceleration limits
    cf_decel: float = 4.5
    road: Road = Road()  # road under the ego for the coming step
    curve_limited: bool = False  # the driver slows below SUMO's wish for a curve ahead
    v_target: float = 0.0  # m/s, speed to reach by the end of the coming step
    v_curve: float = math.nan  # m/s, the speed the reference path allows (recorded)
    prev_yaw: float | None = None
    delay_line: Any = None
    step_vehicle: Any = None  # the vehicle model over one control period (integrate.stepper)
    collisions: list[dict[str, Any]] = field(default_factory=list)

    @property
    def id(self) -> str:
        return self.ego.spec.id


@dataclass(frozen=True)
class RunResult:
    out_dir: Path
    summary: dict[str, Any]


def _end(run: EgoRun, reason: str, t: float) -> None:
    if run.status != "ended":
        run.status, run.end_reason, run.end_time = "ended", reason, t


class CoSimulation:
    """One scenario run. `run()` returns the summary; outputs go to `out_dir`."""

    def __init__(self, scenario: Scenario, out_dir: Path, gui: bool = False,
                 progress: Callable[[float, float], None] | None = None) -> None:
        self.scn = scenario
        self.cfg = scenario.spec.driver
        self.dynamic = self.cfg.mode == "dynamic"
        self.dt = scenario.spec.sumo.step_length
        self.control_steps = substeps(self.dt, self.cfg.control_period)  # driver decisions per SUMO step
        self.out_dir = out_dir
        self.gui = gui
        self.progress = progress
        self.recorder = Recorder()
        self.runs = [EgoRun(e, mp := compile_params(e.vehicle), understeer_gradient(mp)) for e in scenario.egos]
        self.by_id = {r.id: r for r in self.runs}
        self.events: list[dict[str, Any]] = []
        self.steps = 0
        self._stacked: dict[tuple[str, ...], ModelParams] = {}
        road = scenario.spec.road
        tau = road.grade_filter_time
        self._grade_gain = min(self.dt / tau, 1.0) if tau > 0 else 1.0  # first-order low-pass per step
        self._max_grade, self._bank, self._friction = road.max_grade, road.bank, road.friction

    # -- the loop ---------------------------------------------------------------------------
    def run(self) -> RunResult:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        log = self.out_dir / "sumo.log" if self.scn.spec.output.sumo_log else None
        wall0 = time.perf_counter()
        sumo: Sumo | None = None
        failure: str | None = None
        try:
            sumo = Sumo(self.scn.sumo_args(log), gui=self.gui)
            self.sumo_version = sumo.version()
            self._insert_egos(sumo)
            end = self.scn.end - 1e-9
            while sumo.time < end and any(r.status != "ended" for r in self.runs):
                t = sumo.time
                driving = [run for run in self.runs if run.status == "active" and self._before_step(sumo, run, t)]
                if driving:
                    self._advance(sumo, driving, t)
                events = sumo.step()
                self.steps += 1
                self._after_step(sumo, events)
                if self.progress:
                    self.progress(sumo.time - self.scn.begin, self.scn.spec.sumo.duration)
            t = sumo.time
            for run in self.runs:  # the last row of each ego still driving
                if run.status == "active" and sumo.exists(run.id):
                    self._record(sumo, run, sumo.read(run.id), t)
                _end(run, "duration" if run.status == "active" else "not departed", t)
        except KeyboardInterrupt:
            failure = "interrupted"
        except SumoError as err:
            failure = f"error: {err}"
        except Exception as err:  # noqa: BLE001 - any fault ends the run with its reason and keeps the recording
            failure = f"error: {one_line(err)}"
        finally:
            t_end = self._safe_time(sumo)
            if sumo is not None:
                sumo.close()
            for run in self.runs:
                if run.status != "ended":
                    _end(run, failure or "error: run aborted", t_end)
        summary = self._write_outputs(time.perf_counter() - wall0, failure)
        if failure == "interrupted":
            raise KeyboardInterrupt
        return RunResult(self.out_dir, summary)

    @staticmethod
    def _safe_time(sumo: Sumo | None) -> float:
        try:
            return sumo.time if sumo is not None else math.nan
        except Exception:  # noqa: BLE001 - SUMO may be gone after a fatal error
            return math.nan

    def _insert_egos(self, sumo: Sumo) -> None:
        for run in self.runs:
            e = run.ego
            if e.spec.inserted:
                vtype = e.spec.vtype or sumo.ego_type("vdm_ego_type", e.vehicle.length, e.vehicle.width)
                sumo.add_vehicle(run.id, e.edges or (), float(e.spec.depart or 0.0), vtype, e.spec.depart_lane,
                                 e.spec.depart_speed)
                if not sumo.route_is_valid(run.id):
                    raise SumoError(f"ego {run.id!r}: SUMO rejects its route")

    # -- per step -------------------------------------------------------------------------
    def _before_step(self, sumo: Sumo, run: EgoRun, t: float) -> bool:
        """Read SUMO, record the row for now; in dynamic mode prepare the step. True: drive it."""
        try:
            r = sumo.read(run.id, motion=not self.dynamic)
        except SumoError:
            if sumo.exists(run.id):
                raise
            _end(run, "removed", t)  # by SUMO or another client, with no event we know of
            return False
        if self.dynamic and self._arrived(sumo, run, r):
            self._record(sumo, run, r, t)
            sumo.remove(run.id)
            _end(run, "arrived", t)
            return False
        self._record(sumo, run, r, t)
        if not self.dynamic:
            return False
        # grade: SUMO's slope, low-pass filtered and clamped (noisy elevation data)
        self._update_grade(run, r.slope)
        run.road = self._road(run, r.edge)
        p = plan(sumo, run.id, run.route, r, run.state, run.memory, run.path, self.cfg, run.mp, t, self.dt,
                 run.cf_accel, run.cf_decel, run.speed_in_last_step, run.ego.vehicle.width)
        run.path, run.memory, run.v_target, run.curve_limited = p.path, p.memory, p.v_target, p.curve_limited
        run.v_curve = p.v_curve
        return True

    def _after_step(self, sumo: Sumo, ev) -> None:
        t = sumo.time
        for vid in ev.departed:
            run = self.by_id.get(vid)
            if run is not None and run.status == "pending":
                self._activate(sumo, run, t)
        for c in ev.collisions:
            event = {"t": t, "collider": c.collider, "victim": c.victim, "type": c.kind, "lane": c.lane}
            self.events.append({"event": "collision", **event})
            for vid in (c.collider, c.victim):
                run = self.by_id.get(vid)
                if run is not None and run.status == "active":
                    run.collisions.append(event)
                    sumo.remove(run.id)
                    _end(run, "collision", t)
        for vid in ev.teleported:
            self.events.append({"event": "teleport", "t": t, "vehicle": vid})
            run = self.by_id.get(vid)
            if run is not None and run.status == "active":
                sumo.remove(run.id)
                _end(run, "teleported", t)
        for vid in ev.arrived:
            run = self.by_id.get(vid)
            if run is not None and run.status == "active":
                _end(run, "arrived", t)
        for run in self.runs if self.dynamic else ():
            if run.status == "active":
                sumo.publish_speed(run.id, run.state.vx, run.forces.ax)
                run.speed_in_last_step, run.published_speed = run.published_speed, run.state.vx

    def _activate(self, sumo: Sumo, run: EgoRun, t: float) -> None:
        run.status, run.depart_time = "active", t
        run.route = sumo.route(run.id)
        r = sumo.read(run.id)
        x, y = cog_from_front(r.x_front, r.y_front, r.yaw, run.mp.cog_to_front)
        run.state = VehicleState(x, y, r.yaw, r.speed, 0.0, 0.0, gear_for_speed(r.speed, run.mp))
        run.grade = self._clamp_grade(r.slope)
        if self.dynamic:
            sumo.take_control(run.id, run.ego.vehicle.length, run.ego.vehicle.width)
            run.cf_accel, run.cf_decel = sumo.accel_limits(run.id)
            run.forces = derivatives(run.state, run.controls, run.mp, self._road(run, r.edge))[1]
            run.delay_line = delay_line_for(self.cfg)
            run.step_vehicle = stepper(run.mp, self.dt / self.control_steps, self.cfg.max_substep)
            sumo.publish_speed(run.id, r.speed, 0.0)
            run.speed_in_last_step = run.published_speed = r.speed

    def _arrived(self, sumo: Sumo, run: EgoRun, r: EgoReading) -> bool:
        """The front bumper reaches the end of the route within the next step (SUMO never ends a
        moved vehicle's trip: the ego is removed here and its last row is the one before the end)."""
        path = run.path
        if r.route_index < len(run.route) - 1 or path is None or sumo.lane_edge(path.lanes[-1]) != run.route[-1]:
            return False
        st = run.state
        reach = ARRIVAL_MARGIN + st.vx * self.dt
        if path.length - run.memory.s > 3.0 * reach:  # still far (memory.s is one step old): skip the projection
            return False
        front = front_from_cog(st.x, st.y, st.yaw, run.mp.cog_to_front)
        remaining = path.length - path.project(*front, run.memory.hint).s
        return remaining <= reach  # the next step would pass the end

    def _road(self, run: EgoRun, edge: str) -> Road:
        return Road(run.grade, self._bank.get(edge, 0.0), self._friction.get(edge, 0.0))

    def _clamp_grade(self, slope: float) -> float:
        return clip(slope, -self._max_grade, self._max_grade)

    def _update_grade(self, run: EgoRun, slope: float) -> None:
        """The grade the ego sees (and records), both modes: SUMO's slope clamped and low-pass
        filtered (noisy elevation data)."""
        run.grade += (self._clamp_grade(slope) - run.grade) * self._grade_gain

    def _advance(self, sumo: Sumo, runs: list[EgoRun], t: float) -> None:
        """Driver and vehicle model over one SUMO step for all driving egos, then push their poses.

        The driver runs per ego; the vehicle models of many egos are integrated as one numpy
        batch (below BATCH_MIN_EGOS, one float integration per ego is faster).
        """
        cfg, dt = self.cfg, self.dt
        n = self.control_steps
        h = dt / n
        for j in range(n):
            for run in runs:
                act = drive(t + j * h, run.state, run.v_target, dt - j * h, run.path, run.memory, run.mp, run.road,
                            cfg, run.k_us, h, run.delay_line)
                run.memory, run.controls = act.memory, act.controls
            if len(runs) < BATCH_MIN_EGOS:
                for run in runs:
                    run.state, run.forces = run.step_vehicle(run.state, run.controls, run.road)
            else:
                states, forces = vehicle_step(stack_states([r.state for r in runs]), stack_fields(Controls, [r.controls for r in runs]),
                                              self._batch_params(runs), stack_fields(Road, [r.road for r in runs]), h,
                                              cfg.max_substep)
                for i, run in enumerate(runs):
                    run.state = unstack_state(states, i)
                    run.forces = Forces(*(float(f[i]) for f in forces))
        for run in runs:
            st = run.state
            if not math.isfinite(st.x + st.y + st.yaw + st.vx + st.vy + st.yaw_rate):
                raise SumoError(f"ego {run.id!r}: vehicle state became non-finite at t = {t:.2f} s")
            sumo.move(run.id, *front_from_cog(st.x, st.y, st.yaw, run.mp.cog_to_front), st.yaw)

    def _batch_params(self, runs: list[EgoRun]) -> ModelParams:
        key = tuple(r.id for r in runs)
        params = self._stacked.get(key)
        if params is None:
            params = self._stacked[key] = stack_params([r.mp for r in runs])
        return params

    # -- recording -------------------------------------------------------------------------
    def _record(self, sumo: Sumo, run: EgoRun, r: EgoReading, t: float) -> None:
        mp = run.mp
        if self.dynamic:
            s, f, c = run.state, run.forces, run.controls
            row_state = (s.x, s.y, r.z, s.yaw, s.vx, s.vy, s.yaw_rate, f.ax, f.ay, c.throttle, c.brake, c.steer,
                         c.steer * mp.max_steer, s.gear + 1, f.engine_rpm, f.drive, f.brake, f.aero, f.roll, f.grade,
                         f.lateral_front, f.lateral_rear)
            lane_change, curve = run.memory.lane_change is not None, run.curve_limited
            kappa = run.path.curvature(run.memory.s - mp.cog_to_front) if run.path is not None else math.nan
            v_curve = run.v_curve if math.isfinite(run.v_curve) else math.nan
        else:
            row_state = self._kinematic_row(run, r)
            lane_change = curve = False
            kappa = v_curve = math.nan
        self.recorder.add((t, run.id, *row_state, r.edge, r.lane, r.lane_pos, r.lateral_offset, r.v_desired,
                           r.leader, r.gap, r.leader_speed, r.slope, run.grade, _in_junction(sumo, r.lane),
                           lane_change, curve, kappa, v_curve))

    def _kinematic_row(self, run: EgoRun, r: EgoReading) -> tuple:
        """SUMO drives: the same columns, derived (inverse model for pedals and forces)."""
        mp = run.mp
        x, y = cog_from_front(r.x_front, r.y_front, r.yaw, mp.cog_to_front)
        yaw_rate = 0.0 if run.prev_yaw is None else math.remainder(r.yaw - run.prev_yaw, 2 * math.pi) / self.dt
        run.prev_yaw = r.yaw
        v, a = r.speed, r.acceleration
        self._update_grade(run, r.slope)
        road = self._road(run, r.edge)
        gear = gear_for_speed(v, mp)
        f_aero, f_roll, f_grade = road_load(v, mp, road)
        need = required_force(v, a, mp, road)  # the inverse model, as the driver uses it
        throttle, brake = pedals_for_force(need, v, gear, mp)
        throttle, brake = min(throttle, 1.0), min(brake, 1.0)
        f_drive, f_brake = max(need, 0.0), max(-need, 0.0)
        delta = math.atan(mp.wheelbase * yaw_rate / v) if v > 0.5 else 0.0
        ay = v * yaw_rate
        rpm = engine_rpm(mp.ratios[gear] * v / mp.wheel_radius, mp, FloatOps)
        return (x, y, r.z, r.yaw, v, 0.0, yaw_rate, a, ay, throttle, brake, delta / mp.max_steer, delta, gear + 1,
                rpm, f_drive, f_brake, f_aero, f_roll, f_grade, mp.mass * ay * mp.lr / mp.wheelbase,
                mp.mass * ay * mp.lf / mp.wheelbase)

    def _write_outputs(self, wall: float, failure: str | None) -> dict[str, Any]:
        table = self.recorder.table()
        write_table(table, self.out_dir / "trajectory.parquet")
        if self.scn.spec.output.fcd:
            write_fcd(self.out_dir / "fcd.xml", self.recorder.rows, {r.id: r.mp.cog_to_front for r in self.runs})
        cols = table_columns(table)
        log = self.out_dir / "sumo.log"
        emergency = parse_emergency_brakings(log.read_text(errors="replace")) if log.is_file() else None
        egos = {}
        for run in self.runs:
            per = rows_of(cols, run.id)
            m = metrics_row(ego_metrics(per, self.dt, self.events, emergency, run.id))
            egos[run.id] = {
                "end_reason": run.end_reason, "depart_time": run.depart_time, "end_time": finite(run.end_time),
                "vehicle": run.ego.vehicle.name, "rows": len(per["t"]), "collision_events": run.collisions,
                **{k: finite(v) for k, v in m.items()},
            }
        summary = {
            "scenario": str(self.scn.path),
            "mode": self.cfg.mode,
            "config_hash": self.scn.config_hash(),
            "config": self.scn.resolved,
            "versions": _versions(getattr(self, "sumo_version", None)),
            "seed": self.scn.spec.sumo.seed,
            "step_length": self.dt,
            "begin": self.scn.begin,
            "steps": self.steps,
            "wall_time_s": round(wall, 3),
            "failure": failure,
            "egos": egos,
            "events": self.events,
        }
        write_json(summary, self.out_dir / "summary.json")
        return summary


def _versions(sumo_version: str | None) -> dict[str, str | None]:
    from importlib.metadata import PackageNotFoundError, version

    def pkg(name: str) -> str | None:
        try:
            return version(name)
        except PackageNotFoundError:
            return None

    return {"vdm_traffic": __version__, "sumo": sumo_version, "libsumo": pkg("libsumo"),
            "eclipse_sumo": pkg("eclipse-sumo"), "python": platform.python_version(), "numpy": np.__version__}

