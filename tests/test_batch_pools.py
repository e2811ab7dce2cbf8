"""Batch executors behind one Pool interface; the sequential one (this process, one run after another)."""

from __future__ import annotations

import dataclasses
import inspect
import json
import os
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from cosim_helpers import SHIPPED
from vdm_traffic.batch import (EXECUTORS, Pool, ProcessPool, RayPool, SequentialPool, load_matrix, make_pool,
                               run_batch)
from vdm_traffic.errors import InputError

ROUNDABOUT = SHIPPED / "roundabout" / "scenario.toml"  # ego departs at 30 s
ROOT = Path(__file__).resolve().parents[1]


def _metric_rows(table: Path) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in pq.read_table(table).to_pylist()]


def test_every_pool_kind_has_the_pool_interface():
    assert EXECUTORS == ("process", "ray", "sequential")
    wanted = {name: inspect.signature(getattr(Pool, name)) for name in ("run", "close", "kill")}
    for cls in (ProcessPool, RayPool, SequentialPool):
        for name, sig in wanted.items():
            assert inspect.signature(getattr(cls, name)).parameters.keys() == sig.parameters.keys(), (cls, name)
    pool = make_pool("sequential", workers=4)  # workers ignored
    assert isinstance(pool, SequentialPool) and isinstance(pool, Pool)
    process = make_pool("process", workers=1)
    try:
        assert isinstance(process, Pool)
    finally:
        process.close()
    with pytest.raises(InputError, match="--executor must be one of process, ray, sequential"):
        make_pool("dask", workers=1)


@pytest.mark.sumo
def test_sequential_pool_records_failures_and_runs_the_next(tmp_path):
    """In one process: SUMO refusing to start, then a run that raises, then a real run that completes."""
    bad = tmp_path / "bad_start.toml"
    bad.write_text(ROUNDABOUT.read_text()
                   .replace('config = "roundabout.sumocfg"', f'config = "{ROUNDABOUT.parent / "roundabout.sumocfg"}"')
                   .replace("seed = 42", 'seed = 42\nextra_args = ["--no-such-option", "1"]'))
    matrix = tmp_path / "m.toml"
    matrix.write_text(f'scenarios = ["bad_start.toml", "{ROUNDABOUT}"]\nduration = 35.0\n')
    _, (bad_start, good) = load_matrix(matrix)
    raises = dataclasses.replace(good, run_id="raises", scenario=str(tmp_path / "gone.toml"))
    runs_dir = tmp_path / "runs"
    runs_dir.mkdir()
    done, started = [], []
    pool = SequentialPool()
    pool.run([bad_start, raises, good], runs_dir, lambda run, status, *rest: done.append((run.run_id, status, rest)),
             lambda event, run, pid: started.append((event, run.run_id, pid)))
    pool.close()
    assert started == [("started", r.run_id, os.getpid()) for r in (bad_start, raises, good)]
    assert [d[0] for d in done] == [bad_start.run_id, "raises", good.run_id]
    assert [d[2][:2] for d in done] == [(0, 1), (0, 2), (0, 3)]  # slot 0, run 1, 2, 3 of this process
    (_, s_bad, _), (_, s_raises, _), (_, s_good, _) = done
    assert s_bad["status"] == "failed" and s_bad["reason"].startswith("ego: error: SUMO did not start")
    assert s_raises["status"] == "failed" and "scenario file not found" in s_raises["reason"]
    assert s_good["status"] == "ok" and s_good["egos"]["ego"]["end_reason"] == "duration"
    for run_id, status, _ in done:  # each finalised with its status.json
        assert json.loads((runs_dir / run_id / "status.json").read_text()) == status
    assert sorted(p.name for p in runs_dir.iterdir()) == sorted([bad_start.run_id, "raises", good.run_id])


@pytest.mark.sumo
def test_sequential_executor_matches_the_process_executor(tmp_path):
    matrix = tmp_path / "matrix.toml"
    matrix.write_text(f'scenarios = ["{ROUNDABOUT}"]\nmodes = ["kinematic", "dynamic"]\nduration = 45.0\n')
    cli = subprocess.run([sys.executable, "-m", "vdm_traffic.cli", "batch", str(matrix), "--out",
                          str(tmp_path / "seq"), "--executor", "sequential", "--workers", "5", "--quiet"],
                         cwd=ROOT, capture_output=True, text=True)
    assert cli.returncode == 0, cli.stderr
    assert cli.stdout.startswith("2 runs: 2 ok, 0 failed, 0 skipped (2 executed in ") and cli.stderr == ""
    process = run_batch(matrix, tmp_path / "proc", workers=2, progress=False)
    assert process.ok == 2
    seq_rows = _metric_rows(tmp_path / "seq" / "results.parquet")
    assert seq_rows == _metric_rows(tmp_path / "proc" / "results.parquet")
    assert {r["mode"] for r in seq_rows} == {"kinematic", "dynamic"} and all(r["distance_m"] > 100 for r in seq_rows)
    pids = {json.loads((tmp_path / "seq" / "runs" / r["run_id"] / "status.json").read_text())["pid"]
            for r in seq_rows}
    assert len(pids) == 1  # both runs in the CLI's own process, one after another
