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


def write_json(data: Any, path: str | Path) -> Path:
    path = Path(path)
    atomic_write(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2, sort_keys=False, default=str) + "\n"))
    return path
