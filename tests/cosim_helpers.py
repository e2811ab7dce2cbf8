"""Running scenarios in tests: each run in its own process (libsumo is one SUMO per process)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "sumo_scenarios"


def run_cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vdm_traffic.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def run_scenario(scenario: Path, out: Path, *extra: str) -> dict:
    """`vdm-traffic run`; returns summary.json (asserting the command itself worked)."""
    proc = run_cli("run", str(scenario), "--out", str(out), "--quiet", *extra)
    assert proc.returncode in (0, 1), proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    return json.loads((out / "summary.json").read_text())


def trajectory(out: Path, ego: str | None = None) -> dict[str, np.ndarray]:
    table = pq.read_table(out / "trajectory.parquet")
    cols = {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}
    if ego is not None:
        mine = cols["ego"] == ego
        cols = {k: v[mine] for k, v in cols.items()}
    return cols
