"""Writing tables: CSV or Parquet by file name, atomically (no half-written file on failure)."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq


def atomic_write(path: Path, write) -> None:
    """Call write(tmp_path) on a temporary file beside `path`, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def to_arrow(columns: Mapping[str, Any]) -> pa.Table:
    return pa.table({name: pa.array(np.asarray(values)) if not isinstance(values, list) else pa.array(values)
                     for name, values in columns.items()})


def write_table(columns: Mapping[str, Any] | pa.Table, path: str | Path) -> Path:
    """Write columns to `path`: Parquet if it ends in .parquet, else CSV."""
    path = Path(path)
    table = columns if isinstance(columns, pa.Table) else to_arrow(columns)
    if path.suffix == ".parquet":
        atomic_write(path, lambda tmp: pq.write_table(table, tmp))
    else:
        atomic_write(path, lambda tmp: pacsv.write_csv(table, tmp))
    return path


def table_columns(table: pa.Table) -> dict[str, np.ndarray]:
    """A trajectory table's columns as numpy arrays (strings as object arrays)."""
    return {name: np.asarray(table.column(name).to_numpy(zero_copy_only=False)) for name in table.column_names}


def rows_of(columns: Mapping[str, np.ndarray], ego: str) -> dict[str, np.ndarray]:
    """The rows of one ego (empty arrays when it has none)."""
    mine = np.asarray(columns["ego"]) == ego
    return {name: values[mine] for name, values in columns.items()}


def write_json(data: Any, path: str | Path) -> Path:
    path = Path(path)
    atomic_write(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2, sort_keys=False, default=str) + "\n"))
    return path


CLEAN_END_REASONS = ("arrived", "duration")  # summary.json end_reason of an ego whose run went as planned
TRAJECTORY_COLUMNS = (
    "t", "ego", "x", "y", "z", "yaw", "vx", "vy", "yaw_rate", "ax", "ay", "throttle", "brake", "steer", "delta",
    "gear", "rpm", "f_drive", "f_brake", "f_aero", "f_roll", "f_grade", "f_yf", "f_yr", "edge", "lane", "lane_pos",
    "lateral_offset", "v_desired", "leader", "gap", "leader_speed", "slope", "grade", "in_junction", "lane_change",
    "curve_limited", "path_curvature", "v_curve",
)
STRING_COLUMNS = {"ego", "edge", "lane", "leader"}
_BOOL_COLUMNS = {"in_junction", "lane_change", "curve_limited"}
_INT_COLUMNS = {"gear"}


class Recorder:
    """Per-step rows of all egos, column-wise; written as Parquet (SI units, radians)."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def add(self, row: tuple) -> None:
        self.rows.append(row)

    def columns(self) -> dict[str, list]:
        cols = list(zip(*self.rows)) if self.rows else [[] for _ in TRAJECTORY_COLUMNS]
        return dict(zip(TRAJECTORY_COLUMNS, (list(c) for c in cols)))

    def table(self) -> pa.Table:
        cols = self.columns()
        arrays = {}
        for name in TRAJECTORY_COLUMNS:
            values = cols[name]
            if name in STRING_COLUMNS:
                arrays[name] = pa.array(values, type=pa.string())
            elif name in _BOOL_COLUMNS:
                arrays[name] = pa.array(values, type=pa.bool_())
            elif name in _INT_COLUMNS:
                arrays[name] = pa.array(values, type=pa.int32())
            else:
                arrays[name] = pa.array(values, type=pa.float64())
        return pa.table(arrays)


def write_fcd(path: str | Path, rows: list[tuple], cog_to_front: dict[str, float]) -> Path:
    """The egos' trajectories in SUMO's FCD format (front-bumper positions, SUMO angles), for sumolib and sumo-gui."""
    import math
    from xml.sax.saxutils import quoteattr

    from vdm_traffic.sumo.convert import front_from_cog, sumo_angle

    idx = {name: i for i, name in enumerate(TRAJECTORY_COLUMNS)}
    by_time: dict[float, list[tuple]] = {}
    for row in rows:
        by_time.setdefault(row[idx["t"]], []).append(row)

    def write(tmp: Path) -> None:
        with open(tmp, "w") as fh:
            fh.write('<?xml version="1.0" encoding="UTF-8"?>\n<fcd-export>\n')
            for t in sorted(by_time):
                fh.write(f'    <timestep time="{t:.2f}">\n')
                for r in by_time[t]:
                    ego, yaw = r[idx["ego"]], r[idx["yaw"]]
                    x, y = front_from_cog(r[idx["x"]], r[idx["y"]], yaw, cog_to_front[ego])
                    speed = math.hypot(r[idx["vx"]], r[idx["vy"]])
                    pos = r[idx["lane_pos"]]
                    fh.write(f'        <vehicle id={quoteattr(ego)} x="{x:.2f}" y="{y:.2f}" z="{r[idx["z"]]:.2f}" '
                             f'angle="{sumo_angle(yaw):.2f}" type="vdm_ego" speed="{speed:.2f}" '
                             f'pos="{0.0 if pos != pos else pos:.2f}" lane={quoteattr(r[idx["lane"]])} '
                             f'slope="{math.degrees(r[idx["slope"]]):.2f}"/>\n')
                fh.write("    </timestep>\n")
            fh.write("</fcd-export>\n")

    atomic_write(Path(path), write)
    return Path(path)
