"""Writing tables: CSV or Parquet by file name, atomically (no half-written file on failure)."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from vdm_traffic.schema import (TRAJECTORY, TRAJECTORY_COLUMNS, STRING_COLUMNS, Column, MotionValues,  # noqa: F401
                                TrajectoryRow, arrow_schema)
from vdm_traffic.vehicle.state import Controls, Forces, VehicleState


_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write(path: Path, write) -> None:
    """Call write(tmp_path) on a temporary file beside `path`, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes it 0600: results are readable like any other tool's output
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


def motion_values(state: VehicleState, forces: Forces, controls: Controls, max_steer: float) -> MotionValues:
    """The model's part of a row (schema.MOTION) from its state, forces and controls."""
    x, y, yaw, vx, vy, yaw_rate, gear = state  # unpacked (once per ego and step; field orders checked below)
    f_drive, f_brake, f_aero, f_roll, f_grade, f_yf, f_yr, rpm, ax, ay = forces
    throttle, brake, steer = controls
    # positional, in schema.MOTION's order (tuple.__new__: a NamedTuple's __new__ without its Python frame)
    return tuple.__new__(MotionValues, (x, y, yaw, vx, vy, yaw_rate, ax, ay, throttle, brake, steer, steer * max_steer,
                                        gear + 1, rpm, f_drive, f_brake, f_aero, f_roll, f_grade, f_yf, f_yr))


if MotionValues._fields != ("x", "y", "yaw", "vx", "vy", "yaw_rate", "ax", "ay", "throttle", "brake", "steer",
                             "delta", "gear", "rpm", "f_drive", "f_brake", "f_aero", "f_roll", "f_grade", "f_yf",
                             "f_yr"):  # motion_values builds them positionally
    raise ImportError("recording.motion_values: schema.MOTION changed its columns; update motion_values")
if (VehicleState._fields, Forces._fields, Controls._fields) != (
        ("x", "y", "yaw", "vx", "vy", "yaw_rate", "gear"),
        ("drive", "brake", "aero", "roll", "grade", "lateral_front", "lateral_rear", "engine_rpm", "ax", "ay"),
        ("throttle", "brake", "steer")):  # motion_values unpacks them positionally
    raise ImportError("recording.motion_values: the state, forces or controls changed their fields; update it")


class Recorder:
    """Per-step rows (`schema.TrajectoryRow`) of all egos; a table typed by the schema."""

    def __init__(self) -> None:
        self.rows: list[TrajectoryRow] = []

    def add(self, row: TrajectoryRow) -> None:
        self.rows.append(row)

    def table(self) -> pa.Table:
        return rows_table(self.rows, TRAJECTORY)


def rows_table(rows: Sequence[tuple], columns: tuple[Column, ...]) -> pa.Table:
    """Rows (tuples in the order of `columns`) as an Arrow table with the schema's types and units."""
    values = list(zip(*rows)) if rows else [() for _ in columns]
    return pa.Table.from_arrays([pa.array(list(v), type=c.type) for v, c in zip(values, columns)],
                                schema=arrow_schema(columns))


def write_fcd(path: str | Path, rows: Sequence[TrajectoryRow], cog_to_front: dict[str, float]) -> Path:
    """The egos' trajectories in SUMO's FCD format (front-bumper positions, SUMO angles), for sumolib and sumo-gui.
    The vehicles have SUMO's default type, so the file replays with the scenario's network alone:
    `sumo -n NET --device.fcd-replay.file fcd.xml` (or sumo-gui)."""
    import math
    from xml.sax.saxutils import quoteattr

    from vdm_traffic.sumo.convert import front_from_cog, sumo_angle

    by_time: dict[float, list[TrajectoryRow]] = {}
    for row in rows:
        by_time.setdefault(row.t, []).append(row)

    def write(tmp: Path) -> None:
        with open(tmp, "w") as fh:
            fh.write('<?xml version="1.0" encoding="UTF-8"?>\n<fcd-export>\n')
            for t in sorted(by_time):
                fh.write(f'    <timestep time="{t:.2f}">\n')
                for r in by_time[t]:
                    x, y = front_from_cog(r.x, r.y, r.yaw, cog_to_front[r.ego])
                    speed = math.hypot(r.vx, r.vy)
                    pos = r.lane_pos
                    fh.write(f'        <vehicle id={quoteattr(r.ego)} x="{x:.2f}" y="{y:.2f}" z="{r.z:.2f}" '
                             f'angle="{sumo_angle(r.yaw):.2f}" type="DEFAULT_VEHTYPE" speed="{speed:.2f}" '
                             f'pos="{0.0 if pos != pos else pos:.2f}" lane={quoteattr(r.lane)} '
                             f'slope="{math.degrees(r.slope) if r.slope == r.slope else 0.0:.2f}"/>\n')
                fh.write("    </timestep>\n")
            fh.write("</fcd-export>\n")

    atomic_write(Path(path), write)
    return Path(path)
