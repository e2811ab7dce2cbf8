"""`Simulation`: a scenario run you can step (notebooks, front ends) or run to the end (`vdm-traffic run`).

    with vdm_traffic.Simulation("sumo_scenarios/highway_merge/scenario.toml", out_dir="runs/hm") as sim:
        while sim.step():
            ...                      # sim.plugin.state("ego"), sim.plugin.set_controls("ego", ...)
    # outputs written on close

It starts SUMO from the scenario (libsumo in-process, or sumo-gui through socket TraCI),
inserts the scenario's egos, adds the `DynamicVehicles` plug-in as a step listener and steps
SUMO until the duration is over or every ego has ended. Any fault ends the run with its reason
and keeps what was recorded; Ctrl-C (SIGINT) and SIGTERM too (failure "interrupted").
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterator

from vdm_traffic.agents import RoadConditions
from vdm_traffic.errors import OutputError, one_line
from vdm_traffic.outputs import run_summary, write_unstarted
from vdm_traffic.plugin import DynamicVehicles
from vdm_traffic.scenario import Scenario, load_scenario
from vdm_traffic.sumo.adapter import Sumo, SumoError, start_sumo


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM: the run ends with failure "interrupted"; `exit_code` 130 or 143."""

    def __init__(self, exit_code: int = 130) -> None:
        super().__init__()
        self.exit_code = exit_code


class RunResult:
    def __init__(self, out_dir: Path | None, summary: dict[str, Any]) -> None:
        self.out_dir, self.summary = out_dir, summary


class Simulation:
    """One scenario run. `step()` advances SUMO by one step and returns whether the run goes on;
    `run()` steps to the end; `close()` (or leaving the `with` block) ends it and writes the outputs
    to `out_dir` (if given). `progress(done_s, total_s)` is called after each step."""

    def __init__(self, scenario: Scenario | str | Path, out_dir: str | Path | None = None, gui: bool = False,
                 progress: Callable[[float, float], None] | None = None) -> None:
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.gui, self.progress = gui, progress
        self.sumo: Sumo | None = None
        self.plugin: DynamicVehicles | None = None
        self.failure: str | None = None
        self.result: RunResult | None = None
        self._wall0 = time.perf_counter()

    # -- lifecycle --------------------------------------------------------------------------
    def start(self, sumo: Sumo | None = None) -> None:
        """Start SUMO, or reload the running `sumo` (TraCI load: no new process) with this scenario."""
        scn = self.scenario
        log = None
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            log = self.out_dir / "sumo.log" if scn.spec.output.sumo_log else None
        self._wall0 = time.perf_counter()
        args = scn.sumo_args(log, self.out_dir)
        if sumo is not None:
            sumo.reload([*args, "--start", "--quit-on-end"] if self.gui else args)
            self.sumo = sumo
        else:
            self.sumo = start_sumo(args, gui=self.gui)
        road = scn.spec.road
        conditions = RoadConditions.of(road.bank, road.friction, road.grade_filter_time, road.max_grade,
                                       scn.spec.sumo.step_length)
        self.plugin = DynamicVehicles(self.sumo, driver=scn.spec.driver, road=conditions)
        for ego in scn.egos:  # all known to the plug-in first: an insertion failure ends each of them
            self.plugin.add(ego.spec.id, ego.vehicle)
        for ego in scn.egos:
            if ego.spec.inserted:
                self._insert(ego)
        self.sumo.add_listener(self.plugin)

    def _insert(self, ego) -> None:
        e, sumo = ego.spec, self.sumo
        vtype = e.vtype or sumo.ego_type("vdm_ego_type", ego.vehicle.length, ego.vehicle.width)
        sumo.add_vehicle(e.id, ego.edges or (), float(e.depart or 0.0), vtype, e.depart_lane, e.depart_speed)
        if not sumo.route_is_valid(e.id):
            raise SumoError(f"ego {e.id!r}: SUMO rejects its route")

    @property
    def done(self) -> bool:
        if self.plugin is None:
            return False
        ended = all(a.status.phase == "ended" for a in self.plugin.agents.values())
        return ended or self.sumo.time >= self.scenario.end - 1e-9

    def step(self) -> bool:
        """One SUMO step (starting SUMO first if needed); False once the run is over."""
        if self.result is not None:
            return False
        try:
            if self.sumo is None:
                self.start()
            if not self.done:
                # the last step: record, move nothing (a move would need a step that never comes)
                self.plugin.hold = self.sumo.time + self.plugin.dt >= self.scenario.end - 1e-9
                self.sumo.step()
                if self.progress:
                    self.progress(self.sumo.time - self.scenario.begin, self.scenario.spec.sumo.duration)
        except KeyboardInterrupt:
            self.failure = "interrupted"
            raise
        except SumoError as err:
            self.failure = f"error: {err}"
            return False
        except Exception as err:  # noqa: BLE001 - any fault ends the run with its reason and keeps the recording
            self.failure = f"error: {one_line(err)}"
            return False
        return not self.done

    def run(self) -> RunResult:
        """Step to the end and close; SIGINT/SIGTERM end it as "interrupted" (raised as `Interrupted`
        after the outputs are written)."""
        with _signals_interrupt():
            try:
                while self.step():
                    pass
            except Interrupted as err:
                self.close()
                raise err from None
            except KeyboardInterrupt:
                self.close()
                raise Interrupted(130) from None
        return self.close()

    def close(self) -> RunResult:
        """End the run (egos still driving: "duration", or the failure), close SUMO, write the outputs."""
        if self.result is not None:
            return self.result
        if self.progress and self.failure is None:  # every ego ended early: the run is complete all the same
            self.progress(self.scenario.spec.sumo.duration, self.scenario.spec.sumo.duration)
        with _signals_deferred():  # a signal now must not cost the outputs
            if self.plugin is not None:
                self.plugin.finish(*((self.failure, self.failure) if self.failure else ("duration", "not departed")))
            if self.sumo is not None:
                self.sumo.close()
            try:
                summary = self._write()
            except OSError as err:  # each file is written whole or not at all (atomic): the others stay
                self.result = RunResult(self.out_dir, {"failure": f"error: outputs not written: {err.strerror}"})
                raise OutputError(f"cannot write the outputs to {self.out_dir}: {err.strerror or err} "
                                  "(the files already written are complete)") from None
        self.result = RunResult(self.out_dir, summary)
        return self.result

    def _write(self) -> dict[str, Any]:
        scn = self.scenario
        meta = {"scenario": str(scn.path), "config_hash": scn.config_hash(), "config": scn.resolved,
                "seed": scn.spec.sumo.seed, "begin": scn.begin, "fcd": scn.spec.output.fcd,
                "wall_time_s": round(time.perf_counter() - self._wall0, 3)}
        if self.plugin is None:  # SUMO did not start: no rows, the egos end with the failure
            if self.out_dir is None:
                return {**meta, "failure": self.failure}
            return write_unstarted(scn, self.out_dir, meta, self.failure or "error: run aborted")
        if self.out_dir is None:
            return {**meta, **run_summary(self.plugin, self.failure)}
        return self.plugin.write(self.out_dir, meta, self.failure, self.out_dir / "sumo.log")

    def __enter__(self) -> "Simulation":
        if self.sumo is None:
            self.start()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None and self.failure is None:
            self.failure = "interrupted" if issubclass(exc_type, KeyboardInterrupt) else f"error: {one_line(exc)}"
        self.close()


@contextlib.contextmanager
def _signals_interrupt() -> Iterator[None]:
    """SIGTERM raises Interrupted(143) like SIGINT raises KeyboardInterrupt (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_term(signum, frame):
        raise Interrupted(143)

    before = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, before)


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """SIGINT and SIGTERM wait until the block is done (then raise Interrupted)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    handlers = {s: signal.signal(s, lambda signum, frame: received.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)
    if received:
        raise Interrupted(143 if received[0] == signal.SIGTERM else 130)
