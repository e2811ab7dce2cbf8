"""`vdm-traffic compare`: one scenario, SUMO-driven (kinematic) ego vs the dynamic model, on identical traffic.

Both runs use the same scenario file, seed and demand; only `driver.mode` differs, so SUMO's
traffic is identical until the ego departs (tested row for row on all vehicles' FCD). libsumo
is one SUMO per process: each run is a child process (`python -m vdm_traffic.compare`).

DIR/
  kinematic/, dynamic/   run directories (trajectory.parquet, fcd.xml, summary.json, sumo.log
                         [, traffic_fcd.xml with record_traffic])
  compare.json           what was run (scenario, duration, seed, both runs' end states)
  metrics.csv, metrics.md  side by side, difference = dynamic - kinematic
  plots/*.png            speed, acceleration, lateral_offset, steering, trajectories
  report.md              read this first
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vdm_traffic.console import progress_bar, sumo_messages_to_log_only
from vdm_traffic.errors import check_out_dir
from vdm_traffic.recording import CLEAN_END_REASONS, write_json
from vdm_traffic.report import MODES, write_compare_report

TRAFFIC_FCD = "traffic_fcd.xml"
MARKER = "compare.json"
_OURS = ("kinematic", "dynamic", "plots", "metrics.csv", "metrics.md", "report.md", MARKER)


@dataclass(frozen=True)
class CompareResult:
    out_dir: Path
    runs: dict[str, Path]  # mode -> run directory
    summaries: dict[str, dict[str, Any]]  # mode -> summary.json
    report: Path
    metrics_csv: Path
    metrics_md: Path
    plots: tuple[Path, ...]
    traffic: dict[str, Any] | None  # the identical-traffic check (record_traffic only)

    @property
    def ok(self) -> bool:
        """Both runs finished without a failure and every ego arrived or ran to the end."""
        return all(s.get("failure") is None and all(e.get("end_reason") in CLEAN_END_REASONS
                                                    for e in (s.get("egos") or {}).values())
                   for s in self.summaries.values())


def _check_out_dir(out_dir: Path, force: bool = True) -> None:
    """DIR may be new, empty, or (force) an earlier compare output (then its outputs are replaced)."""
    check_out_dir(out_dir, "compare", force)


def compare(scenario_path: Path, out_dir: Path, duration: float | None = None, progress: bool = True,
            record_traffic: bool = False, check_sumo: bool = False, force: bool = True,
            seed: int | None = None) -> CompareResult:
    """Run the scenario kinematic then dynamic into out_dir/<mode>/, then write the metrics tables,
    plots and report.md. Bad input (scenario, duration, out_dir) raises InputError before anything
    is written. A run that fails inside SUMO still gives its directory (summary.json says why)
    and the report; a child process that dies raises RuntimeError."""
    scenario_path = Path(scenario_path).resolve()
    out_dir = Path(out_dir).resolve()
    from vdm_traffic.scenario import load_scenario

    scenarios = {m: load_scenario(scenario_path, duration=duration, mode=m, seed=seed) for m in MODES}
    _check_out_dir(out_dir, force)
    if check_sumo:  # what only SUMO can judge, before anything is written
        from vdm_traffic.scenario import check_with_sumo

        check_with_sumo(scenarios["kinematic"])
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in _OURS:  # an earlier compare's outputs
        p = out_dir / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    scn = scenarios["kinematic"]
    info: dict[str, Any] = {
        "scenario": str(scenario_path), "duration": scn.spec.sumo.duration, "seed": scn.spec.sumo.seed,
        "step_length": scn.spec.sumo.step_length, "begin": scn.begin, "egos": [e.spec.id for e in scn.egos],
        "record_traffic": record_traffic, "runs": {},
    }
    write_json(info, out_dir / MARKER)

    runs, summaries = {}, {}
    for i, mode in enumerate(MODES, start=1):
        run_dir = out_dir / mode
        if progress:
            print(f"[{i}/2] {mode} run -> {run_dir}", file=sys.stderr, flush=True)
        summaries[mode] = _run_child(scenario_path, mode, run_dir, duration, progress, record_traffic, seed)
        runs[mode] = run_dir
        s = summaries[mode]
        info["runs"][mode] = {"dir": mode, "failure": s.get("failure"),
                              "egos": {ego: {k: e.get(k) for k in ("end_reason", "depart_time", "end_time")}
                                       for ego, e in sorted((s.get("egos") or {}).items())}}
    traffic = None
    if record_traffic:
        depart = min((e["depart_time"] for e in summaries["kinematic"]["egos"].values()
                      if e.get("depart_time") is not None), default=None)
        traffic = traffic_divergence(runs["kinematic"] / TRAFFIC_FCD, runs["dynamic"] / TRAFFIC_FCD,
                                     set(info["egos"]), depart)
        info["traffic"] = traffic
    write_json(info, out_dir / MARKER)
    if progress:
        print("writing metrics, plots and report", file=sys.stderr, flush=True)
    report = write_compare_report(out_dir)
    plots = tuple(sorted((out_dir / "plots").glob("*.png")))
    return CompareResult(out_dir, runs, summaries, report, out_dir / "metrics.csv", out_dir / "metrics.md", plots,
                         traffic)


# -- the child process ------------------------------------------------------------------------

def _run_child(scenario: Path, mode: str, run_dir: Path, duration: float | None, progress: bool,
               record_traffic: bool, seed: int | None = None) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "vdm_traffic.compare", str(scenario), mode, str(run_dir),
           "" if duration is None else repr(float(duration)), "1" if progress else "0", "1" if record_traffic else "0",
           "" if seed is None else str(seed)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(Path(__file__).resolve().parents[1])] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep)
                                                      if p])}
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=None if progress else subprocess.PIPE, text=True,
                          env=env)
    if proc.returncode == 130:
        raise KeyboardInterrupt
    summary_path = run_dir / "summary.json"
    if proc.returncode != 0 or not summary_path.is_file():
        tail = (proc.stderr or "").strip().splitlines()[-1:] if proc.stderr else []
        raise RuntimeError(f"the {mode} run failed (exit code {proc.returncode})"
                           + (f": {tail[0]}" if tail else "; see the messages above"))
    return json.loads(summary_path.read_text())


def _child(argv: list[str]) -> int:
    """python -m vdm_traffic.compare SCENARIO MODE RUN_DIR DURATION|'' PROGRESS(0/1) RECORD_TRAFFIC(0/1) SEED|''"""
    scenario, mode, run_dir, duration, progress, record, seed = argv
    run_dir_p = Path(run_dir)
    from vdm_traffic.scenario import load_scenario
    from vdm_traffic.simulation import Simulation

    scn = load_scenario(scenario, duration=float(duration) if duration else None, mode=mode,
                        seed=int(seed) if seed else None)
    if record == "1":  # SUMO also writes all vehicles' FCD into the run directory
        scn = dataclasses.replace(scn, traffic_fcd=run_dir_p / TRAFFIC_FCD)
    run_dir_p.mkdir(parents=True, exist_ok=True)
    with sumo_messages_to_log_only() as console:
        update, close = progress_bar(progress == "1", console, label=mode)
        try:
            Simulation(scn, run_dir_p, progress=update).run()
        except KeyboardInterrupt:  # the recording so far is written; the parent reports the interruption
            return 130
        finally:
            close()
    return 0


def _parse_fcd(path: Path) -> dict[float, dict[str, tuple[float, ...]]]:
    """{time: {vehicle: (x, y, speed, angle)}} of a SUMO FCD file."""
    out: dict[float, dict[str, tuple[float, ...]]] = {}
    current: dict[str, tuple[float, ...]] | None = None
    for event, el in ET.iterparse(path, events=("start", "end")):
        if event == "start" and el.tag == "timestep":
            current = out.setdefault(float(el.get("time")), {})
        elif event == "end" and el.tag == "vehicle" and current is not None:
            current[el.get("id")] = tuple(float(el.get(k, "nan")) for k in ("x", "y", "speed", "angle"))
        elif event == "end" and el.tag == "timestep":
            el.clear()
    return out


def traffic_divergence(fcd_a: Path, fcd_b: Path, egos: set[str], depart_time: float | None) -> dict[str, Any]:
    """Compare all non-ego vehicles' FCD rows of two runs: rows identical up to depart_time, and the
    first time (if any) any vehicle differs (position, speed, angle, or presence)."""
    a, b = _parse_fcd(Path(fcd_a)), _parse_fcd(Path(fcd_b))
    rows = 0
    first = None
    for t in sorted(set(a) | set(b)):
        va = {k: v for k, v in a.get(t, {}).items() if k not in egos}
        vb = {k: v for k, v in b.get(t, {}).items() if k not in egos}
        same = t in a and t in b and va == vb
        if not same and first is None:
            first = t
        if depart_time is not None and t <= depart_time + 1e-9 and same:
            rows += len(va)
    return {"depart_time": depart_time, "rows_compared": rows,
            "identical_until_departure": first is None or (depart_time is not None and first > depart_time + 1e-9),
            "first_divergence": first}


if __name__ == "__main__":
    sys.exit(_child(sys.argv[1:]))
