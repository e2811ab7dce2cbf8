"""PNG plots of a report (matplotlib, Agg backend, fixed pixel sizes): time series of runs, the
egos' trajectories over the road network, and a batch's metric distributions."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from vdm_traffic.errors import InputError, one_line
from vdm_traffic.recording import atomic_write, rows_of, table_columns
from vdm_traffic.report.tables import finite_number, group_key

MODE_COLOURS = {"kinematic": "tab:blue", "dynamic": "tab:orange"}
_OTHER_COLOURS = ("tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
DPI = 100
SERIES_SIZE = (10.0, 4.0)  # inches: 1000 x 400 px
TWO_PANEL_SIZE = (10.0, 6.0)  # 1000 x 600 px
MAP_SIZE = (8.0, 8.0)  # 800 x 800 px
DIST_SIZE = (10.0, 5.0)  # 1000 x 500 px
MAP_MARGIN = 30.0  # m around the egos' bounding box
# metrics plotted as distributions in a batch report when present (else the first few numeric ones)
KEY_METRICS = ("lateral_offset_rms_m", "lateral_offset_max_m", "speed_error_rms_mps", "travel_time_s",
               "mean_speed_mps", "distance_m")
MAX_DIST_PLOTS = 6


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


def _two_panels(series: list[tuple[str, str, dict[str, np.ndarray]]], top: Callable[[dict], Any],
                bottom: Callable[[dict], Any], title: str, ylabels: tuple[str, str], path: Path) -> Path:
    """Two stacked time-series panels sharing the time axis, one line per series in each."""
    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=TWO_PANEL_SIZE, dpi=DPI, sharex=True)
    for name, colour, c in series:
        a1.plot(c["t"], top(c), color=colour, lw=1.2, label=name)
        a2.plot(c["t"], bottom(c), color=colour, lw=1.2, label=name)
    a1.set(ylabel=ylabels[0], title=title)
    a2.set(xlabel="simulation time [s]", ylabel=ylabels[1])
    if not series:
        _no_data(a1)
    return _finish(fig, [a1, a2], path)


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

    paths.append(_two_panels(series, lambda c: c["ax"], lambda c: c["ay"], "Acceleration (body frame)",
                             ("ax [m/s^2]", "ay [m/s^2]"), out_dir / "acceleration.png"))

    fig, ax = plt.subplots(figsize=SERIES_SIZE, dpi=DPI)
    for name, colour, c in series:
        ax.plot(c["t"], c["lateral_offset"], color=colour, lw=1.2, label=name)
    ax.axhline(0.0, color="grey", lw=0.8)
    ax.set(xlabel="simulation time [s]", ylabel="lateral offset [m]",
           title="Lateral offset from the lane centre (SUMO, + = left; gaps: off a lane)")
    if not series:
        _no_data(ax)
    paths.append(_finish(fig, [ax], out_dir / "lateral_offset.png"))

    paths.append(_two_panels(series, lambda c: np.degrees(c["delta"]), lambda c: c["steer"],
                             "Steering: road-wheel angle (kinematic: derived from the yaw rate)",
                             ("delta [deg]", "steer [-1, 1]"), out_dir / "steering.png"))
    return paths


def _net_file(run_dir: Path) -> Path | None:
    try:
        summary = json.loads((Path(run_dir) / "summary.json").read_text())
        net = summary["config"]["sumo"]["net"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    # the summary names the scenario's network (outside the run directory): read it only if it is
    # one (a .net.xml[.gz] file with SUMO's network structure), never whatever file a summary names
    if not isinstance(net, str) or not net.endswith((".net.xml", ".net.xml.gz")) or not Path(net).is_file():
        return None
    from vdm_traffic.errors import InputError
    from vdm_traffic.sumo_inputs import read_net

    try:
        read_net(Path(net))
    except InputError:
        return None
    return Path(net)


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



def _short(name: str) -> str:
    """A scenario path shortened for a plot label: its last two components."""
    parts = Path(name).parts
    return "/".join(parts[-2:]) if len(parts) > 2 else name


def distribution_plots(rows: list[dict[str, Any]], metrics: Sequence[str], units: Mapping[str, str],
                        pairs: list[dict[str, Any]], plot_dir: Path) -> list[Path]:
    """Box plots of the key metrics per (scenario, mode), and histograms of the mode deltas."""
    plt = _pyplot()
    chosen = [m for m in KEY_METRICS if m in metrics] or list(metrics)
    chosen = [m for m in chosen if any(finite_number(r.get(m)) is not None for r in rows)][:MAX_DIST_PLOTS]
    paths = []
    for name in chosen:
        groups: dict[str, list[float]] = {}
        for r in rows:
            v = finite_number(r.get(name))
            if v is not None:
                label = _short(group_key(r.get("scenario"))) + (f"\n{r['mode']}" if r.get("mode") else "")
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

