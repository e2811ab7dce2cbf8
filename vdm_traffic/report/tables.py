"""Tables of a report: values formatted for people (fmt_value) and machines (CSV), Markdown tables,
and the metrics of run directories side by side (write_metrics_tables: metrics.csv, metrics.md)."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from vdm_traffic.metrics import run_metrics
from vdm_traffic.recording import atomic_write

MODES = ("kinematic", "dynamic")


def is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def finite_number(v: Any) -> float | None:
    """A number's value as a finite float, else None."""
    if v is None or not is_number(v):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def group_key(v: Any) -> str:
    """A cell as the text that groups and sorts rows (None: "")."""
    return "" if v is None else str(v)


def _usable(m: Any) -> bool:
    """A metric with a value to show: valid and, if numeric, finite."""
    if m is None or not m.valid or m.value is None:
        return False
    return not (is_number(m.value) and not math.isfinite(float(m.value)))


def _difference(a: Any, b: Any) -> Any:
    """b - a for two usable numeric metrics, else None."""
    if not (_usable(a) and _usable(b)) or not (is_number(a.value) and is_number(b.value)):
        return None
    if isinstance(a.value, (int, np.integer)) and isinstance(b.value, (int, np.integer)):
        return int(b.value) - int(a.value)
    return float(b.value) - float(a.value)


def _text(v: Any, missing: str, true_false: tuple[str, str], real: Callable[[float], str]) -> str:
    """A value as text: `missing` for None and non-finite numbers, booleans as `true_false`, ints as
    ints, other finite numbers through `real`, anything else str()."""
    if v is None:
        return missing
    if isinstance(v, (bool, np.bool_)):
        return true_false[0] if v else true_false[1]
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if is_number(v):
        f = float(v)
        return real(f) if math.isfinite(f) else missing
    return str(v)


def fmt_value(v: Any, digits: int = 4) -> str:
    """Human format: 4 significant digits, ints as ints, booleans yes/no."""
    return _text(v, "n/a", ("yes", "no"), lambda f: "0" if f == 0.0 else f"{f:.{digits}g}")


def _csv_value(v: Any) -> str:
    """Machine format: full precision (repr), deterministic."""
    return _text(v, "", ("true", "false"), repr)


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


_MD_SPECIAL = str.maketrans({"|": "\\|", "\n": " ", "\r": " ", "<": "&lt;", ">": "&gt;", "[": "\\[",
                             "]": "\\]", "`": "\\`", "*": "\\*", "\\": "\\\\"})


def md_text(text: Any) -> str:
    """Text this package did not write (failure reasons, ids, names from files) as inert Markdown:
    one line; no links, images, HTML, code or emphasis it could open."""
    return str(text).translate(_MD_SPECIAL)


def md_code(text: Any) -> str:
    """`text` as an inline code span it cannot leave (one line, no backticks)."""
    return "`" + " ".join(str(text).replace("`", "'").split()) + "`"


_md_escape = md_text


def md_table(header: Sequence[str], rows: Iterable[Sequence[Any]], align: Sequence[str] | None = None) -> str:
    header = [_md_escape(h) for h in header]
    align = align or ["l"] + ["r"] * (len(header) - 1)
    sep = ["---:" if a == "r" else ":---" for a in align]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(sep) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(_md_escape(c) for c in row) + " |")
    return "\n".join(lines) + "\n"


def write_text(path: Path, text: str) -> Path:
    atomic_write(path, lambda tmp: tmp.write_text(text))
    return path


def write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow([_csv_value(v) if not isinstance(v, str) else v for v in row])
    return write_text(path, buf.getvalue())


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
    csv_path = write_csv(out_dir / f"{stem}.csv", header, csv_rows)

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
    md_path = write_text(out_dir / f"{stem}.md", table)
    return csv_path, md_path, table
