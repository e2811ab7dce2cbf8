"""The report of a compare directory (kinematic/ and dynamic/ runs on identical traffic)."""

from __future__ import annotations

import json
from pathlib import Path

from vdm_traffic.report.run import write_run_outputs
from vdm_traffic.report.tables import MODES, fmt_value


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

