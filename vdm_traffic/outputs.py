"""What a run leaves behind: trajectory.parquet, fcd.xml, summary.json (docs/cosim.md, Recording)."""

from __future__ import annotations

import platform
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from vdm_traffic._version import __version__
from vdm_traffic.metrics import ego_metrics, finite, metrics_row, parse_emergency_brakings, parse_teleports
from vdm_traffic.recording import rows_of, table_columns, write_fcd, write_json, write_table



class Recorded(Protocol):
    """What a run's files are made of (`plugin.DynamicVehicles` has it)."""

    agents: dict[str, Any]  # id -> agent with .status, .vehicle, .collisions, .mp
    events: list[dict[str, Any]]
    recorder: Any  # recording.Recorder
    dt: float
    driver: Any  # DriverConfig
    sumo_version: str | None
    steps: int
    teleports_remove: bool  # SUMO runs with --time-to-teleport.remove


def run_summary(plugin: Recorded, failure: str | None = None, sumo_log: Path | None = None,
                columns: dict[str, np.ndarray] | None = None) -> dict[str, Any]:
    """The per-ego part of summary.json (end reasons, times, the full metric set) and the events."""
    cols = columns if columns is not None else table_columns(plugin.recorder.table())
    emergency = None
    events = list(plugin.events)
    if sumo_log is not None and sumo_log.is_file():
        text = sumo_log.read_text(errors="replace")
        emergency = parse_emergency_brakings(text)
        if plugin.teleports_remove:  # SUMO lists such a removal among the arrivals: only its log tells
            events += [{"event": "removed", **e} for e in parse_teleports(text) if e["vehicle"] not in plugin.agents]
            events.sort(key=lambda e: e["t"])
    egos = {vid: ego_entry(vid, a.status, a.vehicle.name, a.collisions, cols, plugin.dt, events, emergency)
            for vid, a in plugin.agents.items()}
    return {"mode": plugin.driver.mode, "versions": versions(plugin.sumo_version), "step_length": plugin.dt,
            "steps": plugin.steps, "failure": failure, "egos": egos, "events": events}


def ego_entry(vid: str, status: Any, vehicle: str, collisions: list, cols: dict[str, np.ndarray], dt: float,
              events: list, emergency: Any) -> dict[str, Any]:
    per = rows_of(cols, vid)
    m = metrics_row(ego_metrics(per, dt, events, emergency, vid))
    return {"end_reason": status.end_reason, "depart_time": status.depart_time, "end_time": finite(status.end_time),
            "vehicle": vehicle, "rows": len(per["t"]), "collision_events": collisions,
            **{k: finite(v) for k, v in m.items()}}


def write_unstarted(scenario: Any, out_dir: Path, meta: dict[str, Any], failure: str) -> dict[str, Any]:
    """The outputs of a run whose SUMO never started: no rows, every ego ended with the failure."""
    from vdm_traffic.agents import EgoStatus
    from vdm_traffic.recording import Recorder

    table = Recorder().table()
    cols = table_columns(table)
    status = EgoStatus("ended", failure, None, None)
    egos = {e.spec.id: ego_entry(e.spec.id, status, e.vehicle.name, [], cols, scenario.spec.sumo.step_length, [], None)
            for e in scenario.egos}
    meta.pop("fcd", None)
    summary = {**meta, "mode": scenario.spec.driver.mode, "versions": versions(None),
               "step_length": scenario.spec.sumo.step_length, "steps": 0, "failure": failure, "egos": egos,
               "events": []}
    write_table(table, out_dir / "trajectory.parquet")
    return _write_summary(summary, out_dir)


def write_run_files(plugin: Recorded, out_dir: Path, meta: dict[str, Any], failure: str | None,
                    sumo_log: Path | None) -> dict[str, Any]:
    """Write the run's files; summary.json last (its presence says the others are complete)."""
    table = plugin.recorder.table()
    write_table(table, out_dir / "trajectory.parquet")
    if meta.pop("fcd", True):
        write_fcd(out_dir / "fcd.xml", plugin.recorder.rows, {vid: a.mp.cog_to_front for vid, a in plugin.agents.items()})
    return _write_summary({**meta, **run_summary(plugin, failure, sumo_log, table_columns(table))}, out_dir)


def _write_summary(summary: dict[str, Any], out_dir: Path) -> dict[str, Any]:
    order = ("scenario", "mode", "config_hash", "config", "versions", "seed", "step_length", "begin", "steps",
             "wall_time_s", "failure", "egos", "events")
    summary = {**{k: summary[k] for k in order if k in summary}, **summary}
    write_json(summary, out_dir / "summary.json")
    return summary


def versions(sumo_version: str | None) -> dict[str, str | None]:
    from importlib.metadata import PackageNotFoundError, version

    def pkg(name: str) -> str | None:
        try:
            return version(name)
        except PackageNotFoundError:
            return None

    return {"vdm_traffic": __version__, "sumo": sumo_version, "libsumo": pkg("libsumo"),
            "eclipse_sumo": pkg("eclipse-sumo"), "python": platform.python_version(), "numpy": np.__version__}
