"""Metrics of one ego's recording (columns of `schema.TRAJECTORY`).

A metric that cannot be computed is None (never a made-up 0). `ego_metrics` / `run_metrics` give
the full set as `Metric`s (name, value, unit, validity, note), the set summary.json carries per
ego; `metrics_row` flattens them for tables.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np

from vdm_traffic.schema import STRING_COLUMNS

SETTLE_TIME = 2.0  # s after departure excluded from tracking metrics (initial transient)
SATURATED = 0.99  # pedal (or steer) position treated as "the vehicle cannot follow"
GEOMETRY_SETTLE = 1.0  # s around full steering lock excluded from lane keeping
LANE_START_CLAMP = 0.05  # m: at or below, SUMO's lane position is clamped to the lane start


def _rms(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(x * x))) if x.size else None


def _max_abs(x: np.ndarray) -> float | None:
    return float(np.max(np.abs(x))) if x.size else None


def _around(flag: np.ndarray, t: np.ndarray, seconds: float) -> np.ndarray:
    """flag, widened by `seconds` before and after each run of True."""
    out = flag.copy()
    for ti in t[flag]:
        out |= np.abs(t - ti) <= seconds
    return out


def lane_keeping_mask(cols: Mapping[str, np.ndarray]) -> np.ndarray:
    """Rows where lane-centre deviation is meaningful: on a normal lane outside junctions, not in a
    lane change, settled after departure, mapped inside the lane (SUMO clamps a position before
    the lane start to 0 and measures the offset off its extension), and not where the lane is
    tighter than the vehicle can turn (full steering lock, +-GEOMETRY_SETTLE s)."""
    t = cols["t"]
    lanes = cols["lane"]
    on_lane = np.array([bool(lane) for lane in lanes], dtype=bool)
    settled = t >= t[0] + SETTLE_TIME if t.size else np.zeros(0, bool)
    full_lock = _around(np.abs(cols["steer"]) >= SATURATED, t, GEOMETRY_SETTLE)
    inside = np.nan_to_num(cols["lane_pos"], nan=0.0) > LANE_START_CLAMP
    return (on_lane & ~cols["in_junction"].astype(bool) & ~cols["lane_change"].astype(bool) & settled & ~full_lock
            & inside & np.isfinite(cols["lateral_offset"]))


def speed_tracking_mask(cols: Mapping[str, np.ndarray]) -> np.ndarray:
    """Rows where the vehicle can physically follow SUMO's wanted speed: pedals not saturated, not
    slowing for a curve SUMO's wish ignores (and the row before: its speed was set in that step)."""
    t = cols["t"]
    settled = t >= t[0] + SETTLE_TIME if t.size else np.zeros(0, bool)
    curve = cols["curve_limited"].astype(bool)
    curve = curve | np.concatenate([[False], curve[:-1]])
    return (settled & np.isfinite(cols["v_desired"]) & (cols["throttle"] < SATURATED) & (cols["brake"] < SATURATED)
            & ~curve)


def finite(value: Any) -> Any:
    """JSON-safe: NaN/inf become None."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# -- the full metric set -------------------------------------------------------------------------
# Every metric is a `Metric` with a stable snake_case name (the unit is its suffix; counts have none),
# its unit, and a validity flag: a metric that cannot be computed from the recording is invalid with
# a note saying why, and its value is None (never a made-up 0).

METRIC_UNITS: dict[str, str] = {
    "travel_time_s": "s",
    "distance_m": "m",
    "mean_speed_mps": "m/s",
    "speed_error_rms_mps": "m/s",
    "speed_error_max_mps": "m/s",
    "lateral_offset_rms_m": "m",
    "lateral_offset_max_m": "m",
    "accel_long_max_mps2": "m/s^2",
    "accel_long_rms_mps2": "m/s^2",
    "accel_lat_max_mps2": "m/s^2",
    "accel_lat_rms_mps2": "m/s^2",
    "jerk_long_rms_mps3": "m/s^3",
    "jerk_long_max_mps3": "m/s^3",
    "yaw_rate_max_radps": "rad/s",
    "sideslip_max_rad": "rad",
    "ttc_min_s": "s",
    "headway_min_s": "s",
    "gap_min_m": "m",
    "collisions": "count",
    "teleports": "count",
    "emergency_brakings_near_ego": "count",
    "energy_drive_j": "J",
    "energy_brake_j": "J",
}
"""Metric name -> unit, in the order `ego_metrics` returns them (the columns of a metrics table)."""

SIDESLIP_MIN_SPEED = 1.0  # m/s: below, atan2(vy, vx) is dominated by noise (and 0/0 at rest)
HEADWAY_MIN_SPEED = 1.0  # m/s: below, gap / v explodes and says nothing about following
EMERGENCY_WINDOW = 2.0  # s either side of a warning in which the ego must have been on its lane
CONSECUTIVE = 1.5  # rows further apart than this many step lengths are not consecutive (a gap in the recording)



class Metric(NamedTuple):
    """One figure of one ego: value in `unit` (None when not valid; `note` then says why)."""

    name: str
    value: float | int | None
    unit: str
    valid: bool
    note: str


class EmergencyBraking(NamedTuple):
    """A SUMO warning "Vehicle 'X' performs emergency braking on lane 'L' with decel=D, ... time=T."

    vehicle: SUMO id; lane: lane id ('' when the line names none); time: s; decel: m/s^2 (> 0)."""

    vehicle: str
    lane: str
    time: float
    decel: float


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_EMERGENCY_RE = re.compile(
    rf"Vehicle '(?P<vehicle>.*?)' performs emergency braking(?: on lane '(?P<lane>.*?)')?"
    rf" with decel=(?P<decel>{_NUM})\b.*?\btime=(?P<time>{_NUM})")


_TELEPORT_RE = re.compile(r"Teleporting vehicle '(?P<vehicle>[^']*)'; (?P<reason>[^,]*), lane='(?P<lane>[^']*)', "
                          rf"time=(?P<time>{_NUM})")


def parse_teleports(log_text: str) -> list[dict]:
    """SUMO's "Teleporting vehicle" warnings (with --time-to-teleport.remove they are removals), in log order."""
    return [{"vehicle": m["vehicle"], "reason": m["reason"], "lane": m["lane"], "t": float(m["time"])}
            for line in log_text.splitlines() if "Teleporting vehicle" in line
            for m in [_TELEPORT_RE.search(line)] if m]


def parse_emergency_brakings(log_text: str) -> list[EmergencyBraking]:
    """The emergency-braking warnings in a SUMO log, in log order; every other line is ignored."""
    out = []
    for line in log_text.splitlines():
        if "emergency braking" not in line:  # cheap filter: logs can be long
            continue
        m = _EMERGENCY_RE.search(line)
        if m:
            out.append(EmergencyBraking(m["vehicle"], m["lane"] or "", float(m["time"]), float(m["decel"])))
    return out


def _ok(name: str, value: float | int) -> Metric:
    return Metric(name, value, METRIC_UNITS[name], True, "")


def _invalid(name: str, note: str) -> Metric:
    return Metric(name, None, METRIC_UNITS[name], False, note)


def _stat(name: str, values: np.ndarray, kind: str, why_empty: str) -> Metric:
    """max |.| or RMS of the finite values (invalid with `why_empty` when there are none)."""
    values = values[np.isfinite(values)]
    if values.size == 0:
        return _invalid(name, why_empty)
    return _ok(name, _max_abs(values) if kind == "max" else _rms(values))


def _string_array(values: Any) -> np.ndarray:
    return np.array(["" if v is None else str(v) for v in values], dtype=object)


def _pairs(t: np.ndarray, step_length: float) -> np.ndarray:
    """Mask over row pairs (i, i+1) that are consecutive steps: later, and at most CONSECUTIVE steps apart."""
    dt = np.diff(t)
    return (dt > 0) & (dt <= CONSECUTIVE * step_length + 1e-9)


def _trapezoid(y: np.ndarray, t: np.ndarray, pairs: np.ndarray) -> float:
    dt = np.diff(t)
    return float(np.sum((0.5 * (y[1:] + y[:-1]) * dt)[pairs]))


def ego_metrics(cols: Mapping[str, np.ndarray], step_length: float, events: Sequence[dict] | None = (),
                emergency: Sequence[EmergencyBraking] | None = (), ego: str = "") -> dict[str, Metric]:
    """All metrics of ONE ego from its recorded rows (`cols`: the TRAJECTORY_COLUMNS as numpy arrays,
    SI units, radians, rows in time order, `step_length` s apart).

    `events`: summary.json's "events" (collisions, teleports); `emergency`: the emergency-braking
    warnings of the SUMO log (`parse_emergency_brakings`); None for either means "not available" and
    makes the metrics built on it invalid. `ego`: the ego's id (default: the one id in cols["ego"]);
    if cols hold several egos' rows, only this ego's are used.

    Returns name -> Metric in METRIC_UNITS order:
      travel_time_s [s], distance_m [m] (path length of the CoG), mean_speed_mps [m/s];
      speed_error_rms/max_mps [m/s] (vx - SUMO's wanted speed, where `speed_tracking_mask`);
      lateral_offset_rms/max_m [m] (SUMO's lateral lane position, where `lane_keeping_mask`);
      accel_long/lat_max/rms_mps2 [m/s^2] (ax, ay columns; max of |.|);
      jerk_long_rms/max_mps3 [m/s^3] (d ax / dt between consecutive rows);
      yaw_rate_max_radps [rad/s]; sideslip_max_rad [rad] (|atan2(vy, vx)| where vx > 1 m/s);
      ttc_min_s [s] (gap / (vx - v_leader) where closing), headway_min_s [s] (gap / vx where vx > 1 m/s),
      gap_min_m [m] (SUMO's getLeader gap: front bumper + minGap to the leader's rear, so it can be < 0
      without contact);
      collisions, teleports, emergency_brakings_near_ego [count];
      energy_drive_j [J] (integral of max(f_drive vx, 0) dt), energy_brake_j [J] (integral of f_brake vx dt).
    """
    cols = {k: np.asarray(v) for k, v in cols.items()}
    ids = _string_array(cols["ego"]) if "ego" in cols else np.array([], dtype=object)
    present = sorted(set(ids.tolist()))
    if not ego:
        if len(present) > 1:
            raise ValueError(f"rows of several egos ({', '.join(present)}): say which one with ego=")
        ego = present[0] if present else ""
    elif len(present) > 1 or (present and present[0] != ego):
        mine = ids == ego
        cols = {k: v[mine] for k, v in cols.items()}
    for name in STRING_COLUMNS:
        if name in cols:
            cols[name] = _string_array(cols[name])
    t = cols["t"].astype(float)
    n = t.size
    out: dict[str, Metric] = {}

    def put(m: Metric) -> None:
        out[m.name] = m

    few = "no rows" if n == 0 else "fewer than 2 rows"
    pairs = _pairs(t, step_length) if n > 1 else np.zeros(0, bool)
    vx, vy = cols["vx"].astype(float), cols["vy"].astype(float)

    # -- travel
    if n < 2:
        for name in ("travel_time_s", "distance_m", "mean_speed_mps"):
            put(_invalid(name, few))
    else:
        travel = float(t[-1] - t[0])
        dist = float(np.sum(np.hypot(np.diff(cols["x"]), np.diff(cols["y"]))))
        put(_ok("travel_time_s", travel))
        put(_ok("distance_m", dist))
        put(_ok("mean_speed_mps", dist / travel) if travel > 0 else _invalid("mean_speed_mps", "zero travel time"))

    # -- tracking SUMO's intention, lane keeping (the masks say where they are meaningful)
    if n == 0:
        for name in ("speed_error_rms_mps", "speed_error_max_mps", "lateral_offset_rms_m", "lateral_offset_max_m"):
            put(_invalid(name, few))
    else:
        err = (vx - cols["v_desired"])[speed_tracking_mask(cols)]
        why = "no rows where the speed can be tracked (settling, saturated pedals, curve limit)"
        put(_stat("speed_error_rms_mps", err, "rms", why))
        put(_stat("speed_error_max_mps", err, "max", why))
        off = cols["lateral_offset"][lane_keeping_mask(cols)]
        why = "no rows on a normal lane outside junctions and lane changes after settling"
        put(_stat("lateral_offset_rms_m", off, "rms", why))
        put(_stat("lateral_offset_max_m", off, "max", why))

    # -- accelerations, jerk, yaw
    why = few if n == 0 else "no finite values"
    ax, ay = cols["ax"].astype(float), cols["ay"].astype(float)
    put(_stat("accel_long_max_mps2", ax, "max", why))
    put(_stat("accel_long_rms_mps2", ax, "rms", why))
    put(_stat("accel_lat_max_mps2", ay, "max", why))
    put(_stat("accel_lat_rms_mps2", ay, "rms", why))
    if pairs.any():
        jerk = (np.diff(ax) / np.where(pairs, np.diff(t), 1.0))[pairs]
        why = "no finite values"
    else:
        jerk, why = np.zeros(0), (few if n < 2 else "no two consecutive rows")
    put(_stat("jerk_long_rms_mps3", jerk, "rms", why))
    put(_stat("jerk_long_max_mps3", jerk, "max", why))
    put(_stat("yaw_rate_max_radps", cols["yaw_rate"].astype(float), "max", few if n == 0 else "no finite values"))
    moving = vx > SIDESLIP_MIN_SPEED
    put(_stat("sideslip_max_rad", np.arctan2(vy[moving], vx[moving]), "max",
              few if n == 0 else f"never faster than {SIDESLIP_MIN_SPEED:g} m/s"))

    # -- the leader
    gap = cols["gap"].astype(float)
    v_lead = cols["leader_speed"].astype(float)
    has_leader = (cols["leader"] != "") & np.isfinite(gap)
    no_leader = few if n == 0 else "no leader in range"
    closing = vx - v_lead
    approach = has_leader & np.isfinite(v_lead) & (closing > 0)
    if approach.any():
        # a gap <= 0 while closing is a contact (or inside minGap): time to collision 0
        put(_ok("ttc_min_s", float(np.min(np.maximum(gap[approach], 0.0) / closing[approach]))))
    else:
        put(_invalid("ttc_min_s", no_leader if not has_leader.any() else "never closing on a leader"))
    follow = has_leader & (vx > HEADWAY_MIN_SPEED)
    if follow.any():
        put(_ok("headway_min_s", float(np.min(gap[follow] / vx[follow]))))
    else:
        put(_invalid("headway_min_s", no_leader if not has_leader.any()
                     else f"never faster than {HEADWAY_MIN_SPEED:g} m/s behind a leader"))
    put(_ok("gap_min_m", float(np.min(gap[has_leader]))) if has_leader.any() else _invalid("gap_min_m", no_leader))

    # -- events: a count of 0 is a real answer, but only if we know the events and who the ego is
    if events is None:
        for name in ("collisions", "teleports"):
            put(_invalid(name, "no event list"))
    elif not ego:
        for name in ("collisions", "teleports"):
            put(_invalid(name, "ego id unknown"))
    else:
        put(_ok("collisions", sum(1 for e in events if e.get("event") == "collision"
                                  and ego in (e.get("collider"), e.get("victim")))))
        put(_ok("teleports", sum(1 for e in events if e.get("event") == "teleport" and e.get("vehicle") == ego)))
    if emergency is None:
        put(_invalid("emergency_brakings_near_ego", "no SUMO log"))
    elif not ego and emergency:
        put(_invalid("emergency_brakings_near_ego", "ego id unknown"))
    else:
        lanes = cols["lane"]
        count = 0
        for w in emergency:
            if w.vehicle == ego or not w.lane:
                continue
            near = (np.abs(t - w.time) <= EMERGENCY_WINDOW + 1e-9) & (lanes == w.lane)
            count += bool(near.any())
        put(_ok("emergency_brakings_near_ego", count))

    # -- energy at the wheels (trapezoid over consecutive rows)
    if pairs.any():
        p_drive = np.maximum(np.nan_to_num(cols["f_drive"].astype(float) * vx), 0.0)
        p_brake = np.nan_to_num(cols["f_brake"].astype(float) * vx)
        put(_ok("energy_drive_j", _trapezoid(p_drive, t, pairs)))
        put(_ok("energy_brake_j", _trapezoid(p_brake, t, pairs)))
    else:
        why = few if n < 2 else "no two consecutive rows"
        put(_invalid("energy_drive_j", why))
        put(_invalid("energy_brake_j", why))
    return {name: out[name] for name in METRIC_UNITS}


def metrics_row(metrics: Mapping[str, Metric]) -> dict[str, float | int | None]:
    """{name: value} for a table row; an invalid metric is None."""
    return {name: (m.value if m.valid else None) for name, m in metrics.items()}


def run_metrics(run_dir: Path) -> dict[str, dict[str, Metric]]:
    """Per-ego metrics of a finished run: run_dir/trajectory.parquet, summary.json (step_length,
    events, the ego list) and sumo.log if present (without it, emergency_brakings_near_ego is invalid).

    Egos listed in summary.json come first, in its order (an ego that never departed has invalid
    row metrics). A missing or unreadable file raises InputError naming it."""
    import pyarrow.parquet as pq

    from vdm_traffic.errors import InputError, one_line
    from vdm_traffic.recording import rows_of, table_columns
    from vdm_traffic.schema import TRAJECTORY_COLUMNS

    run_dir = Path(run_dir)
    traj_path, summary_path, log_path = run_dir / "trajectory.parquet", run_dir / "summary.json", run_dir / "sumo.log"
    try:
        table = pq.read_table(traj_path)
    except FileNotFoundError:
        raise InputError(f"{traj_path}: not found") from None
    except Exception as err:  # noqa: BLE001 - any pyarrow failure means a corrupt file
        raise InputError(f"{traj_path}: cannot read: {one_line(err)}") from None
    missing = [c for c in TRAJECTORY_COLUMNS if c not in table.column_names]
    if missing:
        raise InputError(f"{traj_path}: missing column(s) {', '.join(missing)}")
    try:
        summary = json.loads(summary_path.read_text())
    except FileNotFoundError:
        raise InputError(f"{summary_path}: not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(f"{summary_path}: cannot read: {one_line(err)}") from None
    if not isinstance(summary, dict):
        raise InputError(f"{summary_path}: not a JSON object")
    step = summary.get("step_length")
    if isinstance(step, bool) or not isinstance(step, (int, float)) or not step > 0:
        raise InputError(f"{summary_path}: step_length missing or not a positive number (got {step!r})")
    events = summary.get("events")
    if not isinstance(events, list) or not all(isinstance(e, dict) for e in events):
        raise InputError(f"{summary_path}: events missing or not a list of objects")
    egos_listed = summary.get("egos") or {}
    if not isinstance(egos_listed, dict):
        raise InputError(f"{summary_path}: egos is not an object")
    emergency = None
    if log_path.exists():
        try:
            emergency = parse_emergency_brakings(log_path.read_text(errors="replace"))
        except OSError as err:
            raise InputError(f"{log_path}: cannot read: {one_line(err)}") from None

    cols = table_columns(table.select(list(TRAJECTORY_COLUMNS)))
    cols["ego"] = _string_array(cols["ego"])
    egos = list(egos_listed) + [e for e in dict.fromkeys(cols["ego"].tolist()) if e not in egos_listed]
    return {ego: ego_metrics(rows_of(cols, ego), float(step), events, emergency, ego) for ego in egos}
