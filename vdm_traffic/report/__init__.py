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

The modules: ``tables`` (values, Markdown/CSV tables, metrics side by side), ``plots``
(matplotlib), ``run``, ``compare`` and ``batch`` (the report of each kind of directory).
"""

from __future__ import annotations

from pathlib import Path

from vdm_traffic.batch.results import RESULTS_PARQUET
from vdm_traffic.errors import InputError
from vdm_traffic.report.batch import write_batch_report
from vdm_traffic.report.compare import write_compare_report
from vdm_traffic.report.plots import plot_run_comparison, plot_runs, plot_trajectories_on_network
from vdm_traffic.report.run import read_summary, write_run_outputs
from vdm_traffic.report.tables import MODES, fmt_value, md_table, metrics_comparison, write_metrics_tables

__all__ = ["MODES", "directory_kind", "fmt_value", "md_table", "metrics_comparison", "plot_run_comparison",
           "plot_runs", "plot_trajectories_on_network", "write_batch_report", "write_compare_report",
           "write_metrics_tables", "write_report", "write_run_outputs"]


def directory_kind(d: Path) -> str:
    """'batch', 'compare' or 'run'; InputError for anything else."""
    d = Path(d)
    if not d.exists():
        raise InputError(f"{d}: no such directory")
    if not d.is_dir():
        raise InputError(f"{d}: not a directory")
    if (d / RESULTS_PARQUET).is_file():
        if (d / "compare.json").exists():  # never replace one kind's report with another's
            raise InputError(f"{d}: has both a batch's results.parquet and a compare's compare.json; "
                             "report on a directory one command wrote")
        return "batch"
    if all((d / m / "trajectory.parquet").is_file() for m in MODES):
        return "compare"
    if (d / "trajectory.parquet").is_file():
        return "run"
    raise InputError(f"{d}: not a run, compare or batch directory (no trajectory.parquet, "
                     f"kinematic/ + dynamic/ runs, or results.parquet)")


def check_links_inside(d: Path) -> None:
    """InputError when a symbolic link in `d` (any depth) points out of it: the report would read or
    write through it (e.g. plots/ -> /elsewhere)."""
    import os

    root = Path(d).resolve()
    for top, dirs, files in os.walk(d):
        for name in dirs + files:
            p = Path(top) / name
            if p.is_symlink() and not p.resolve().is_relative_to(root):
                raise InputError(f"{d}: {p} is a symbolic link out of the directory ({p.resolve()}); the report "
                                 "reads and writes only inside it: remove the link")


def write_report(d: Path) -> Path:
    """report.md (with its tables and PNGs) for a batch, compare or run directory; returns its path."""
    d = Path(d)
    kind = directory_kind(d)
    check_links_inside(d)
    if kind == "batch":
        return write_batch_report(d)
    if kind == "compare":
        return write_compare_report(d)
    return write_run_outputs({read_summary(d).get("mode") or "run": d}, d, f"Run report: {d.name}")
