"""The report of a batch directory (results.parquet of vdm_traffic.batch): per-scenario and
per-vehicle summaries, kinematic-vs-dynamic deltas, failures, distribution plots."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from vdm_traffic.batch.results import (COORDINATE_COLUMNS, KEY_COLUMNS, METRIC_PREFIX, PARTIAL_SUFFIX,
                                       RESULTS_PARQUET, RUNS_DIR, STATUS_OK, WALL_TIME_COLUMN, read_status)
from vdm_traffic.errors import InputError, one_line
from vdm_traffic.report.plots import distribution_plots
from vdm_traffic.report.run import plots_md
from vdm_traffic.report.tables import (MODES, finite_number, fmt_value, group_key, is_number, md_table, md_text,
                                      write_csv, write_text)

OK_STATUSES = frozenset({STATUS_OK, "success", "succeeded", "done", "completed", "complete"})
# bookkeeping columns of results.parquet (and of tables like it): neither coordinates nor metrics
BOOKKEEPING = (*KEY_COLUMNS, "run_dir", "out_dir", "path", "error", WALL_TIME_COLUMN,
               "sim_time_s", "config_hash", "end_reason", "depart_time", "end_time", "rows", "metrics_note",
               "traceback", "pid")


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
        skip = set(COORDINATE_COLUMNS) | set(BOOKKEEPING)
        for name, values in cols.items():
            if (name not in skip and not name.startswith(("override", "set")) and values
                    and all(v is None or is_number(v) for v in values) and any(v is not None for v in values)):
                names.append(name)
    return names, units


def _coordinate_names(cols: Mapping[str, list[Any]], metrics: Sequence[str], batch_dir: Path) -> list[str]:
    """Coordinates: scenario, vehicle, seed, mode, then the swept keys (overrides, driver.*, fields).
    The swept keys are those of the runs' status.json "coordinates" (vdm_traffic.batch); without any
    status.json, every column that is neither a metric nor bookkeeping, in the table's order."""
    swept: list[str] = []
    found = False
    for run_id in dict.fromkeys(str(r) for r in cols["run_id"]):
        if Path(run_id).name != run_id or run_id in ("", ".", ".."):  # a crafted table: stay in runs/
            continue
        for name in (run_id, run_id + PARTIAL_SUFFIX):
            status = read_status(batch_dir / RUNS_DIR / name)
            coords = status.get("coordinates") if isinstance(status, dict) else None
            if isinstance(coords, dict):
                found = True
                swept += [k for k in coords if k in cols and k not in swept]
    known = [c for c in COORDINATE_COLUMNS if c in cols]
    if found:
        return known + [c for c in swept if c not in known]
    return known + [c for c in cols if c not in known and c not in metrics and c not in BOOKKEEPING
                    and not c.startswith(METRIC_PREFIX)]


def _ok(status: Any) -> bool:
    return str(status).lower() in OK_STATUSES


def _group_summary(rows: list[dict[str, Any]], by: Sequence[str], metrics: Sequence[str]) -> list[list[Any]]:
    """One row per (group..., metric): n runs with a value, mean, min, max."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(group_key(r.get(c)) for c in by), []).append(r)
    out = []
    for g in sorted(groups):
        members = groups[g]
        for name in metrics:
            vals = [v for v in (finite_number(r.get(name)) for r in members) if v is not None]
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
        mode = group_key(r.get("mode"))
        if mode in MODES:
            by_key.setdefault(tuple(group_key(r.get(c)) for c in other), {}).setdefault(mode, r)
    out = []
    for k in sorted(by_key):
        both = by_key[k]
        if set(both) != set(MODES):
            continue
        kin, dyn = both["kinematic"], both["dynamic"]
        deltas = {}
        for name in metrics:
            a, b = finite_number(kin.get(name)), finite_number(dyn.get(name))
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



def write_batch_report(d: Path) -> Path:
    d = Path(d)
    cols = _read_results(d / RESULTS_PARQUET)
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
    write_csv(d / "summary_by_scenario.csv", [*by_scn, "metric", *stats], scn_rows)
    write_csv(d / "summary_by_vehicle.csv", [*by_veh, "metric", *stats], veh_rows)
    pairs = _pairs(ok_rows, coords, metrics)
    key_names = list(pairs[0]["key"]) if pairs else [c for c in coords if c != "mode"] + ["ego"]
    write_csv(d / "deltas.csv", [*key_names, "kinematic_run", "dynamic_run", *metrics],
               [[*p["key"].values(), p["kinematic"], p["dynamic"], *(p["deltas"][m] for m in metrics)]
                for p in pairs])
    fail_cols = ["run_id", *coords, "ego", "status", "reason"]
    write_csv(d / "failures.csv", fail_cols, [[group_key(r.get(c)) for c in fail_cols] for r in failed])
    plots = distribution_plots(ok_rows, metrics, units, pairs, plot_dir)

    lines = [f"# Batch report: {md_text(d.name)}", "",
             f"- {n} result rows ({len({str(r) for r in cols['run_id']})} runs): {len(ok_rows)} ok, "
             f"{len(failed)} failed",
             "- coordinates: " + (", ".join(f"`{c}`" for c in coords) or "none"),
             "- metrics: " + (", ".join(f"`{m}`" for m in metrics) or "none found"),
             "- tables: `summary_by_scenario.csv`, `summary_by_vehicle.csv`, `deltas.csv`, `failures.csv`",
             "", "## Failures", ""]
    if failed:
        lines.append(md_table(fail_cols, [[group_key(r.get(c)) or "-" for c in fail_cols] for r in failed],
                              ["l"] * len(fail_cols)))
    else:
        lines.append("None.\n")
    if "end_reason" in cols:
        lines += ["## End reasons", "", "Successful runs by how each ego's drive ended.", ""]
        by = [c for c in ("scenario", "mode") if c in cols]
        counts: dict[tuple, int] = {}
        for r in ok_rows:
            k = (*(group_key(r.get(c)) for c in by), group_key(r.get("end_reason")) or "-")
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
    lines.append(plots_md(plots, d) if plots else "No metric values to plot.\n")
    return write_text(d / "report.md", "\n".join(lines).rstrip() + "\n")

