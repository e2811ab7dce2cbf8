"""Batch runs: a matrix file crosses scenarios x vehicles x seeds x modes x parameter sweeps.

    results = run_batch(Path("matrix.toml"), Path("out"), workers=2)

Every run gets an id (a hash of its resolved configuration and its matrix coordinates) and a
directory ``out/runs/<run_id>/`` (recording, summary.json, status.json). The runs execute in
long-lived worker processes (libsumo is one SUMO per process; a worker restarts SUMO for each
run instead of paying the import again). A run that raises, times out or kills its worker is
recorded as failed with its reason and the batch carries on. ``out/results.parquet`` and
``out/results.csv`` hold one row per run (per ego) with its matrix coordinates and metrics.

Writes are atomic: a run is written into ``runs/<run_id>.partial/``, its status.json goes in
last, then the directory is renamed to ``runs/<run_id>``; only a directory with a status.json
saying "ok" counts as complete (``resume=True`` skips exactly those).

The matrix format, outputs and executors are described in docs/batch.md. Ray is imported only
when ``executor="ray"`` is used (optional extra ``vdm-traffic[cluster]``).
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import os
import shutil
import signal
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Callable, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from vdm_traffic.errors import InputError, check_out_dir, describe_validation_error, one_line, read_toml

EXECUTORS = ("process", "ray")
STATUS_FILE = "status.json"
PARTIAL_SUFFIX = ".partial"
# scenario fields swept by other matrix tables (or not sweepable): [fields] may not set them
_RESERVED_FIELDS = ("ego", "driver", "sumo.seed")


# -- the matrix file ---------------------------------------------------------------------------
_Values = Annotated[list[Any], Field(min_length=1)]


class MatrixSpec(BaseModel):
    """A matrix file (TOML, paths relative to it). Every list is crossed with every other."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    scenarios: list[str] = Field(min_length=1, description="scenario files")
    vehicles: list[str] = Field(["midsize-sedan"], min_length=1,
                                description="vehicle preset names or vehicle parameter .toml files (all egos)")
    seeds: list[int] = Field([42], min_length=1, description="SUMO seeds")
    modes: list[Literal["dynamic", "kinematic"]] = Field(["dynamic"], min_length=1, description="driver modes")
    overrides: dict[str, _Values] = Field(default_factory=dict,
                                          description="vehicle parameter -> values (all egos), each key crossed")
    driver: dict[str, _Values] = Field(default_factory=dict,
                                       description="driver field -> values ('lateral.k' for gains), each key crossed")
    fields: dict[str, _Values] = Field(default_factory=dict,
                                       description="other scenario field by dotted path ('road.max_grade') -> values")
    duration: float | None = Field(None, gt=0, description="simulated time of every run, s (default: the scenario's)")
    timeout: float = Field(600.0, gt=0, description="wall-clock limit per run, s")

    @model_validator(mode="after")
    def _no_duplicates(self) -> "MatrixSpec":
        lists: dict[str, list] = {"scenarios": self.scenarios, "vehicles": self.vehicles, "seeds": self.seeds,
                                  "modes": self.modes}
        for table in ("overrides", "driver", "fields"):
            lists.update({f"{table}.{k}": v for k, v in getattr(self, table).items()})
        for name, values in lists.items():
            seen: list[str] = []
            for v in values:
                key = json.dumps(v, sort_keys=True, default=str)
                if key in seen:
                    raise ValueError(f"{name}: duplicate value {v!r}")
                seen.append(key)
        return self


@dataclass(frozen=True)
class RunSpec:
    """One run of the matrix: its coordinates (as written in the matrix) and what to patch."""

    run_id: str
    coordinates: dict[str, Any]
    scenario: str  # absolute path of the scenario file
    vehicle: tuple[str, str]  # ("preset", name) or ("params", absolute path)
    seed: int
    mode: str
    overrides: dict[str, Any]
    driver: dict[str, Any]
    fields: dict[str, Any]
    duration: float | None
    timeout: float
    egos: tuple[str, ...]

    def task(self) -> dict[str, Any]:
        """What a worker needs (plain data: picklable, and the same for Ray)."""
        return {"run_id": self.run_id, "coordinates": self.coordinates, "scenario": self.scenario,
                "vehicle": list(self.vehicle), "seed": self.seed, "mode": self.mode, "overrides": self.overrides,
                "driver": self.driver, "fields": self.fields, "duration": self.duration, "egos": list(self.egos)}


def _set_dotted(data: dict[str, Any], dotted: str, value: Any) -> None:
    *parents, last = dotted.split(".")
    for p in parents:
        child = data.get(p)
        if not isinstance(child, dict):
            child = data[p] = {}
        data = child
    data[last] = value


def apply_patch(raw: dict[str, Any], task: dict[str, Any]) -> dict[str, Any]:
    """The scenario TOML data of one run: seed, mode, vehicle and overrides of every ego, driver and fields."""
    raw.setdefault("sumo", {})["seed"] = task["seed"]
    raw.setdefault("driver", {})["mode"] = task["mode"]
    kind, value = task["vehicle"]
    egos = raw.get("ego")
    if isinstance(egos, list):
        for ego in egos:
            if not isinstance(ego, dict):
                continue
            ego.pop("preset", None)
            ego.pop("params", None)
            ego[kind] = value
            if task["overrides"]:
                ego["overrides"] = {**(ego.get("overrides") or {}), **task["overrides"]}
    for key, value in task["driver"].items():
        _set_dotted(raw["driver"], key, value)
    for key, value in task["fields"].items():
        _set_dotted(raw, key, value)
    return raw


def _load(task: dict[str, Any]):
    from vdm_traffic.scenario import load_scenario

    return load_scenario(task["scenario"], duration=task["duration"], patch=functools.partial(apply_patch, task=task))


def _run_id(config_hash: str, coordinates: dict[str, Any]) -> str:
    text = json.dumps({"config": config_hash, "coordinates": coordinates}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _check_keys(source: str, table: str, keys, model: type[BaseModel], forbidden: tuple[str, ...] = ()) -> None:
    for key in keys:
        parts = key.split(".")
        if table == "overrides" and len(parts) > 1:  # vehicle parameters are set whole
            parts = [key]
        m: Any = model
        for i, part in enumerate(parts):
            fields = getattr(m, "model_fields", None)
            if fields is None or part not in fields or ".".join(parts[: i + 1]) in forbidden:
                what = "a vehicle parameter" if table == "overrides" else "a driver field"
                raise InputError(f"{source}: {table}: {key!r} is not {what}"
                                 + (" (use modes)" if key == "mode" else ""))
            m = fields[part].annotation


def load_matrix(path: str | Path) -> tuple[MatrixSpec, list[RunSpec]]:
    """Read and check a matrix file and every run it makes (each resolved scenario is loaded).
    Raises InputError (one line) on any problem; writes nothing."""
    from vdm_traffic.driver.driver import DriverConfig
    from vdm_traffic.vehicle.params import VehicleParams, load_params, load_preset

    path = Path(path)
    source = str(path)
    raw = read_toml(path, "matrix file")
    try:
        spec = MatrixSpec.model_validate(raw)
    except ValidationError as err:
        raise InputError(describe_validation_error(source, err)) from None
    base = path.resolve().parent

    scenarios = []
    for s in spec.scenarios:
        p = (base / s).resolve()
        if not p.is_file():
            raise InputError(f"{source}: scenarios: {s!r} not found ({p})")
        scenarios.append((s, str(p)))
    vehicles = []
    for v in spec.vehicles:
        if v.endswith(".toml") or "/" in v or os.sep in v:
            p = (base / v).resolve()
            if not p.is_file():
                raise InputError(f"{source}: vehicles: parameter file {v!r} not found ({p})")
            try:
                load_params(p)
            except InputError as err:
                raise InputError(f"{source}: vehicles: {err}") from None
            vehicles.append((v, ("params", str(p))))
        else:
            try:
                load_preset(v)
            except InputError as err:
                raise InputError(f"{source}: vehicles: {err}") from None
            vehicles.append((v, ("preset", v)))
    _check_keys(source, "overrides", spec.overrides, VehicleParams, forbidden=("name",))
    _check_keys(source, "driver", spec.driver, DriverConfig, forbidden=("mode",))
    for key in spec.fields:
        if not all(key.split(".")) or "." not in key:
            raise InputError(f"{source}: fields: {key!r} is not a dotted scenario field like 'road.max_grade'")
        if any(key == r or key.startswith(r + ".") for r in _RESERVED_FIELDS):
            raise InputError(f"{source}: fields: {key!r} is set by the matrix's own tables "
                             "(vehicles, overrides, driver, seeds)")

    o_keys, d_keys, f_keys = list(spec.overrides), list(spec.driver), list(spec.fields)
    runs: list[RunSpec] = []
    seen: dict[str, dict] = {}  # resolved configuration hash -> coordinates: one run per configuration
    for (s_name, s_path), (v_name, vehicle), seed, mode, o_vals, d_vals, f_vals in itertools.product(
            scenarios, vehicles, spec.seeds, spec.modes, itertools.product(*spec.overrides.values()),
            itertools.product(*spec.driver.values()), itertools.product(*spec.fields.values())):
        coords: dict[str, Any] = {"scenario": s_name, "vehicle": v_name, "seed": seed, "mode": mode}
        coords.update(zip(o_keys, o_vals))
        coords.update({f"driver.{k}": v for k, v in zip(d_keys, d_vals)})
        coords.update(zip(f_keys, f_vals))
        task = {"scenario": s_path, "vehicle": list(vehicle), "seed": seed, "mode": mode,
                "overrides": dict(zip(o_keys, o_vals)), "driver": dict(zip(d_keys, d_vals)),
                "fields": dict(zip(f_keys, f_vals)), "duration": spec.duration}
        try:
            scn = _load(task)
        except InputError as err:
            where = ", ".join(f"{k}={v}" for k, v in coords.items())
            raise InputError(f"{source}: run ({where}): {err}") from None
        config = scn.config_hash()
        if config in seen:  # e.g. one scenario named by two paths
            raise InputError(f"{source}: two matrix entries make the same run ({seen[config]} and {coords})")
        seen[config] = coords
        run_id = _run_id(config, coords)
        runs.append(RunSpec(run_id, coords, s_path, vehicle, seed, mode, task["overrides"], task["driver"],
                            task["fields"], spec.duration, spec.timeout, tuple(e.spec.id for e in scn.egos)))
    return spec, runs


FIRST_RUN_ALLOWANCE = 60.0  # s added to a worker's first run's timeout: spawn, imports, first SUMO start


def _first_run_allowance(slot: dict) -> float:
    return FIRST_RUN_ALLOWANCE if slot["count"] == 1 else 0.0


# -- one run (in a worker) -----------------------------------------------------------------------
def _scalar(v: Any) -> Any:
    if v is None or isinstance(v, (bool, int, str)):
        return v
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    return json.dumps(v, sort_keys=True, default=str)


def _ego_metrics(run_dir: Path, summary: dict[str, Any]) -> tuple[dict[str, dict[str, Any]], str | None]:
    """Per-ego metric values from run_metrics (if that fails: summary.json's figures, with a note);
    end_reason, collisions and teleports from the summary in either case."""
    from vdm_traffic.metrics import metrics_row, run_metrics

    egos = summary.get("egos", {})
    base_keys = ("end_reason", "collisions", "teleports")
    note = None
    out: dict[str, dict[str, Any]] = {}
    try:
        for ego, metrics in run_metrics(run_dir).items():
            out[ego] = {k: _scalar(v) for k, v in metrics_row(metrics).items()}
    except Exception as err:  # noqa: BLE001 - a metrics bug must not lose the run
        note, out = f"run_metrics failed: {one_line(err)}", {}
    for ego, s in egos.items():
        row = {k: _scalar(s.get(k)) for k in base_keys}
        if ego in out:
            row.update({k: v for k, v in out[ego].items() if k not in row})
        else:
            row.update({k: _scalar(v) for k, v in s.items()
                        if k not in row and k not in ("vehicle", "collision_events") and not isinstance(v, (list, dict))})
        out[ego] = row
    return out, note


def execute_run(task: dict[str, Any], run_dir: Path) -> dict[str, Any]:
    """Run one task into `run_dir`; write and return its status (status.json, written last)."""
    from vdm_traffic.recording import write_json
    from vdm_traffic.simulation import Simulation

    t0 = time.perf_counter()
    status: dict[str, Any] = {"run_id": task["run_id"], "status": "failed", "reason": None,
                              "coordinates": task["coordinates"], "egos": {}, "pid": os.getpid()}
    try:
        scn = _load(task)
        t1 = time.perf_counter()
        result = Simulation(scn, run_dir).run()
        status["sim_time_s"] = time.perf_counter() - t1
        egos, note = _ego_metrics(run_dir, result.summary)
        status["egos"] = egos
        if note:
            status["metrics_note"] = note
        errors = [f"{ego}: {m['end_reason']}" for ego, m in result.summary["egos"].items()
                  if str(m.get("end_reason") or "").startswith("error:")]
        status["status"], status["reason"] = ("failed", "; ".join(errors)) if errors else ("ok", None)
    except Exception as err:  # noqa: BLE001 - recorded as a failed run
        status["reason"] = one_line(err)
        status["traceback"] = traceback.format_exc()
    status["wall_time_s"] = time.perf_counter() - t0
    write_json(status, run_dir / STATUS_FILE)
    return status


def _quiet_worker() -> None:
    """Workers: Ctrl-C is the parent's business; SUMO's console chatter goes nowhere (it is in sumo.log)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    os.close(devnull)


def _worker_main(conn) -> None:
    """A process-executor worker: runs tasks one after another until it receives None."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import vdm_traffic.simulation  # noqa: F401 - the expensive import (libsumo), once per worker

    _quiet_worker()  # after the import: an import error still reaches the console

    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        task, run_dir = msg
        conn.send(("started", task["run_id"], os.getpid()))
        status = execute_run(task, Path(run_dir))
        conn.send(("done", task["run_id"], status))


# -- results -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunRecord:
    """A run executed by this batch invocation."""

    run_id: str
    status: str
    reason: str | None
    worker: int  # worker slot
    worker_run: int  # 1 = the first run of that worker process
    latency_s: float  # dispatch to result, seen by the parent
    sim_time_s: float | None  # Simulation.run(), inside the worker
    wall_time_s: float | None  # the whole run inside the worker (load, simulate, metrics, status)


@dataclass(frozen=True)
class BatchResult:
    table: Path  # results.parquet
    csv: Path  # results.csv
    runs: int  # runs in the matrix
    ok: int  # runs complete and ok (including skipped ones)
    failed: int
    skipped: int  # already complete, not run again (resume)
    executed: int  # run by this invocation
    wall_time_s: float
    records: tuple[RunRecord, ...] = field(default=())

    @property
    def executed_ids(self) -> list[str]:
        return [r.run_id for r in self.records]


def _read_status(run_dir: Path) -> dict[str, Any] | None:
    try:
        return json.loads((run_dir / STATUS_FILE).read_text())
    except (OSError, ValueError):
        return None


def _complete(runs_dir: Path, run: RunSpec) -> bool:
    st = _read_status(runs_dir / run.run_id)
    return st is not None and st.get("run_id") == run.run_id and st.get("status") == "ok"


def _finalize(runs_dir: Path, run_id: str) -> None:
    """runs/<id>.partial (status.json inside, written last) -> runs/<id>."""
    final = runs_dir / run_id
    if final.exists():
        shutil.rmtree(final)
    os.replace(runs_dir / (run_id + PARTIAL_SUFFIX), final)


def _fail_partial(runs_dir: Path, run: RunSpec, reason: str) -> dict[str, Any]:
    """Record a run whose worker died or timed out: whatever it wrote stays, status.json says failed."""
    from vdm_traffic.recording import write_json

    partial = runs_dir / (run.run_id + PARTIAL_SUFFIX)
    partial.mkdir(parents=True, exist_ok=True)
    status = {"run_id": run.run_id, "status": "failed", "reason": reason, "coordinates": run.coordinates,
              "egos": {}, "wall_time_s": None}
    write_json(status, partial / STATUS_FILE)
    _finalize(runs_dir, run.run_id)
    return status


_FIXED = ("run_id", "status", "reason", "ego")


def build_table(runs_dir: Path, runs: list[RunSpec]):
    """One row per run and ego: run_id, status, reason, ego, the coordinates, wall_time_s, the metrics."""
    import pyarrow as pa

    rows: list[dict[str, Any]] = []
    coord_cols: list[str] = []
    metric_cols: list[str] = []
    for run in runs:
        for k in run.coordinates:
            if k not in coord_cols:
                coord_cols.append(k)
        st = _read_status(runs_dir / run.run_id) or {"status": "failed", "reason": "no result", "egos": {}}
        egos = st.get("egos") or {}
        for ego in run.egos or ("",):
            metrics = egos.get(ego, {})
            for k in metrics:
                if k not in metric_cols:
                    metric_cols.append(k)
            wall = st.get("wall_time_s")
            rows.append({"run_id": run.run_id, "status": st.get("status"), "reason": st.get("reason"), "ego": ego,
                         **{k: _scalar(v) for k, v in run.coordinates.items()},
                         "wall_time_s": round(wall, 4) if isinstance(wall, (int, float)) else None,
                         **{f"metric.{k}" if k in _FIXED or k in coord_cols or k == "wall_time_s" else k: v
                            for k, v in metrics.items()}})
    rows.sort(key=lambda r: (r["run_id"], r["ego"]))
    names = [*_FIXED, *coord_cols, "wall_time_s"]
    names += [k if k not in names else f"metric.{k}" for k in metric_cols]
    columns = {}
    for name in names:
        values = [r.get(name) for r in rows]
        try:
            columns[name] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed kinds: keep them readable as text
            columns[name] = pa.array([None if v is None else str(v) for v in values], type=pa.string())
    return pa.table(columns)


# -- executors ----------------------------------------------------------------------------------
def _died(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = "?"
        return f"worker died: signal {-exitcode} ({name})"
    return f"worker died: exit code {exitcode}"


Hook = Callable[[str, RunSpec, int | None], None]


class _ProcessPool:
    """Long-lived worker processes, one run at a time each; death and timeouts seen by the parent."""

    def __init__(self, n: int) -> None:
        import multiprocessing as mp

        self.ctx = mp.get_context("spawn")
        self.slots: list[dict[str, Any]] = [self._start() for _ in range(n)]

    def _start(self) -> dict[str, Any]:
        parent, child = self.ctx.Pipe()
        proc = self.ctx.Process(target=_worker_main, args=(child,), daemon=True, name="vdm-batch-worker")
        proc.start()
        child.close()
        return {"proc": proc, "conn": parent, "run": None, "count": 0, "sent": 0.0, "deadline": math.inf}

    def _replace(self, i: int) -> None:
        slot = self.slots[i]
        proc = slot["proc"]
        if proc.is_alive():
            proc.kill()
        proc.join(5)
        slot["conn"].close()
        self.slots[i] = self._start()

    def run(self, pending: list[RunSpec], runs_dir: Path, on_done: Callable, hook: Hook | None) -> None:
        from multiprocessing.connection import wait

        queue = list(pending)
        while queue or any(s["run"] is not None for s in self.slots):
            for i, slot in enumerate(self.slots):
                if slot["run"] is None and queue:
                    run = queue.pop(0)
                    partial = runs_dir / (run.run_id + PARTIAL_SUFFIX)
                    if partial.exists():
                        shutil.rmtree(partial)
                    partial.mkdir(parents=True)
                    slot["count"] += 1
                    sent = time.perf_counter()  # a new worker's start-up (imports) is allowed on top
                    slot.update(run=run, sent=sent, deadline=sent + run.timeout + _first_run_allowance(slot))
                    slot["conn"].send((run.task(), str(partial)))
            busy = [s for s in self.slots if s["run"] is not None]
            now = time.perf_counter()
            wake = min(s["deadline"] for s in busy) - now
            ready = set(wait([s["conn"] for s in busy] + [s["proc"].sentinel for s in busy],
                             timeout=max(0.0, wake) if math.isfinite(wake) else None))
            for i, slot in enumerate(self.slots):
                run = slot["run"]
                if run is None:
                    continue
                dead = False
                if slot["conn"] in ready or slot["proc"].sentinel in ready:
                    try:
                        while slot["conn"].poll():
                            kind, run_id, payload = slot["conn"].recv()
                            if kind == "started":
                                slot["deadline"] = time.perf_counter() + run.timeout
                                if hook is not None:
                                    hook("started", run, payload)
                            elif kind == "done":
                                latency = time.perf_counter() - slot["sent"]
                                _finalize(runs_dir, run_id)
                                slot["run"] = None
                                on_done(run, payload, i, slot["count"], latency)
                                break
                    except (EOFError, OSError):
                        dead = True
                    if slot["run"] is not None and (dead or not slot["proc"].is_alive()):
                        slot["proc"].join(5)
                        reason = _died(slot["proc"].exitcode)
                        self._fail(i, runs_dir, on_done, reason)
                        continue
                if slot["run"] is not None and time.perf_counter() > slot["deadline"]:
                    self._fail(i, runs_dir, on_done, f"timeout after {run.timeout:g} s")

    def _fail(self, i: int, runs_dir: Path, on_done: Callable, reason: str) -> None:
        slot = self.slots[i]
        run, count, sent = slot["run"], slot["count"], slot["sent"]
        self._replace(i)  # kill (if still alive) before touching its directory
        status = _fail_partial(runs_dir, run, reason)
        on_done(run, status, i, count, time.perf_counter() - sent)

    def close(self) -> None:
        for slot in self.slots:
            try:
                slot["conn"].send(None)
            except (OSError, ValueError):
                pass
        for slot in self.slots:
            slot["proc"].join(2)
            if slot["proc"].is_alive():
                slot["proc"].kill()
                slot["proc"].join(2)
            slot["conn"].close()

    def kill(self) -> None:
        for slot in self.slots:
            if slot["proc"].is_alive():
                slot["proc"].kill()
            slot["proc"].join(2)
            slot["conn"].close()


class RayWorker:
    """A Ray actor: one process that keeps running runs (SUMO restarted in the same process).
    Results come back as file contents, so the cluster needs no shared file system for outputs
    (the scenario and network files must be at the same paths on every node)."""

    def __init__(self) -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        import vdm_traffic.simulation  # noqa: F401

    def pid(self) -> int:
        return os.getpid()

    def run(self, task: dict[str, Any]) -> tuple[dict[str, Any], dict[str, bytes]]:
        with tempfile.TemporaryDirectory(prefix="vdm-batch-") as tmp:
            status = execute_run(task, Path(tmp))
            files = {p.name: p.read_bytes() for p in Path(tmp).iterdir() if p.is_file() and p.name != STATUS_FILE}
        return status, files


class _RayPool:
    def __init__(self, n: int, address: str | None) -> None:
        try:
            import ray
        except ImportError:
            raise InputError("--executor ray needs Ray: pip install 'vdm-traffic[cluster]'") from None
        self.ray = ray
        self.owns = False
        if not ray.is_initialized():
            ray.init(address=address, log_to_driver=False, include_dashboard=False)
            self.owns = True
        self.actor_cls = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(RayWorker)
        self.slots: list[dict[str, Any]] = [self._start() for _ in range(n)]

    def _start(self) -> dict[str, Any]:
        return {"actor": self.actor_cls.remote(), "ref": None, "run": None, "count": 0, "sent": 0.0}

    def run(self, pending: list[RunSpec], runs_dir: Path, on_done: Callable, hook: Hook | None) -> None:
        ray = self.ray
        from vdm_traffic.recording import atomic_write, write_json

        queue = list(pending)
        while queue or any(s["run"] is not None for s in self.slots):
            for slot in self.slots:
                if slot["run"] is None and queue:
                    run = queue.pop(0)
                    slot.update(run=run, ref=slot["actor"].run.remote(run.task()), sent=time.perf_counter())
                    slot["count"] += 1
                    if hook is not None:
                        hook("started", run, None)
            busy = [s for s in self.slots if s["run"] is not None]
            now = time.perf_counter()
            # the first run of an actor includes its start-up: allow it on top of the run's limit
            deadline = min(s["sent"] + s["run"].timeout + _first_run_allowance(s) for s in busy)
            ready, _ = ray.wait([s["ref"] for s in busy], num_returns=1, timeout=max(0.0, deadline - now))
            for i, slot in enumerate(self.slots):
                run = slot["run"]
                if run is None:
                    continue
                latency = time.perf_counter() - slot["sent"]
                if slot["ref"] in ready:
                    try:
                        status, files = ray.get(slot["ref"])
                    except ray.exceptions.RayActorError as err:
                        self._fail(i, runs_dir, on_done, f"worker died: {one_line(err)[:300]}")
                        continue
                    except Exception as err:  # noqa: BLE001
                        self._fail(i, runs_dir, on_done, one_line(err)[:300])
                        continue
                    partial = runs_dir / (run.run_id + PARTIAL_SUFFIX)
                    if partial.exists():
                        shutil.rmtree(partial)
                    partial.mkdir(parents=True)
                    for name, data in files.items():
                        atomic_write(partial / name, lambda tmp, data=data: tmp.write_bytes(data))
                    write_json(status, partial / STATUS_FILE)
                    _finalize(runs_dir, run.run_id)
                    slot.update(run=None, ref=None)
                    on_done(run, status, i, slot["count"], latency)
                elif latency > run.timeout + _first_run_allowance(slot):
                    self._fail(i, runs_dir, on_done, f"timeout after {run.timeout:g} s")

    def _fail(self, i: int, runs_dir: Path, on_done: Callable, reason: str) -> None:
        slot = self.slots[i]
        run, count, sent = slot["run"], slot["count"], slot["sent"]
        try:
            self.ray.kill(slot["actor"], no_restart=True)
        except Exception:  # noqa: BLE001 - already gone
            pass
        self.slots[i] = self._start()
        status = _fail_partial(runs_dir, run, reason)
        on_done(run, status, i, count, time.perf_counter() - sent)

    def close(self) -> None:
        for slot in self.slots:
            try:
                self.ray.kill(slot["actor"], no_restart=True)
            except Exception:  # noqa: BLE001
                pass
        if self.owns:
            self.ray.shutdown()

    kill = close


# -- the batch ----------------------------------------------------------------------------------
def run_batch(matrix_path: Path, out_dir: Path, workers: int = 2, executor: str = "process",
              address: str | None = None, resume: bool = False, progress: bool = True,
              hook: Hook | None = None) -> BatchResult:
    """Run every run of a matrix file into `out_dir` (see the module doc and docs/batch.md).

    resume: skip runs already complete (status ok, by run id); without it every run is executed
    again. `hook(event, run, pid)` is called in the parent when a worker starts a run (tests).
    Bad input (matrix, scenarios, vehicles, options): InputError before anything is written.
    """
    t0 = time.perf_counter()
    if executor not in EXECUTORS:
        raise InputError(f"--executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers!r}")
    if address is not None and executor != "ray":
        raise InputError("--address only applies to --executor ray")
    out_dir = Path(out_dir)
    check_out_dir(out_dir)
    if executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise InputError("--executor ray needs Ray: pip install 'vdm-traffic[cluster]'") from None
    spec, runs = load_matrix(matrix_path)

    runs_dir = out_dir / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    from vdm_traffic.recording import write_json, write_table

    write_json({"matrix": str(Path(matrix_path).resolve()), "runs": [{"run_id": r.run_id, **r.coordinates}
                                                                     for r in runs]}, out_dir / "plan.json")
    pending = [r for r in runs if not (resume and _complete(runs_dir, r))]
    skipped = len(runs) - len(pending)
    records: list[RunRecord] = []
    failed_now = 0

    bar = None
    if progress and pending:
        from tqdm import tqdm

        bar = tqdm(total=len(runs), initial=skipped, unit="run", desc="batch", file=sys.stderr, dynamic_ncols=True)
        bar.set_postfix(failed=0, refresh=False)

    def on_done(run: RunSpec, status: dict[str, Any], worker: int, count: int, latency: float) -> None:
        nonlocal failed_now
        ok = status.get("status") == "ok"
        failed_now += not ok
        records.append(RunRecord(run.run_id, status.get("status", "failed"), status.get("reason"), worker, count,
                                 latency, status.get("sim_time_s"), status.get("wall_time_s")))
        if bar is not None:
            bar.set_postfix(failed=failed_now, refresh=False)
            bar.update(1)

    if pending:
        pool: Any = _ProcessPool(min(workers, len(pending))) if executor == "process" else \
            _RayPool(min(workers, len(pending)), address)
        try:
            pool.run(pending, runs_dir, on_done, hook)
        except BaseException:
            pool.kill()
            if bar is not None:
                bar.close()
            raise
        pool.close()
        if bar is not None:
            bar.close()

    table = build_table(runs_dir, runs)
    parquet, csv = write_table(table, out_dir / "results.parquet"), write_table(table, out_dir / "results.csv")
    n_ok = sum(1 for r in runs if _complete(runs_dir, r))
    return BatchResult(parquet, csv, len(runs), n_ok, len(runs) - n_ok, skipped, len(records),
                       time.perf_counter() - t0, tuple(records))


def describe(result: BatchResult) -> str:
    """The one line the CLI prints after a batch."""
    return (f"{result.runs} runs: {result.ok} ok, {result.failed} failed, {result.skipped} skipped "
            f"({result.executed} executed in {result.wall_time_s:.1f} s); table: {result.table}")
