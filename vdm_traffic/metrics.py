"""Metrics of one ego's recording (columns of `recording.TRAJECTORY_COLUMNS`).

A metric that cannot be computed is None (never a made-up 0).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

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


def basic_metrics(cols: Mapping[str, np.ndarray], step_length: float) -> dict[str, Any]:
    """The summary.json figures for one ego."""
    t = cols["t"]
    if t.size == 0:
        return {"lateral_offset_rms_m": None, "lateral_offset_max_m": None, "speed_error_rms_mps": None,
                "travel_time_s": None, "distance_m": None}
    lane = lane_keeping_mask(cols)
    offsets = cols["lateral_offset"][lane]
    track = speed_tracking_mask(cols)
    speed_err = (cols["vx"] - cols["v_desired"])[track]
    dist = float(np.sum(np.hypot(np.diff(cols["x"]), np.diff(cols["y"])))) if t.size > 1 else 0.0
    return {
        "lateral_offset_rms_m": _rms(offsets),
        "lateral_offset_max_m": _max_abs(offsets),
        "speed_error_rms_mps": _rms(speed_err),
        "speed_error_max_mps": _max_abs(speed_err),
        "travel_time_s": float(t[-1] - t[0]),
        "distance_m": dist,
        "mean_speed_mps": dist / float(t[-1] - t[0]) if t[-1] > t[0] else None,
        "rows": int(t.size),
    }


def finite(value: Any) -> Any:
    """JSON-safe: NaN/inf become None."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
