"""tools/driving_quality.py's summary against issue 8's bounds and its before -> after comparison (rows
as its --json writes them; no SUMO), and its error for a bad --against file."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import driving_quality as dq  # noqa: E402


def _row(name, **figures):
    row = {"scenario": name, "tt_ratio": 1.0, "hard_brk_dyn": 0, "ay_p99_dyn": 3.0, "ay_excess_dyn": 0.2,
           "jerk_rms_dyn": 3.0, "pedal/min_dyn": 5.0, "off_rms": 0.2, "off_max": 0.6, "collisions": 0,
           "end": "arrived/arrived"}
    row.update(figures)
    return row


def test_the_summary_counts_the_runs_outside_each_bound():
    rows = [_row("a"), _row("b", **{"pedal/min_dyn": 12.5, "tt_ratio": 1.051}), _row("c", **{"pedal/min_dyn": 10.0}),
            _row("d", jerk_rms_dyn=float("nan"), end="collision/arrived", collisions=1)]
    lines = dq.bound_summary(rows)
    pedal = next(line for line in lines if line.startswith("pedal/min_dyn"))
    assert "mean 8.125" in pedal and "max 12.500" in pedal and "outside 1 of 4: b 12.5" in pedal  # 10.0 is within
    assert "outside 1 of 4: b 1.05" in next(line for line in lines if line.startswith("tt_ratio"))
    assert "of 3" in next(line for line in lines if line.startswith("jerk_rms_dyn"))  # nan: not measured
    assert "outside 1 of 4: d 1" in next(line for line in lines if line.startswith("collisions"))
    assert lines[-1] == "not arrived (dynamic): 1 of 4: d collision/arrived"


def test_the_comparison_reports_means_counts_and_the_runs_that_moved():
    old = [_row("a"), _row("b", **{"pedal/min_dyn": 11.0}), _row("gone")]
    new = [_row("a"), _row("b", **{"pedal/min_dyn": 9.0}, end="collision/arrived"), _row("added", tt_ratio=2.0)]
    lines = dq.compare(old, new)
    assert lines[0] == "against the earlier rows: 2 runs in both"
    assert "pedal/min_dyn: mean 8.000 -> 7.000, outside the bound 1 -> 0" in lines
    assert "tt_ratio: mean 1.000 -> 1.000, outside the bound 0 -> 0" in lines  # "added" is in one list only
    assert lines[-1] == "  b: pedal/min_dyn 11 -> 9, end arrived/arrived -> collision/arrived"
    assert not any(line.startswith("  a:") for line in lines)  # nothing moved


def test_a_bad_against_file_is_a_one_line_error_before_any_run(tmp_path):
    for text in ("not json", json.dumps({"scenario": "x"}), json.dumps([{"ego": "x"}])):
        bad = tmp_path / "old.json"
        bad.write_text(text)
        proc = subprocess.run([sys.executable, str(ROOT / "tools" / "driving_quality.py"), "--only", "roundabout",
                               "--no-shared", "--against", str(bad)], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2
        assert proc.stderr.count("\n") == 1 and proc.stderr.startswith(f"error: --against {bad}:"), proc.stderr
        assert "Traceback" not in proc.stderr and proc.stdout == ""
    missing = tmp_path / "missing.json"
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "driving_quality.py"), "--against", str(missing)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "missing.json" in proc.stderr and "Traceback" not in proc.stderr
