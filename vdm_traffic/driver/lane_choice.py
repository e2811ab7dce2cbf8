"""The lane-change decisions of the planner: how long a change is, and whether a discretionary one
(speed gain, keep-right, cooperation) may start now."""

from __future__ import annotations

import math

from vdm_traffic.driver.driver import DriverConfig, DriverMemory
from vdm_traffic.driver.path import LanePath
from vdm_traffic.driver.reference import DrivePath

LC_SPEED_MARGIN = 1.25  # x the speed a lane change's profile was planned for: the fastest during it


def lane_change_speed(peak: float, v_curve: float, a_lc: float, a_curve: float) -> float:
    """The fastest [m/s] during a lane change whose offset profile has the largest |d''| `peak` [1/m]
    on what remains of it: LC_SPEED_MARGIN x the speed at which that alone gives a_lc
    (lane_change_lateral_accel), and no faster than the path's curve and the change's curvature together
    allow, v^2 (kappa + d'') <= a_curve, i.e. 1 / v^2 = 1 / v_curve^2 + d'' / a_curve, v_curve being the
    speed the path allows here [m/s] (a change the route needs, through a bend: Monaco, seed 3, |a_y|
    4.1 m/s^2 before, 3.25 with it). Not where v_curve is a step's braking floor near standstill."""
    v = LC_SPEED_MARGIN * math.sqrt(a_lc / peak)
    if v_curve > 1.0:
        v = min(v, (1.0 / (v_curve * v_curve) + peak / a_curve) ** -0.5)
    return v


def lane_change_length(offset: float, v: float, cfg: DriverConfig, accel: float = 0.0,
                       v_max: float = 0.0) -> float:
    """Length [m] of a lane change over `offset` m at v m/s: at least lane_change_min_length and
    lane_change_time of driving, and long enough that the quintic offset profile's peak lateral
    acceleration 10/sqrt(3) offset v^2/L^2 stays within lane_change_lateral_accel at the speed
    the ego reaches during it, accelerating at `accel` m/s^2 (to v_max, the lane's limit, if > 0)."""
    v_top = v
    for _ in range(2):  # the length sets the duration, the duration the speed reached
        length = max(cfg.lane_change_min_length, v * cfg.lane_change_time,
                     v_top * math.sqrt(5.7735 * offset / cfg.lane_change_lateral_accel))
        v_top = v + accel * length / max(v, 1.0)
        if v_max > 0.0:
            v_top = max(min(v_top, v_max), v)
    return length


def discretionary_ok(memory: DriverMemory, cfg: DriverConfig, target_lane: str, t: float,
                     path: LanePath | None, v: float) -> bool:
    """A lane change for speed, keep-right or cooperation waits while the driver slows for a curve
    (now, or within the change's length ahead), brakes harder than lane_change_max_decel, or
    would go back to the lane it left less than lane_change_reversal_time ago."""
    if memory.curve_limited or memory.accel < -cfg.lane_change_max_decel:
        return False
    if target_lane == memory.lc_from and t - memory.lc_started < cfg.lane_change_reversal_time:
        return False
    if isinstance(path, DrivePath):
        reach = lane_change_length(3.2, v, cfg)
        for k in range(1, 5):
            if path.speed(memory.s + reach * k / 4) < v:
                return False
    return True


def keeps_route(best: dict, lane: str, target: str, ahead: float) -> bool:
    """A discretionary lane change may not lead into a lane that ends on the route soon
    (SUMO would then stop the ego at its end, waiting for a change back)."""
    if target not in best or lane not in best:
        return False
    return best[target].length >= min(best[lane].length, ahead + 100.0)
