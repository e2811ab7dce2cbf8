"""Coasting into a bend: lifting off early enough that the closed throttle alone slows the car to the
bend's speed, where that costs little time, instead of driving on and braking into it.

A driver who sees a bend that needs a little less speed lifts off the throttle and lets the car
roll into it; one who needs much less brakes (the lift-off is the first thing drivers do ahead of a
curve: Deng et al. 2023 "Naturalistic driving speed choice in curves", and the coasting phase of
eco-driving guidance). Braking into a bend costs two pedal switches (throttle -> brake -> throttle);
coasting into it none.

The time it costs, exactly for constant decelerations: from v0 to the bend's v1 (dv = v0 - v1),
coasting at a_c covers D_c = (v0^2 - v1^2) / (2 a_c) in dv / a_c; the braked car drives D_c - D_b at
v0 and brakes at a_b over D_b, so

    t_lost = dv / a_c - dv / a_b - (D_c - D_b) / v0 = (1/a_c - 1/a_b) dv^2 / (2 v0).

A bend is coasted into only when that is at most `DriverConfig.bend_coast_loss` (0.15 s): from 15 m/s on the level (a_c ~0.45
m/s^2 in 4th gear at 2,000 rpm) up to ~1.5 m/s less, up a 6 % grade (a_c ~1 m/s^2) up to ~2.7 m/s.

The closed throttle's deceleration a_c (`coast_decel`) is the vehicle model's own: engine drag in the
gear engaged (an automatic holds its gear on the overrun, `vehicle/gearbox.py`), air, rolling and
grade resistance, at the present speed and grade. The car lifts off where the bend needs a_c from
here (COAST_START a_c: the throttle takes a few tenths of a second to close, and the grade ahead may
differ), v^2 - v1^2 >= 2 COAST_START a_c (s1 - s), and stays off while it needs at least COAST_HOLD a_c
(it slows a little faster than the estimate: no throttle pulse in between). The
speed profile's braking at curve_decel stays the bound: where the estimate was too optimistic the
brake still does the rest.
"""

from __future__ import annotations

from bisect import bisect_right
from typing import Callable

import numpy as np

from vdm_traffic.vehicle.backend import FloatOps
from vdm_traffic.vehicle.dynamics import engine_drag_force
from vdm_traffic.vehicle.inverse import road_load
from vdm_traffic.vehicle.state import ModelParams, Road

COAST_START = 0.85  # x a_c: lift off once the bend needs this much (the throttle takes ~0.3 s to close, the
# estimate is the present grade's)
COAST_HOLD = 0.6  # x a_c: once off the throttle for a bend, stay off while the bend needs this much
COAST_MIN_DECEL = 0.15  # m/s^2: a closed throttle slowing the car less than this (downhill) does not coast into bends
BEND_DROP = 0.3  # m/s: a dip of the profile smaller than this below the speed before it is a ripple, not a bend
BENDS_AHEAD = 3  # bends checked ahead of the car
HOLD_TIME = 4.0  # s: braking, the car does not speed up for a bend this close that needs less than its speed
# (when it could speed up by less than DriverConfig.bend_hold_rise before it: hold_for_bend)


Bends = tuple[list[float], list[float], list[float]]  # arc lengths [m], speeds [m/s], lowest of the next BENDS_AHEAD


def bend_minima(profile: np.ndarray, s0: float, h: float) -> Bends:
    """The bends of a speed profile on an even grid (node i at s0 + i h): arc lengths [m] and speeds
    [m/s] of its local minima (the first node of a lowest plateau) at least BEND_DROP below the
    highest speed since the bend before, and per bend the lowest speed of it and the next
    BENDS_AHEAD - 1 (a car faster than none of them has nothing to coast for: one look-up)."""
    p = np.asarray(profile, float)
    if p.size < 3:
        return [], [], []
    d = np.diff(p)
    nodes = np.nonzero((d[:-1] < 0.0) & (d[1:] >= 0.0))[0] + 1
    s_out: list[float] = []
    v_out: list[float] = []
    start = 0
    for i in nodes.tolist():
        if p[start:i].max() - p[i] >= BEND_DROP:
            s_out.append(s0 + i * h)
            v_out.append(float(p[i]))
            start = i
    return s_out, v_out, [min(v_out[j:j + BENDS_AHEAD]) for j in range(len(v_out))]


def coast_decel(v: float, gear: int, mp: ModelParams, road: Road) -> float:
    """Deceleration [m/s^2, > 0 slowing] of the car coasting at v [m/s] in `gear` with the throttle
    closed: (F_drag + F_aero + F_roll + F_grade) / m (the inverse model's road load, `vehicle/inverse.py`)."""
    f_aero, f_roll, f_grade = road_load(v, mp, road)
    return (engine_drag_force(v, gear, mp, FloatOps) + f_aero + f_roll + f_grade) / mp.mass


def coasting_time_lost(v0: float, v1: float, a_coast: float, a_brake: float) -> float:
    """Travel time [s] lost by coasting at a_coast from v0 down to v1 [m/s] instead of driving on at v0
    and braking at a_brake [m/s^2] (see the module's derivation); inf when coasting does not slow."""
    if a_coast <= 0.0:
        return float("inf")
    dv = v0 - v1
    return (1.0 / a_coast - 1.0 / a_brake) * dv * dv / (2.0 * v0)


def coast_for_bend(s: float, v: float, bends: Bends, a_coast_of: Callable[[], float],
                   a_brake: float, max_loss: float, coasting: bool) -> bool:
    """Whether the car at arc length s [m] and speed v [m/s] coasts (no drive force) for a bend of
    `bends` (`bend_minima`) within the next BENDS_AHEAD. `a_coast_of()`: its coasting deceleration
    [m/s^2] (called only when a bend is near: it costs a few microseconds); `a_brake`: the profile's
    braking into curves [m/s^2]; `max_loss`: the travel time a coasted bend may cost [s]; `coasting`:
    it coasted for a bend in the last step (then kept while the bend needs COAST_HOLD of it)."""
    i = _next_slower(s, v, bends)
    if i is None:
        return False
    s_bends, v_bends, _ = bends
    share = COAST_HOLD if coasting else COAST_START
    floor = COAST_MIN_DECEL * share
    a_coast = None
    vv = v * v
    for s1, v1 in zip(s_bends[i:i + BENDS_AHEAD], v_bends[i:i + BENDS_AHEAD]):
        if v1 >= v:
            continue
        need = (vv - v1 * v1) / (2.0 * (s1 - s))  # m/s^2 from here to the bend
        if need < floor:
            continue
        if a_coast is None:
            a_coast = a_coast_of()
            if a_coast < COAST_MIN_DECEL:
                return False
        if need >= a_coast * share and coasting_time_lost(v, v1, a_coast, a_brake) <= max_loss:
            return True
    return False


def hold_for_bend(s: float, v: float, bends: Bends, top_speed: Callable[[float, float], float], horizon: float,
                  rise: float, ceiling: float) -> bool:
    """Whether the car at arc length s [m] and speed v [m/s] stays off the throttle for the next bend of
    `bends` that needs less than v (of the next BENDS_AHEAD): it lies within `horizon` m, and the speed the
    car could reach before it (`top_speed(s, s_bend)`: the path's profile, e.g. `GridLine.top_speed`; at
    most `ceiling` [m/s], SUMO's wish) is less than `rise` m/s above v (speeding up would buy nothing but
    two pedal switches)."""
    i = _next_slower(s, v, bends)
    if i is None:
        return False
    # the first of the next bends that needs less than v (at a bend's own speed, the one after it)
    s1 = next(sj for sj, vj in zip(bends[0][i:i + BENDS_AHEAD], bends[1][i:i + BENDS_AHEAD]) if vj < v)
    if s1 - s > horizon:
        return False
    return ceiling < v + rise or top_speed(s, s1) < v + rise


def _next_slower(s: float, v: float, bends: Bends) -> int | None:
    """Index of the first bend after arc length s [m], None when none of the next BENDS_AHEAD needs
    less than v [m/s] (one look-up)."""
    s_bends, _, lowest = bends
    i = bisect_right(s_bends, s)
    return None if i >= len(s_bends) or lowest[i] >= v else i
