"""`run_batch`: a matrix file's runs, executed by a pool, into a batch directory with its results table."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vdm_traffic.batch.matrix import RunSpec, check_runs_with_sumo, load_matrix
from vdm_traffic.batch.pools import Hook, check_executor, make_pool, require_ray
from vdm_traffic.batch.results import (PLAN_FILE, RESULTS_CSV, RESULTS_PARQUET, RUNS_DIR, STATUS_FAILED, STATUS_OK,
                                       build_table)
from vdm_traffic.batch.runs import complete
from vdm_traffic.errors import InputError, check_out_dir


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


def run_batch(matrix_path: Path, out_dir: Path, workers: int = 2, executor: str = "process",
              address: str | None = None, resume: bool = False, progress: bool = True,
              hook: Hook | None = None, check_sumo: bool = False) -> BatchResult:
    """Run every run of a matrix file into `out_dir` (see the package doc and docs/batch.md).

    executor: "process", "ray" or "sequential" (this process, one run after another; `workers` is
    ignored). resume: skip runs already complete (status ok, by run id); without it every run is
    executed again. `hook(event, run, pid)` is called in the parent when a worker starts a run (tests).
    check_sumo: start SUMO's pre-check on each distinct setup first (the CLI does), so options
    SUMO refuses are bad input rather than failed runs.
    Bad input (matrix, scenarios, vehicles, options): InputError before anything is written.
    """
    t0 = time.perf_counter()
    check_executor(executor)
    if not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers!r}")
    if address is not None and executor != "ray":
        raise InputError("--address only applies to --executor ray")
    out_dir = Path(out_dir)
    check_out_dir(out_dir, "batch")
    if executor == "ray":
        require_ray()
    spec, runs = load_matrix(matrix_path)
    if check_sumo:
        check_runs_with_sumo(str(matrix_path), runs)

    runs_dir = out_dir / RUNS_DIR
    runs_dir.mkdir(parents=True, exist_ok=True)
    from vdm_traffic.recording import write_json, write_table

    write_json({"matrix": str(Path(matrix_path).resolve()), "runs": [{"run_id": r.run_id, **r.coordinates}
                                                                     for r in runs]}, out_dir / PLAN_FILE)
    pending = [r for r in runs if not (resume and complete(runs_dir, r))]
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
        ok = status.get("status") == STATUS_OK
        failed_now += not ok
        records.append(RunRecord(run.run_id, status.get("status", STATUS_FAILED), status.get("reason"), worker,
                                 count, latency, status.get("sim_time_s"), status.get("wall_time_s")))
        if bar is not None:
            bar.set_postfix(failed=failed_now, refresh=False)
            bar.update(1)

    if pending:
        pool = make_pool(executor, min(workers, len(pending)), address)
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
    parquet, csv = write_table(table, out_dir / RESULTS_PARQUET), write_table(table, out_dir / RESULTS_CSV)
    n_ok = sum(1 for r in runs if complete(runs_dir, r))
    return BatchResult(parquet, csv, len(runs), n_ok, len(runs) - n_ok, skipped, len(records),
                       time.perf_counter() - t0, tuple(records))


def describe(result: BatchResult) -> str:
    """The one line the CLI prints after a batch."""
    return (f"{result.runs} runs: {result.ok} ok, {result.failed} failed, {result.skipped} skipped "
            f"({result.executed} executed in {result.wall_time_s:.1f} s); table: {result.table}")
