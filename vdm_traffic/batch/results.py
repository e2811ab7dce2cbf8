"""The batch directory's layout and its results table (schema shared with `vdm_traffic.report`).

    DIR/plan.json, DIR/results.parquet, DIR/results.csv, DIR/runs/<run_id>/status.json

results.parquet / .csv: one row per run and ego, sorted by run_id then ego. Columns, in order:
KEY_COLUMNS (run_id, status, reason, ego); the matrix coordinates (COORDINATE_COLUMNS first,
then one per swept key); WALL_TIME_COLUMN; the ego's metrics (a metric whose name is already a
column gets METRIC_PREFIX). Cells are scalars (`scalar`): lists and tables as JSON text,
non-finite floats empty; a column whose values are of mixed kinds is text.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

# -- layout ---------------------------------------------------------------------------------------
RUNS_DIR = "runs"
STATUS_FILE = "status.json"  # in a run directory, written last
PARTIAL_SUFFIX = ".partial"  # runs/<run_id>.partial: a run being written, never complete
PLAN_FILE = "plan.json"
RESULTS_PARQUET = "results.parquet"
RESULTS_CSV = "results.csv"

# -- the table ------------------------------------------------------------------------------------
KEY_COLUMNS = ("run_id", "status", "reason", "ego")
COORDINATE_COLUMNS = ("scenario", "vehicle", "seed", "mode")  # then the swept keys of the matrix
WALL_TIME_COLUMN = "wall_time_s"  # the run inside its worker: load, simulate, metrics
METRIC_PREFIX = "metric."
STATUS_OK, STATUS_FAILED = "ok", "failed"


def scalar(v: Any) -> Any:
    """A table cell: None, bool, int, str, a finite float (else None), or JSON text."""
    if v is None or isinstance(v, (bool, int, str)):
        return v
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    return json.dumps(v, sort_keys=True, default=str)


def read_status(run_dir: Path) -> dict[str, Any] | None:
    """run_dir/status.json, or None when missing or unreadable."""
    try:
        return json.loads((Path(run_dir) / STATUS_FILE).read_text())
    except (OSError, ValueError):
        return None


def build_table(runs_dir: Path, runs: list):
    """One row per run (vdm_traffic.batch.matrix.RunSpec) and ego, from the runs' status.json:
    run_id, status, reason, ego, the coordinates, wall_time_s, the metrics."""
    import pyarrow as pa

    rows: list[dict[str, Any]] = []
    coord_cols: list[str] = []
    metric_cols: list[str] = []
    for run in runs:
        for k in run.coordinates:
            if k not in coord_cols:
                coord_cols.append(k)
        st = read_status(runs_dir / run.run_id) or {"status": STATUS_FAILED, "reason": "no result", "egos": {}}
        egos = st.get("egos") or {}
        for ego in run.egos or ("",):
            metrics = egos.get(ego, {})
            for k in metrics:
                if k not in metric_cols:
                    metric_cols.append(k)
            wall = st.get(WALL_TIME_COLUMN)
            rows.append({"run_id": run.run_id, "status": st.get("status"), "reason": st.get("reason"), "ego": ego,
                         **{k: scalar(v) for k, v in run.coordinates.items()},
                         WALL_TIME_COLUMN: round(wall, 4) if isinstance(wall, (int, float)) else None,
                         **{METRIC_PREFIX + k if k in KEY_COLUMNS or k in coord_cols or k == WALL_TIME_COLUMN
                            else k: v for k, v in metrics.items()}})
    rows.sort(key=lambda r: (r["run_id"], r["ego"]))
    names = [*KEY_COLUMNS, *coord_cols, WALL_TIME_COLUMN]
    names += [k if k not in names else METRIC_PREFIX + k for k in metric_cols]
    columns = {}
    for name in names:
        values = [r.get(name) for r in rows]
        try:
            columns[name] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed kinds: keep them readable as text
            columns[name] = pa.array([None if v is None else str(v) for v in values], type=pa.string())
    return pa.table(columns)
