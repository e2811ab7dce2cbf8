"""The report of run directories (a single run, or the runs of a compare): metrics tables,
plots and report.md (write_run_outputs)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping, Sequence

from vdm_traffic.report.plots import plot_runs
from vdm_traffic.report.tables import MODES, fmt_value, md_code, md_text, write_metrics_tables, write_text


def read_summary(run_dir: Path) -> dict[str, Any]:
    try:
        data = json.loads((Path(run_dir) / "summary.json").read_text())
    except (OSError, ValueError):
        return {}
    return _dicts(data) if isinstance(data, dict) else {}


def _dicts(data: dict[str, Any]) -> dict[str, Any]:
    """A crafted summary.json cannot make the report fail: the tables it reads are dicts."""
    out = dict(data)
    for key in ("config", "versions", "egos"):
        if not isinstance(out.get(key), (dict, type(None))):
            out[key] = {}
    if isinstance(out.get("config"), dict) and not isinstance(out["config"].get("sumo"), (dict, type(None))):
        out["config"] = {**out["config"], "sumo": {}}
    return out


def _run_facts(label: str, run_dir: Path, base: Path) -> list[str]:
    s = read_summary(run_dir)
    cfg = s.get("config", {}) or {}
    sumo = cfg.get("sumo", {}) or {}
    lines = [f"- **{md_text(label)}** ({md_code(rel_path(run_dir, base) + '/')}): mode {md_text(s.get('mode', '?'))}, "
             f"{md_text(s.get('steps', '?'))} steps of {md_text(s.get('step_length', '?'))} s from t = "
             f"{md_text(s.get('begin', '?'))} s" + (f", failure: {md_text(s['failure'])}" if s.get("failure") else "")]
    for ego, e in sorted((s.get("egos") or {}).items()):
        e = e if isinstance(e, dict) else {}
        dep = "never departed" if e.get("depart_time") is None else f"departed {fmt_value(e['depart_time'])} s"
        lines.append(f"  - ego {md_code(ego)} ({md_text(e.get('vehicle', '?'))}): {dep}, "
                     f"ended {fmt_value(e.get('end_time'))} s ({md_text(e.get('end_reason', '?'))}), "
                     f"{md_text(e.get('collisions', 0))} collision(s), {md_text(e.get('teleports', 0))} teleport(s)")
    if sumo.get("extra_args"):
        lines.append(f"  - extra SUMO arguments: {md_code(' '.join(map(str, sumo['extra_args'])))}")
    return lines


def rel_path(path: Path, base: Path) -> str:
    try:
        return Path(path).resolve().relative_to(Path(base).resolve()).as_posix()
    except ValueError:
        return Path(path).as_posix()


def plots_md(paths: Sequence[Path], base: Path) -> str:
    titles = {"speed": "Speed", "acceleration": "Acceleration", "lateral_offset": "Lateral offset",
              "steering": "Steering", "trajectories": "Trajectories over the road network"}
    out = []
    for p in paths:
        out.append(f"### {titles.get(p.stem, p.stem)}\n\n![{p.stem}]({rel_path(p, base)})\n")
    return "\n".join(out)


def write_run_outputs(runs: Mapping[str, Path], out_dir: Path, heading: str, intro: Sequence[str] = ()) -> Path:
    """metrics.csv/.md, plots/*.png and report.md in out_dir for the runs (label -> run dir)."""
    out_dir = Path(out_dir)
    _, _, table = write_metrics_tables(runs, out_dir)
    plots = plot_runs(runs, out_dir / "plots")
    first = read_summary(next(iter(runs.values())))
    cfg = first.get("config", {}) or {}
    sumo = cfg.get("sumo", {}) or {}
    lines = [f"# {md_text(heading)}", ""]
    lines += list(intro)
    lines += [f"- scenario: {md_code(first.get('scenario', '?'))}",
              f"- network: {md_code(sumo.get('net', '?'))}",
              f"- seed {md_text(first.get('seed', '?'))}, step {md_text(first.get('step_length', '?'))} s, "
              f"begin {md_text(sumo.get('begin', '?'))} s, duration {md_text(sumo.get('duration', '?'))} s",
              "- versions: " + (md_text(", ".join(f"{k} {v}" for k, v in sorted((first.get("versions") or {}).items())
                                                  if v)) or "?")]
    for label, d in runs.items():
        lines += _run_facts(label, d, out_dir)
    lines += ["", "## Metrics", ""]
    if list(runs) == list(MODES):
        lines += ["Difference = dynamic - kinematic. \"n/a\" = the metric cannot be computed for that run "
                  "(the reason in brackets); it is never shown as 0. Full precision: `metrics.csv`.", ""]
    else:
        lines += ["\"n/a\" = the metric cannot be computed (the reason in brackets). Full precision: "
                  "`metrics.csv`.", ""]
    lines += [table, "## Plots", "", plots_md(plots, out_dir)]
    return write_text(out_dir / "report.md", "\n".join(lines).rstrip() + "\n")

