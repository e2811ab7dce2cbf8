"""Running scenarios in tests: each run in its own process (libsumo is one SUMO per process)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from vdm_traffic.recording import rows_of, table_columns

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
    cols = table_columns(pq.read_table(out / "trajectory.parquet"))
    return cols if ego is None else rows_of(cols, ego)
