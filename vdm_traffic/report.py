"""Reports a person reads: metrics tables (CSV + Markdown), PNG plots, report.md.

`write_report(dir)` works on three kinds of directory:

- a **batch** directory (has `results.parquet`, written by `vdm_traffic.batch`): per-scenario and
  per-vehicle summaries (mean/min/max of each metric), kinematic-vs-dynamic deltas where both
  modes ran for the same coordinates, distribution plots, failures with their reasons;
- a **compare** directory (has `kinematic/` and `dynamic/` run directories, written by
  `vdm_traffic.compare`): the side-by-side metrics table with differences, time-series plots of
  both modes, both trajectories over the road network;
- a single **run** directory (has `trajectory.parquet`): the same plots and its metrics.

Every table is a pure function of the files in the directory (no wall times, no dates), so the
same inputs give byte-identical tables. Plots use matplotlib's Agg backend at fixed pixel sizes.
See docs/compare.md.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from vdm_traffic.errors import InputError, one_line
from vdm_traffic.metrics import run_metrics
from vdm_traffic.recording import atomic_write, rows_of, table_columns

MODES = ("kinematic", "dynamic")
MODE_COLOURS = {"kinematic": "tab:blue", "dynamic": "tab:orange"}
_OTHER_COLOURS = ("tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
DPI = 100
SERIES_SIZE = (10.0, 4.0)  # inches: 1000 x 400 px
TWO_PANEL_SIZE = (10.0, 6.0)  # 1000 x 600 px
MAP_SIZE = (8.0, 8.0)  # 800 x 800 px
DIST_SIZE = (10.0, 5.0)  # 1000 x 500 px
MAP_MARGIN = 30.0  # m around the egos' bounding box
OK_STATUSES = frozenset({"ok", "success", "succeeded", "done", "completed", "complete"})
# batch coordinates (besides the override keys) and bookkeeping columns of results.parquet
COORDINATES = ("scenario", "vehicle", "seed", "mode")
BOOKKEEPING = ("run_id", "status", "reason", "ego", "run_dir", "out_dir", "path", "error", "wall_time_s",
               "sim_time_s", "config_hash", "end_reason", "depart_time", "end_time", "rows", "metrics_note",
               "traceback", "pid")
# metrics plotted as distributions in a batch report when present (else the first few numeric ones)
KEY_METRICS = ("lateral_offset_rms_m", "lateral_offset_max_m", "speed_error_rms_mps", "travel_time_s",
               "mean_speed_mps", "distance_m")
MAX_DIST_PLOTS = 6


# -- metrics of run directories --------------------------------------------------------------

def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _usable(m: Any) -> bool:
    """A metric with a value to show: valid and, if numeric, finite."""
    if m is None or not m.valid or m.value is None:
        return False
    return not (_is_number(m.value) and not math.isfinite(float(m.value)))


def _difference(a: Any, b: Any) -> Any:
    """b - a for two usable numeric metrics, else None."""
    if not (_usable(a) and _usable(b)) or not (_is_number(a.value) and _is_number(b.value)):
        return None
    if isinstance(a.value, (int, np.integer)) and isinstance(b.value, (int, np.integer)):
        return int(b.value) - int(a.value)
    return float(b.value) - float(a.value)


def fmt_value(v: Any, digits: int = 4) -> str:
    """Human format: 4 significant digits, ints as ints, booleans yes/no."""
    if v is None:
        return "n/a"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if _is_number(v):
        f = float(v)
        if not math.isfinite(f):
            return "n/a"
        if f == 0.0:
            return "0"
        return f"{f:.{digits}g}"
    return str(v)


def _csv_value(v: Any) -> str:
    """Machine format: full precision (repr), deterministic."""
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if _is_number(v):
        f = float(v)
        return repr(f) if math.isfinite(f) else ""
    return str(v)


def _fmt_difference(d: Any) -> str:
    if d is None:
        return "n/a"
    if d == 0:
        return "0"
    return f"{d:+.4g}" if isinstance(d, float) else f"{d:+d}"


def _metric_cell(m: Any) -> str:
    if m is None:
        return "n/a (not computed)"
    if not _usable(m):
        return f"n/a ({m.note})" if m.note else "n/a"
    return fmt_value(m.value)


def metrics_comparison(runs: Mapping[str, Path]) -> list[dict[str, Any]]:
    """Rows (ego, metric, unit, one Metric per label) of the runs, in a stable order: egos sorted,
    metrics in the order the first run that has them lists them."""
    per_label = {label: run_metrics(Path(d)) for label, d in runs.items()}
    egos = sorted({ego for m in per_label.values() for ego in m})
    rows = []
    for ego in egos:
        names: list[str] = []
        for m in per_label.values():
            for name in m.get(ego, {}):
                if name not in names:
                    names.append(name)
        for name in names:
            metrics = {label: per_label[label].get(ego, {}).get(name) for label in runs}
            unit = next((m.unit for m in metrics.values() if m is not None and m.unit), "")
            rows.append({"ego": ego, "metric": name, "unit": unit, "metrics": metrics})
    return rows


def _md_escape(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def md_table(header: Sequence[str], rows: Iterable[Sequence[Any]], align: Sequence[str] | None = None) -> str:
    header = [_md_escape(h) for h in header]
    align = align or ["l"] + ["r"] * (len(header) - 1)
    sep = ["---:" if a == "r" else ":---" for a in align]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(sep) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(_md_escape(c) for c in row) + " |")
    return "\n".join(lines) + "\n"


def _write_text(path: Path, text: str) -> Path:
    atomic_write(path, lambda tmp: tmp.write_text(text))
    return path


def _write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow([_csv_value(v) if not isinstance(v, str) else v for v in row])
    return _write_text(path, buf.getvalue())


def write_metrics_tables(runs: Mapping[str, Path], out_dir: Path, stem: str = "metrics") -> tuple[Path, Path, str]:
    """out_dir/<stem>.csv and .md: one row per (ego, metric), one column per run label and, with
    exactly the labels kinematic and dynamic, the difference dynamic - kinematic. Invalid metrics
    are "n/a" with their note, never 0 (in the CSV: value "n/a", <label>_valid false, the note in
    <label>_note).
    Returns the two paths and the Markdown table."""
    rows = metrics_comparison(runs)
    labels = list(runs)
    paired = labels == list(MODES)
    header = ["ego", "metric", "unit"]
    for label in labels:
        header += [label, f"{label}_valid", f"{label}_note"]
    if paired:
        header.append("difference")
    csv_rows = []
    for r in rows:
        line: list[Any] = [r["ego"], r["metric"], r["unit"]]
        for label in labels:
            m = r["metrics"][label]
            if m is None:
                line += ["n/a", "false", "not computed"]
            elif _usable(m):
                line += [_csv_value(m.value), "true", m.note or ""]
            else:
                line += ["n/a", "false", m.note or ""]
        if paired:
            d = _difference(r["metrics"]["kinematic"], r["metrics"]["dynamic"])
            line.append("n/a" if d is None else _csv_value(d))
        csv_rows.append(line)
    csv_path = _write_csv(out_dir / f"{stem}.csv", header, csv_rows)

    several = len({r["ego"] for r in rows}) > 1
    md_header = (["ego"] if several else []) + ["metric", "unit"] + labels
    if paired:
        md_header.append("difference (dynamic - kinematic)")
    md_rows = []
    for r in rows:
        cells = ([r["ego"]] if several else []) + [r["metric"], r["unit"] or "-"]
        cells += [_metric_cell(r["metrics"][label]) for label in labels]
        if paired:
            d = _difference(r["metrics"]["kinematic"], r["metrics"]["dynamic"])
            cells.append(_fmt_difference(d))
        md_rows.append(cells)
    align = (["l"] if several else []) + ["l", "l"] + ["r"] * (len(md_header) - (3 if several else 2))
    table = md_table(md_header, md_rows, align) if md_rows else "(no metrics: no ego recorded)\n"
    md_path = _write_text(out_dir / f"{stem}.md", table)
    return csv_path, md_path, table


# -- plots -----------------------------------------------------------------------------------

def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _read_trajectory(run_dir: Path) -> dict[str, dict[str, np.ndarray]]:
    """{ego: columns} of run_dir/trajectory.parquet."""
    import pyarrow.parquet as pq

    path = Path(run_dir) / "trajectory.parquet"
    try:
        table = pq.read_table(path)
    except Exception as err:  # noqa: BLE001 - any pyarrow failure means an unreadable file
        raise InputError(f"{path}: cannot read trajectory: {one_line(err)}") from None
    cols = table_columns(table)
    if "ego" not in cols or "t" not in cols:
        raise InputError(f"{path}: not a vdm-traffic trajectory (no t/ego columns)")
    return {ego: rows_of(cols, ego) for ego in sorted(set(cols["ego"].tolist()))}


def _colour(label: str, index: int) -> str:
    return MODE_COLOURS.get(label, _OTHER_COLOURS[index % len(_OTHER_COLOURS)])


def _series(runs: Mapping[str, Path]) -> list[tuple[str, str, dict[str, np.ndarray]]]:
    """(legend name, colour, columns) per (label, ego); linestyles vary by ego."""
    out = []
    for i, (label, run_dir) in enumerate(runs.items()):
        trajs = _read_trajectory(Path(run_dir))
        for ego, cols in trajs.items():
            name = label if len(trajs) == 1 else f"{label} {ego}"
            out.append((name, _colour(label, i), cols))
    return out


def _finish(fig, ax_list, path: Path) -> Path:
    for ax in ax_list:
        ax.grid(True, alpha=0.3)
        handles, _ = ax.get_legend_handles_labels()
        if handles:
            ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    plt = _pyplot()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=DPI, format="png"))
    plt.close(fig)
    return path


def _no_data(ax) -> None:
    ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center", color="grey")


def plot_run_comparison(runs: Mapping[str, Path], out_dir: Path) -> list[Path]:
    """Time series of each run (label -> run directory), one PNG per quantity in out_dir:
    speed.png (vx solid, SUMO's wanted speed v_desired dashed), acceleration.png (ax, ay),
    lateral_offset.png (SUMO's offset from the lane centre), steering.png (road-wheel angle
    delta and normalised steer). Returns the paths in that order."""
    plt = _pyplot()
    out_dir = Path(out_dir)
    series = _series(runs)
    paths = []

    fig, ax = plt.subplots(figsize=SERIES_SIZE, dpi=DPI)
    for name, colour, c in series:
        ax.plot(c["t"], c["vx"], color=colour, lw=1.4, label=f"{name}: vx")
        if "v_desired" in c:
            ax.plot(c["t"], c["v_desired"], color=colour, lw=1.0, ls="--", alpha=0.8, label=f"{name}: v_desired (SUMO)")
    ax.set(xlabel="simulation time [s]", ylabel="speed [m/s]", title="Speed")
    if not series:
        _no_data(ax)
    paths.append(_finish(fig, [ax], out_dir / "speed.png"))

    fig, (a1, a2) = plt.subplots(2, 1, figsize=TWO_PANEL_SIZE, dpi=DPI, sharex=True)
    for name, colour, c in series:
        a1.plot(c["t"], c["ax"], color=colour, lw=1.2, label=name)
        a2.plot(c["t"], c["ay"], color=colour, lw=1.2, label=name)
    a1.set(ylabel="ax [m/s^2]", title="Acceleration (body frame)")
    a2.set(xlabel="simulation time [s]", ylabel="ay [m/s^2]")
    if not series:
        _no_data(a1)
    paths.append(_finish(fig, [a1, a2], out_dir / "acceleration.png"))

    fig, ax = plt.subplots(figsize=SERIES_SIZE, dpi=DPI)
    for name, colour, c in series:
        ax.plot(c["t"], c["lateral_offset"], color=colour, lw=1.2, label=name)
    ax.axhline(0.0, color="grey", lw=0.8)
    ax.set(xlabel="simulation time [s]", ylabel="lateral offset [m]",
           title="Lateral offset from the lane centre (SUMO, + = left; gaps: off a lane)")
    if not series:
        _no_data(ax)
    paths.append(_finish(fig, [ax], out_dir / "lateral_offset.png"))

    fig, (a1, a2) = plt.subplots(2, 1, figsize=TWO_PANEL_SIZE, dpi=DPI, sharex=True)
    for name, colour, c in series:
        a1.plot(c["t"], np.degrees(c["delta"]), color=colour, lw=1.2, label=name)
        a2.plot(c["t"], c["steer"], color=colour, lw=1.2, label=name)
    a1.set(ylabel="delta [deg]", title="Steering: road-wheel angle (kinematic: derived from the yaw rate)")
    a2.set(xlabel="simulation time [s]", ylabel="steer [-1, 1]")
    if not series:
        _no_data(a1)
    paths.append(_finish(fig, [a1, a2], out_dir / "steering.png"))
    return paths


def _net_file(run_dir: Path) -> Path | None:
    try:
        summary = json.loads((Path(run_dir) / "summary.json").read_text())
        net = summary["config"]["sumo"]["net"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return Path(net) if net and Path(net).is_file() else None


def plot_trajectories_on_network(net_file: Path | None, runs: Mapping[str, Path], out_png: Path) -> Path:
    """The egos' CoG paths (coloured by run label) over the network's lane shapes (thin grey,
    sumolib), zoomed to the egos' bounding box + MAP_MARGIN. Without a readable net file the
    paths are drawn alone."""
    plt = _pyplot()
    from matplotlib.collections import LineCollection

    series = _series(runs)
    xs = np.concatenate([c["x"][np.isfinite(c["x"])] for _, _, c in series]) if series else np.zeros(0)
    ys = np.concatenate([c["y"][np.isfinite(c["y"])] for _, _, c in series]) if series else np.zeros(0)
    fig, ax = plt.subplots(figsize=MAP_SIZE, dpi=DPI)
    if xs.size:
        x0, x1, y0, y1 = xs.min() - MAP_MARGIN, xs.max() + MAP_MARGIN, ys.min() - MAP_MARGIN, ys.max() + MAP_MARGIN
    else:
        x0 = x1 = y0 = y1 = None
    title = "Ego trajectories (centre of gravity)"
    if net_file is not None and Path(net_file).is_file():
        import sumolib

        net = sumolib.net.readNet(str(net_file), withInternal=True, withPrograms=False)
        segments = []
        for edge in net.getEdges(withInternal=True):
            for lane in edge.getLanes():
                shape = lane.getShape()
                if len(shape) < 2:
                    continue
                pts = np.asarray(shape, dtype=float)[:, :2]
                if x0 is not None and (pts[:, 0].max() < x0 or pts[:, 0].min() > x1 or pts[:, 1].max() < y0
                                       or pts[:, 1].min() > y1):
                    continue
                segments.append(pts)
        ax.add_collection(LineCollection(segments, colors="0.6", linewidths=0.6, zorder=1))
        title += f" over {Path(net_file).name}"
        if x0 is None:
            (bx0, by0), (bx1, by1) = net.getBBoxXY()
            x0, x1, y0, y1 = bx0, bx1, by0, by1
    for name, colour, c in series:
        ax.plot(c["x"], c["y"], color=colour, lw=1.6, label=name, zorder=3)
        fin = np.isfinite(c["x"]) & np.isfinite(c["y"])
        if fin.any():
            i0, i1 = np.flatnonzero(fin)[[0, -1]]
            ax.plot(c["x"][i0], c["y"][i0], "o", color=colour, ms=5, zorder=4)
            ax.plot(c["x"][i1], c["y"][i1], "s", color=colour, ms=5, zorder=4)
    if x0 is not None:
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
    else:
        _no_data(ax)
    ax.set_aspect("equal", adjustable="box")
    ax.set(xlabel="x [m] (SUMO network frame)", ylabel="y [m]", title=title + "; o start, [] end")
    return _finish(fig, [ax], Path(out_png))


def plot_runs(runs: Mapping[str, Path], plot_dir: Path) -> list[Path]:
    """All run plots: the time series and the map (net file from the first run's summary)."""
    paths = plot_run_comparison(runs, plot_dir)
    net = next((n for n in (_net_file(d) for d in runs.values()) if n is not None), None)
    paths.append(plot_trajectories_on_network(net, runs, Path(plot_dir) / "trajectories.png"))
    return paths


# -- report of a run / compare directory -------------------------------------------------------

def _summary(run_dir: Path) -> dict[str, Any]:
    try:
        return json.loads((Path(run_dir) / "summary.json").read_text())
    except (OSError, ValueError):
        return {}


def _run_facts(label: str, run_dir: Path, base: Path) -> list[str]:
    s = _summary(run_dir)
    cfg = s.get("config", {}) or {}
    sumo = cfg.get("sumo", {}) or {}
    lines = [f"- **{label}** (`{_rel(run_dir, base)}/`): mode {s.get('mode', '?')}, "
             f"{s.get('steps', '?')} steps of {s.get('step_length', '?')} s from t = {s.get('begin', '?')} s"
             + (f", failure: {s['failure']}" if s.get("failure") else "")]
    for ego, e in sorted((s.get("egos") or {}).items()):
        dep = "never departed" if e.get("depart_time") is None else f"departed {fmt_value(e['depart_time'])} s"
        lines.append(f"  - ego `{ego}` ({e.get('vehicle', '?')}): {dep}, "
                     f"ended {fmt_value(e.get('end_time'))} s ({e.get('end_reason', '?')}), "
                     f"{e.get('collisions', 0)} collision(s), {e.get('teleports', 0)} teleport(s)")
    if sumo.get("extra_args"):
        lines.append(f"  - extra SUMO arguments: `{' '.join(sumo['extra_args'])}`")
    return lines


def _rel(path: Path, base: Path) -> str:
    try:
        return Path(path).resolve().relative_to(Path(base).resolve()).as_posix()
    except ValueError:
        return Path(path).as_posix()


def _plots_md(paths: Sequence[Path], base: Path) -> str:
    titles = {"speed": "Speed", "acceleration": "Acceleration", "lateral_offset": "Lateral offset",
              "steering": "Steering", "trajectories": "Trajectories over the road network"}
    out = []
    for p in paths:
        out.append(f"### {titles.get(p.stem, p.stem)}\n\n![{p.stem}]({_rel(p, base)})\n")
    return "\n".join(out)


def write_run_outputs(runs: Mapping[str, Path], out_dir: Path, heading: str, intro: Sequence[str] = ()) -> Path:
    """metrics.csv/.md, plots/*.png and report.md in out_dir for the runs (label -> run dir)."""
    out_dir = Path(out_dir)
    _, _, table = write_metrics_tables(runs, out_dir)
    plots = plot_runs(runs, out_dir / "plots")
    first = _summary(next(iter(runs.values())))
    cfg = first.get("config", {}) or {}
    sumo = cfg.get("sumo", {}) or {}
    lines = [f"# {heading}", ""]
    lines += list(intro)
    lines += [f"- scenario: `{first.get('scenario', '?')}`",
              f"- network: `{sumo.get('net', '?')}`",
              f"- seed {first.get('seed', '?')}, step {first.get('step_length', '?')} s, "
              f"begin {sumo.get('begin', '?')} s, duration {sumo.get('duration', '?')} s",
              "- versions: " + (", ".join(f"{k} {v}" for k, v in sorted((first.get("versions") or {}).items()) if v)
                                or "?")]
    for label, d in runs.items():
        lines += _run_facts(label, d, out_dir)
    lines += ["", "## Metrics", ""]
    if list(runs) == list(MODES):
        lines += ["Difference = dynamic - kinematic. \"n/a\" = the metric cannot be computed for that run "
                  "(the reason in brackets); it is never shown as 0. Full precision: `metrics.csv`.", ""]
    else:
        lines += ["\"n/a\" = the metric cannot be computed (the reason in brackets). Full precision: "
                  "`metrics.csv`.", ""]
    lines += [table, "## Plots", "", _plots_md(plots, out_dir)]
    return _write_text(out_dir / "report.md", "\n".join(lines).rstrip() + "\n")


def _compare_intro(d: Path) -> list[str]:
    info_path = d / "compare.json"
    try:
        info = json.loads(info_path.read_text())
    except (OSError, ValueError):
        info = {}
    lines = ["The same scenario run twice with the same seed and demand: first SUMO drives the ego "
             "(**kinematic**), then the dynamic bicycle model does (**dynamic**). The traffic is identical "
             "until the ego departs; afterwards it reacts to how the ego drives.", ""]
    traffic = info.get("traffic")
    if traffic:
        first = traffic.get("first_divergence")
        lines += [f"- traffic check (all vehicles' FCD, `traffic_fcd.xml`): {traffic.get('rows_compared', 0)} "
                  f"non-ego rows identical up to the ego's departure at {fmt_value(traffic.get('depart_time'))} s; "
                  + ("no divergence afterwards either" if first is None
                     else f"first difference afterwards at t = {fmt_value(first)} s")]
    return lines


def write_compare_report(d: Path) -> Path:
    d = Path(d)
    runs = {mode: d / mode for mode in MODES}
    return write_run_outputs(runs, d, f"Kinematic vs dynamic ego: {d.name}", _compare_intro(d))


# -- batch report ----------------------------------------------------------------------------

def _read_results(path: Path) -> dict[str, list[Any]]:
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except Exception as err:  # noqa: BLE001 - any pyarrow failure means an unreadable file
        raise InputError(f"{path}: cannot read batch results: {one_line(err)}") from None
    cols = table.to_pydict()
    if "status" not in cols or "run_id" not in cols:
        raise InputError(f"{path}: not a batch results table (needs run_id and status columns)")
    return cols


def _metric_names(cols: Mapping[str, list[Any]]) -> tuple[list[str], dict[str, str]]:
    """The metrics columns of results.parquet and their units: the names of metrics.METRIC_UNITS
    present, in that order; if none is, every numeric column that is neither a coordinate nor
    bookkeeping (nor an override column)."""
    from vdm_traffic.metrics import METRIC_UNITS

    names = [n for n in METRIC_UNITS if n in cols]
    units = {n: METRIC_UNITS[n] for n in names}
    if not names:
        skip = set(COORDINATES) | set(BOOKKEEPING)
        for name, values in cols.items():
            if (name not in skip and not name.startswith(("override", "set")) and values
                    and all(v is None or _is_number(v) for v in values) and any(v is not None for v in values)):
                names.append(name)
    return names, units


def _coordinate_names(cols: Mapping[str, list[Any]], metrics: Sequence[str], batch_dir: Path) -> list[str]:
    """Coordinates: scenario, vehicle, seed, mode, then the swept keys (overrides, driver.*, fields).
    The swept keys are those of the runs' status.json "coordinates" (vdm_traffic.batch); without any
    status.json, every column that is neither a metric nor bookkeeping, in the table's order."""
    swept: list[str] = []
    found = False
    for run_id in dict.fromkeys(str(r) for r in cols["run_id"]):
        for name in (run_id, run_id + ".partial"):
            try:
                coords = json.loads((batch_dir / "runs" / name / "status.json").read_text()).get("coordinates")
            except (OSError, ValueError, AttributeError):
                continue
            if isinstance(coords, dict):
                found = True
                swept += [k for k in coords if k in cols and k not in swept]
    known = [c for c in COORDINATES if c in cols]
    if found:
        return known + [c for c in swept if c not in known]
    return known + [c for c in cols if c not in known and c not in metrics and c not in BOOKKEEPING
                    and not c.startswith("metric.")]


def _num(v: Any) -> float | None:
    if v is None or not _is_number(v):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def _key(v: Any) -> str:
    return "" if v is None else str(v)


def _ok(status: Any) -> bool:
    return str(status).lower() in OK_STATUSES


def _group_summary(rows: list[dict[str, Any]], by: Sequence[str], metrics: Sequence[str]) -> list[list[Any]]:
    """One row per (group..., metric): n runs with a value, mean, min, max."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(_key(r.get(c)) for c in by), []).append(r)
    out = []
    for g in sorted(groups):
        members = groups[g]
        for name in metrics:
            vals = [v for v in (_num(r.get(name)) for r in members) if v is not None]
            if vals:
                out.append([*g, name, len(vals), len(members), float(np.mean(vals)), min(vals), max(vals)])
            else:
                out.append([*g, name, 0, len(members), None, None, None])
    return out


def _pairs(rows: list[dict[str, Any]], coords: Sequence[str], metrics: Sequence[str]) -> list[dict[str, Any]]:
    """Kinematic/dynamic pairs of successful runs with the same coordinates (all but mode) and ego."""
    other = [c for c in coords if c != "mode"] + ["ego"]
    by_key: dict[tuple, dict[str, dict[str, Any]]] = {}
    for r in rows:
        mode = _key(r.get("mode"))
        if mode in MODES:
            by_key.setdefault(tuple(_key(r.get(c)) for c in other), {}).setdefault(mode, r)
    out = []
    for k in sorted(by_key):
        both = by_key[k]
        if set(both) != set(MODES):
            continue
        kin, dyn = both["kinematic"], both["dynamic"]
        deltas = {}
        for name in metrics:
            a, b = _num(kin.get(name)), _num(dyn.get(name))
            if a is None or b is None:
                deltas[name] = None
            elif isinstance(kin[name], (int, np.integer)) and isinstance(dyn[name], (int, np.integer)):
                deltas[name] = int(dyn[name]) - int(kin[name])
            else:
                deltas[name] = b - a
        out.append({"key": dict(zip(other, k)), "kinematic": kin["run_id"], "dynamic": dyn["run_id"],
                    "deltas": deltas})
    return out


def _summary_md(rows: list[list[Any]], by: Sequence[str], units: Mapping[str, str]) -> str:
    body = []
    for r in rows:
        g, name, n, total, mean, lo, hi = r[:len(by)], *r[len(by):]
        body.append([*g, name, units.get(name) or "-", f"{n}/{total}", fmt_value(mean), fmt_value(lo), fmt_value(hi)])
    return md_table([*by, "metric", "unit", "runs with value", "mean", "min", "max"], body,
                    ["l"] * (len(by) + 2) + ["r"] * 4)


def _short(name: str) -> str:
    """A scenario path shortened for a plot label: its last two components."""
    parts = Path(name).parts
    return "/".join(parts[-2:]) if len(parts) > 2 else name


def _distribution_plots(rows: list[dict[str, Any]], metrics: Sequence[str], units: Mapping[str, str],
                        pairs: list[dict[str, Any]], plot_dir: Path) -> list[Path]:
    """Box plots of the key metrics per (scenario, mode), and histograms of the mode deltas."""
    plt = _pyplot()
    chosen = [m for m in KEY_METRICS if m in metrics] or list(metrics)
    chosen = [m for m in chosen if any(_num(r.get(m)) is not None for r in rows)][:MAX_DIST_PLOTS]
    paths = []
    for name in chosen:
        groups: dict[str, list[float]] = {}
        for r in rows:
            v = _num(r.get(name))
            if v is not None:
                label = _short(_key(r.get("scenario"))) + (f"\n{r['mode']}" if r.get("mode") else "")
                groups.setdefault(label, []).append(v)
        labels = sorted(groups)
        fig, ax = plt.subplots(figsize=DIST_SIZE, dpi=DPI)
        ax.boxplot([groups[k] for k in labels], showmeans=True)
        ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=8)
        for i, k in enumerate(labels, start=1):  # the runs themselves, jittered deterministically
            vals = np.asarray(groups[k])
            jitter = (np.arange(vals.size) % 7 - 3) * 0.03
            ax.plot(i + jitter, vals, "o", color="0.3", ms=3, alpha=0.6)
        unit = units.get(name)
        ax.set(ylabel=f"{name}" + (f" [{unit}]" if unit else ""), title=f"{name} per scenario and mode")
        paths.append(_finish(fig, [ax], plot_dir / f"dist_{name}.png"))
    for name in chosen:
        vals = [p["deltas"].get(name) for p in pairs]
        vals = [v for v in vals if v is not None]
        if not vals:
            continue
        fig, ax = plt.subplots(figsize=DIST_SIZE, dpi=DPI)
        ax.hist(vals, bins=max(5, min(30, len(vals))), color=MODE_COLOURS["dynamic"], edgecolor="0.2")
        ax.axvline(0.0, color="grey", lw=1.0)
        unit = units.get(name)
        ax.set(xlabel="dynamic - kinematic" + (f" [{unit}]" if unit else ""), ylabel="pairs",
               title=f"{name}: dynamic - kinematic ({len(vals)} pairs)")
        paths.append(_finish(fig, [ax], plot_dir / f"delta_{name}.png"))
    return paths


def write_batch_report(d: Path) -> Path:
    d = Path(d)
    cols = _read_results(d / "results.parquet")
    n = len(cols["run_id"])
    metrics, units = _metric_names(cols)
    coords = _coordinate_names(cols, metrics, d)
    rows = [{k: cols[k][i] for k in cols} for i in range(n)]
    ok_rows = [r for r in rows if _ok(r.get("status"))]
    failed = [r for r in rows if not _ok(r.get("status"))]
    plot_dir = d / "plots"

    by_scn = [c for c in ("scenario", "mode") if c in cols]
    by_veh = [c for c in ("vehicle", "mode") if c in cols]
    scn_rows = _group_summary(ok_rows, by_scn, metrics)
    veh_rows = _group_summary(ok_rows, by_veh, metrics)
    stats = ["runs_with_value", "runs", "mean", "min", "max"]
    _write_csv(d / "summary_by_scenario.csv", [*by_scn, "metric", *stats], scn_rows)
    _write_csv(d / "summary_by_vehicle.csv", [*by_veh, "metric", *stats], veh_rows)
    pairs = _pairs(ok_rows, coords, metrics)
    key_names = list(pairs[0]["key"]) if pairs else [c for c in coords if c != "mode"] + ["ego"]
    _write_csv(d / "deltas.csv", [*key_names, "kinematic_run", "dynamic_run", *metrics],
               [[*p["key"].values(), p["kinematic"], p["dynamic"], *(p["deltas"][m] for m in metrics)]
                for p in pairs])
    fail_cols = ["run_id", *coords, "ego", "status", "reason"]
    _write_csv(d / "failures.csv", fail_cols, [[_key(r.get(c)) for c in fail_cols] for r in failed])
    plots = _distribution_plots(ok_rows, metrics, units, pairs, plot_dir)

    lines = [f"# Batch report: {d.name}", "",
             f"- {n} result rows ({len({str(r) for r in cols['run_id']})} runs): {len(ok_rows)} ok, "
             f"{len(failed)} failed",
             "- coordinates: " + (", ".join(f"`{c}`" for c in coords) or "none"),
             "- metrics: " + (", ".join(f"`{m}`" for m in metrics) or "none found"),
             "- tables: `summary_by_scenario.csv`, `summary_by_vehicle.csv`, `deltas.csv`, `failures.csv`",
             "", "## Failures", ""]
    if failed:
        lines.append(md_table(fail_cols, [[_key(r.get(c)) or "-" for c in fail_cols] for r in failed],
                              ["l"] * len(fail_cols)))
    else:
        lines.append("None.\n")
    if "end_reason" in cols:
        lines += ["## End reasons", "", "Successful runs by how each ego's drive ended.", ""]
        by = [c for c in ("scenario", "mode") if c in cols]
        counts: dict[tuple, int] = {}
        for r in ok_rows:
            k = (*(_key(r.get(c)) for c in by), _key(r.get("end_reason")) or "-")
            counts[k] = counts.get(k, 0) + 1
        lines.append(md_table([*by, "end reason", "egos"], [[*k, str(n)] for k, n in sorted(counts.items())],
                              ["l"] * (len(by) + 1) + ["r"]) if counts else "No successful runs.\n")
    lines += ["## Per scenario", "", "Over the successful runs; \"runs with value\" counts those where the metric "
              "could be computed.", ""]
    lines.append(_summary_md(scn_rows, by_scn, units) if scn_rows else "No successful runs.\n")
    lines += ["## Per vehicle", ""]
    lines.append(_summary_md(veh_rows, by_veh, units) if veh_rows else "No successful runs.\n")
    lines += ["## Kinematic vs dynamic", ""]
    if pairs:
        lines += [f"{len(pairs)} pair(s) of successful runs with the same coordinates in both modes; "
                  "delta = dynamic - kinematic (per pair in `deltas.csv`).", ""]
        body = []
        for name in metrics:
            vals = [p["deltas"][name] for p in pairs if p["deltas"][name] is not None]
            body.append([name, units.get(name) or "-", f"{len(vals)}/{len(pairs)}",
                         fmt_value(float(np.mean(vals)) if vals else None), fmt_value(min(vals) if vals else None),
                         fmt_value(max(vals) if vals else None)])
        lines.append(md_table(["metric", "unit", "pairs with value", "mean delta", "min delta", "max delta"], body,
                              ["l", "l", "r", "r", "r", "r"]))
    else:
        lines.append("No coordinates ran successfully in both modes.\n")
    lines += ["## Distributions", ""]
    lines.append(_plots_md(plots, d) if plots else "No metric values to plot.\n")
    return _write_text(d / "report.md", "\n".join(lines).rstrip() + "\n")


# -- dispatch --------------------------------------------------------------------------------

def directory_kind(d: Path) -> str:
    """'batch', 'compare' or 'run'; InputError for anything else."""
    d = Path(d)
    if not d.exists():
        raise InputError(f"{d}: no such directory")
    if not d.is_dir():
        raise InputError(f"{d}: not a directory")
    if (d / "results.parquet").is_file():
        return "batch"
    if all((d / m / "trajectory.parquet").is_file() for m in MODES):
        return "compare"
    if (d / "trajectory.parquet").is_file():
        return "run"
    raise InputError(f"{d}: not a run, compare or batch directory (no trajectory.parquet, "
                     f"kinematic/ + dynamic/ runs, or results.parquet)")


def write_report(d: Path) -> Path:
    """report.md (with its tables and PNGs) for a batch, compare or run directory; returns its path."""
    d = Path(d)
    kind = directory_kind(d)
    if kind == "batch":
        return write_batch_report(d)
    if kind == "compare":
        return write_compare_report(d)
    return write_run_outputs({_summary(d).get("mode") or "run": d}, d, f"Run report: {d.name}")
