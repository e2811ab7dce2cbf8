"""Batch runs on real libsumo: matrix, worker pool, resume, failures, determinism, Ray.

(tests/test_vehicle_batch.py is about the vehicle model's numpy batch, not this.)
"""

from __future__ import annotations

import json
import os
import shutil
import signal
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from cosim_helpers import SHIPPED
from vdm_traffic.batch import load_matrix, run_batch
from vdm_traffic.errors import InputError

pytestmark = pytest.mark.sumo

ROUNDABOUT = SHIPPED / "roundabout" / "scenario.toml"  # ego departs at 30 s
HILLY = SHIPPED / "hilly_rural" / "scenario.toml"  # ego departs at 60 s
VOLATILE = {"wall_time_s"}


def _rel(target: Path, base: Path) -> str:
    return os.path.relpath(target, base)


def _matrix(tmp_path: Path, body: str, name: str = "matrix.toml") -> Path:
    f = tmp_path / name
    f.write_text(body)
    return f


def _full_matrix(tmp_path: Path) -> Path:
    # 2 scenarios x 2 vehicles x 2 seeds x 2 modes = 16 runs; 70 s: egos drive 40 s and 10 s
    return _matrix(tmp_path, f"""
scenarios = ["{_rel(ROUNDABOUT, tmp_path)}", "{_rel(HILLY, tmp_path)}"]
vehicles = ["midsize-sedan", "city-car"]
seeds = [1, 2]
modes = ["kinematic", "dynamic"]
duration = 70.0
""")


def _rows(table_path: Path) -> list[dict]:
    return pq.read_table(table_path).to_pylist()


def _metrics_only(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]


@pytest.fixture(scope="module")
def full_batch(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("batch")
    matrix = _full_matrix(tmp)
    result = run_batch(matrix, tmp / "out", workers=2, progress=False)
    return matrix, tmp / "out", result


def test_matrix_completes_with_one_row_per_run(full_batch):
    matrix, out, result = full_batch
    assert (result.runs, result.ok, result.failed, result.skipped, result.executed) == (16, 16, 0, 0, 16)
    rows = _rows(out / "results.parquet")
    assert len(rows) == 16
    assert len({r["run_id"] for r in rows}) == 16
    coords = {(r["scenario"], r["vehicle"], r["seed"], r["mode"]) for r in rows}
    expected = {(s, v, seed, m) for s in (_rel(ROUNDABOUT, matrix.parent), _rel(HILLY, matrix.parent))
                for v in ("midsize-sedan", "city-car") for seed in (1, 2) for m in ("kinematic", "dynamic")}
    assert coords == expected
    assert [r["run_id"] for r in rows] == sorted(r["run_id"] for r in rows)
    assert all(r["status"] == "ok" and r["reason"] is None and r["ego"] == "ego" for r in rows)
    assert all(r["end_reason"] == "duration" and r["distance_m"] > 100 for r in rows)  # the egos drove
    csv_lines = (out / "results.csv").read_text().strip().splitlines()
    assert len(csv_lines) == 17 and csv_lines[0].startswith('"run_id","status","reason","ego","scenario"')
    # one complete directory per run, recorded in the worker and renamed into place
    for r in rows:
        d = out / "runs" / r["run_id"]
        status = json.loads((d / "status.json").read_text())
        assert status["status"] == "ok" and status["coordinates"]["seed"] == r["seed"]
        assert (d / "trajectory.parquet").exists() and (d / "summary.json").exists()
        summary = json.loads((d / "summary.json").read_text())
        assert summary["seed"] == r["seed"] and summary["mode"] == r["mode"]
        assert summary["config"]["ego"][0]["preset"] == r["vehicle"]
    assert not list((out / "runs").glob("*.partial"))
    # workers are reused: 2 processes ran the 16 runs
    assert len({json.loads((out / "runs" / r["run_id"] / "status.json").read_text())["pid"] for r in rows}) == 2
    assert max(rec.worker_run for rec in result.records) >= 6


def test_resume_does_nothing_then_redoes_exactly_a_deleted_run(full_batch):
    matrix, out, first = full_batch
    before = _rows(out / "results.parquet")
    again = run_batch(matrix, out, workers=2, resume=True, progress=False)
    assert (again.executed, again.skipped, again.ok) == (0, 16, 16)
    assert _rows(out / "results.parquet") == before
    victim = before[5]["run_id"]
    shutil.rmtree(out / "runs" / victim)
    redo = run_batch(matrix, out, workers=2, resume=True, progress=False)
    assert redo.executed_ids == [victim] and redo.skipped == 15 and redo.ok == 16
    assert (out / "runs" / victim / "status.json").exists()
    assert _metrics_only(_rows(out / "results.parquet")) == _metrics_only(before)


def test_same_matrix_gives_identical_metric_tables(full_batch, tmp_path):
    matrix, out, _ = full_batch
    second = run_batch(matrix, tmp_path / "again", workers=1, progress=False)
    assert second.ok == 16
    a, b = _rows(out / "results.parquet"), _rows(tmp_path / "again" / "results.parquet")
    assert _metrics_only(a) == _metrics_only(b)
    seeds_differ = {r["seed"]: r["speed_error_rms_mps"] for r in a
                    if r["mode"] == "dynamic" and r["vehicle"] == "midsize-sedan" and "roundabout" in r["scenario"]}
    assert len(set(seeds_differ.values())) == 2  # the seed changes the traffic


def test_failures_are_recorded_and_the_batch_carries_on(tmp_path):
    """SUMO refusing to start (runtime), a worker killed mid-run (SIGKILL) and one hanging past the
    per-run limit (SIGSTOP): failed with their reasons; every other run completes."""
    bad = tmp_path / "bad_start.toml"
    bad.write_text(ROUNDABOUT.read_text()
                   .replace('config = "roundabout.sumocfg"', f'config = "{ROUNDABOUT.parent / "roundabout.sumocfg"}"')
                   .replace("seed = 42", 'seed = 42\nextra_args = ["--no-such-option", "1"]'))
    matrix = _matrix(tmp_path, f"""
scenarios = ["{ROUNDABOUT}", "bad_start.toml"]
seeds = [1, 2, 3, 4, 5]
duration = 45.0
timeout = 4.0
""")
    events = []

    def hook(event, run, pid):
        if run.coordinates["scenario"] != str(ROUNDABOUT):
            return
        if run.seed == 2:
            os.kill(pid, signal.SIGKILL)
        elif run.seed == 3:
            os.kill(pid, signal.SIGSTOP)  # hangs: the parent's per-run limit ends it
        events.append((run.seed, pid))

    result = run_batch(matrix, tmp_path / "out", workers=2, progress=False, hook=hook)
    rows = {(r["scenario"], r["seed"]): r for r in _rows(tmp_path / "out" / "results.parquet")}
    assert len(rows) == 10 and (result.ok, result.failed, result.executed) == (3, 7, 10)
    for seed in (1, 4, 5):
        assert rows[(str(ROUNDABOUT), seed)]["status"] == "ok"
    assert rows[(str(ROUNDABOUT), 2)]["reason"] == "worker died: signal 9 (SIGKILL)"
    assert rows[(str(ROUNDABOUT), 3)]["reason"] == "timeout after 4 s"
    for seed in range(1, 6):
        r = rows[("bad_start.toml", seed)]
        assert r["status"] == "failed" and r["reason"].startswith("ego: error: SUMO did not start")
        assert r["end_reason"].startswith("error: SUMO did not start")
    # the killed and hung workers were replaced; the failed runs have a directory saying so
    assert len({pid for _, pid in events}) >= 3
    for seed in (2, 3):
        st = json.loads((tmp_path / "out" / "runs" / rows[(str(ROUNDABOUT), seed)]["run_id"] / "status.json")
                        .read_text())
        assert st["status"] == "failed"
    # resume redoes exactly the failed runs (the same matrix with a per-run limit a loaded machine cannot hit)
    matrix.write_text(matrix.read_text().replace("timeout = 4.0", "timeout = 120.0"))
    again = run_batch(matrix, tmp_path / "out", workers=2, resume=True, progress=False)
    assert again.executed == 7 and again.skipped == 3 and again.ok == 5


@pytest.mark.parametrize("body, message", [
    ('scenarios = ["{rb}"]\nfoo = 1\n', "foo: unknown key"),
    ('scenarios = ["nowhere/scenario.toml"]\n', "scenarios: 'nowhere/scenario.toml' not found"),
    ('scenarios = ["{rb}"]\nvehicles = ["no-such-car"]\n', "unknown preset 'no-such-car'"),
    ('scenarios = ["{rb}"]\nvehicles = ["my_van.toml"]\n', "parameter file 'my_van.toml' not found"),
    ('scenarios = ["{rb}"]\n[overrides]\nwingspan = [1.0, 2.0]\n', "overrides: 'wingspan' is not a vehicle parameter"),
    ('scenarios = ["{rb}"]\n[overrides]\nmass = [-5.0]\n', "mass"),
    ('scenarios = ["{rb}"]\n[driver]\nmode = ["dynamic"]\n', "driver: 'mode' is not a driver field (use modes)"),
    ('scenarios = ["{rb}"]\nseeds = []\n', "seeds: List should have at least 1 item"),
    ('scenarios = ["{rb}"]\nseeds = [1, 1]\n', "seeds: duplicate value 1"),
    ('scenarios = ["{rb}"]\nmodes = ["fast"]\n', "modes.0"),
    ('scenarios = []\n', "scenarios: List should have at least 1 item"),
    ('scenarios = ["{rb}"\n', "not valid TOML"),
    ('scenarios = ["{rb}"]\n[fields]\n"road.no_such_field" = [1]\n', "road.no_such_field: unknown key"),
    ('scenarios = ["{rb}"]\n[fields]\n"sumo.seed" = [1]\n', "set by the matrix's own tables"),
    ('scenarios = ["{rb}", "{rb_alias}"]\n', "two matrix entries make the same run"),
])
def test_malformed_matrix_is_one_line_and_writes_nothing(tmp_path, body, message):
    alias = ROUNDABOUT.parent / ".." / ROUNDABOUT.parent.name / ROUNDABOUT.name  # the same file, another path
    matrix = _matrix(tmp_path, body.format(rb=ROUNDABOUT, rb_alias=alias))
    out = tmp_path / "out"
    with pytest.raises(InputError) as info:
        run_batch(matrix, out, progress=False)
    text = str(info.value)
    assert message in text and "\n" not in text and str(matrix) in text
    assert not out.exists()


def test_cli_options_are_checked_before_anything_is_written(tmp_path):
    matrix = _matrix(tmp_path, f'scenarios = ["{ROUNDABOUT}"]\n')
    for kwargs, message in [({"workers": 0}, "--workers"), ({"executor": "dask"}, "--executor"),
                            ({"address": "ray://x:1"}, "--address")]:
        with pytest.raises(InputError, match=message):
            run_batch(matrix, tmp_path / "out", progress=False, **kwargs)
    assert not (tmp_path / "out").exists()


def test_sweeps_driver_gains_overrides_and_fields(tmp_path):
    preset = Path(__file__).resolve().parents[1] / "vdm_traffic" / "vehicle" / "presets" / "electric-sedan.toml"
    (tmp_path / "vehicles").mkdir()
    (tmp_path / "vehicles" / "my_van.toml").write_text(preset.read_text())
    matrix = _matrix(tmp_path, f"""
scenarios = ["{ROUNDABOUT}"]
vehicles = ["vehicles/my_van.toml"]
duration = 45.0
[overrides]
friction_coefficient = [0.4, 0.9]
[driver]
"lateral.k_offset" = [2.0]
[fields]
"road.grade_filter_time" = [0.5]
""")
    _, runs = load_matrix(matrix)
    assert [r.coordinates["friction_coefficient"] for r in runs] == [0.4, 0.9]
    assert len({r.run_id for r in runs}) == 2
    result = run_batch(matrix, tmp_path / "out", workers=1, progress=False)
    assert result.ok == 2
    rows = _rows(tmp_path / "out" / "results.parquet")
    assert {r["friction_coefficient"] for r in rows} == {0.4, 0.9}
    assert all(r["driver.lateral.k_offset"] == 2.0 and r["road.grade_filter_time"] == 0.5 for r in rows)
    for r in rows:
        cfg = json.loads((tmp_path / "out" / "runs" / r["run_id"] / "summary.json").read_text())["config"]
        assert cfg["ego"][0]["vehicle"]["friction_coefficient"] == r["friction_coefficient"]
        assert cfg["driver"]["lateral"]["k_offset"] == 2.0
        assert cfg["ego"][0]["params"] == str((tmp_path / "vehicles" / "my_van.toml").resolve()) and r["vehicle"] == "vehicles/my_van.toml"


def test_ray_executor_matches_the_process_executor(tmp_path):
    ray = pytest.importorskip("ray", reason="ray is not installed (optional extra vdm-traffic[cluster])")
    matrix = _matrix(tmp_path, f"""
scenarios = ["{ROUNDABOUT}"]
seeds = [1, 2]
modes = ["kinematic", "dynamic"]
duration = 45.0
""")
    local = run_batch(matrix, tmp_path / "local", workers=2, progress=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = run_batch(matrix, tmp_path / "ray", workers=2, executor="ray", progress=False)
    finally:
        ray.shutdown()
    assert local.ok == remote.ok == 4 and remote.executed == 4
    assert (_metrics_only(_rows(tmp_path / "local" / "results.parquet"))
            == _metrics_only(_rows(tmp_path / "ray" / "results.parquet")))
    run_dir = tmp_path / "ray" / "runs" / remote.records[0].run_id
    assert (run_dir / "trajectory.parquet").exists() and (run_dir / "status.json").exists()


def test_metrics_failure_keeps_the_summary_figures_with_a_note(tmp_path):
    """A run whose recording cannot be read for metrics still gives its row, from summary.json."""
    from vdm_traffic.batch.runs import _ego_metrics
    summary = {"egos": {"ego": {"end_reason": "arrived", "collisions": 0, "teleports": 0,
                                "travel_time_s": 12.5, "vehicle": "suv", "collision_events": []}}}
    rows, note = _ego_metrics(tmp_path, summary)  # no trajectory.parquet here
    assert note.startswith("run_metrics failed:") and "trajectory.parquet" in note
    assert rows == {"ego": {"end_reason": "arrived", "collisions": 0, "teleports": 0, "travel_time_s": 12.5}}
