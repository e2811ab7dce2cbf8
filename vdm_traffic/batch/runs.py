"""One run of a batch: executing it (`execute_run`, in whichever process a pool runs it) and its
directory's life: runs/<run_id>.partial/ while it is written, status.json last, then renamed to
runs/<run_id>/. Only a directory whose status.json says "ok" counts as complete (resume)."""

from __future__ import annotations

import os
import shutil
import time
import traceback
from bdb import BdbQuit
from pathlib import Path
from typing import Any

from vdm_traffic.batch.matrix import RunSpec, load_run_scenario
from vdm_traffic.batch.results import PARTIAL_SUFFIX, STATUS_FAILED, STATUS_FILE, STATUS_OK, read_status, scalar
from vdm_traffic.errors import one_line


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
            out[ego] = {k: scalar(v) for k, v in metrics_row(metrics).items()}
    except Exception as err:  # noqa: BLE001 - a metrics bug must not lose the run
        note, out = f"run_metrics failed: {one_line(err)}", {}
    for ego, s in egos.items():
        row = {k: scalar(s.get(k)) for k in base_keys}
        if ego in out:
            row.update({k: v for k, v in out[ego].items() if k not in row})
        else:
            row.update({k: scalar(v) for k, v in s.items()
                        if k not in row and k not in ("vehicle", "collision_events") and not isinstance(v, (list, dict))})
        out[ego] = row
    return out, note


def execute_run(task: dict[str, Any], run_dir: Path) -> dict[str, Any]:
    """Run one task into `run_dir`; write and return its status (status.json, written last)."""
    from vdm_traffic.simulation import Simulation
    from vdm_traffic.recording import write_json

    t0 = time.perf_counter()
    status: dict[str, Any] = {"run_id": task["run_id"], "status": STATUS_FAILED, "reason": None,
                              "coordinates": task["coordinates"], "egos": {}, "pid": os.getpid()}
    try:
        scn = load_run_scenario(task)
        t1 = time.perf_counter()
        result = Simulation(scn, run_dir).run()
        status["sim_time_s"] = time.perf_counter() - t1
        egos, note = _ego_metrics(run_dir, result.summary)
        status["egos"] = egos
        if note:
            status["metrics_note"] = note
        errors = [f"{ego}: {m['end_reason']}" for ego, m in result.summary["egos"].items()
                  if str(m.get("end_reason") or "").startswith("error:")]
        status["status"], status["reason"] = (STATUS_FAILED, "; ".join(errors)) if errors else (STATUS_OK, None)
    except BdbQuit:  # quitting pdb (sequential executor) ends the batch, not just this run
        raise
    except Exception as err:  # noqa: BLE001 - recorded as a failed run
        status["reason"] = one_line(err)
        status["traceback"] = traceback.format_exc()
    status["wall_time_s"] = time.perf_counter() - t0
    try:
        write_json(status, run_dir / STATUS_FILE)
    except OSError as err:  # disk full: the parent still gets the status and records the run as failed
        status["status"] = STATUS_FAILED
        status["reason"] = f"{status['reason'] + '; ' if status['reason'] else ''}status.json not written: {err.strerror}"
    return status


def partial_dir(runs_dir: Path, run_id: str) -> Path:
    return runs_dir / (run_id + PARTIAL_SUFFIX)


def fresh_partial(runs_dir: Path, run_id: str) -> Path:
    """An empty runs/<id>.partial/ (a leftover one, from an interrupted batch, is removed)."""
    partial = partial_dir(runs_dir, run_id)
    if partial.exists():
        shutil.rmtree(partial)
    partial.mkdir(parents=True)
    return partial


def complete(runs_dir: Path, run: RunSpec) -> bool:
    st = read_status(runs_dir / run.run_id)
    return st is not None and st.get("run_id") == run.run_id and st.get("status") == STATUS_OK


def finalize(runs_dir: Path, run_id: str) -> None:
    """runs/<id>.partial (status.json inside, written last) -> runs/<id>."""
    final = runs_dir / run_id
    if final.exists():
        shutil.rmtree(final)
    os.replace(partial_dir(runs_dir, run_id), final)


def fail_partial(runs_dir: Path, run: RunSpec, reason: str) -> dict[str, Any]:
    """Record a run whose worker died or timed out: whatever it wrote stays, status.json says failed."""
    from vdm_traffic.recording import write_json

    partial = partial_dir(runs_dir, run.run_id)
    partial.mkdir(parents=True, exist_ok=True)
    status = {"run_id": run.run_id, "status": STATUS_FAILED, "reason": reason, "coordinates": run.coordinates,
              "egos": {}, "wall_time_s": None}
    write_json(status, partial / STATUS_FILE)
    finalize(runs_dir, run.run_id)
    return status
