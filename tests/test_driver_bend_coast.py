"""Coasting into a bend (driver/bend_coast.py): the time a coasted bend costs against the exact
integral, the bends of a profile, when the driver lifts off, the closed throttle's deceleration
against the vehicle model, and on real SUMO a bend rolled into without the brake."""

from __future__ import annotations

import math

import numpy as np
import pytest

import geometry_nets as g
from cosim_helpers import run_scenario, trajectory
from vdm_traffic.driver.bend_coast import (BEND_DROP, COAST_HOLD, COAST_START, bend_minima, coast_decel,
                                           coast_for_bend, coasting_time_lost)
from vdm_traffic.vehicle.model import step
from vdm_traffic.vehicle.params import load_preset
from vdm_traffic.vehicle.state import Controls, Road, VehicleState, compile_params

MP = compile_params(load_preset("midsize-sedan"))


def _travel_time(v0: float, v1: float, decel: float, distance: float) -> float:
    """Time to cover `distance` m from v0, at v0 until braking at `decel` reaches v1 at its end (then
    v1), by midpoint integration of 1/v over 0.5 mm steps (independent of the closed form)."""
    n = int(distance / 5e-4)
    s = (np.arange(n) + 0.5) * (distance / n)
    v = np.sqrt(np.clip(v1 * v1 + 2.0 * decel * (distance - s), v1 * v1, v0 * v0))
    return float(np.sum(distance / n / v))


@pytest.mark.parametrize("v0, v1, a_coast, a_brake", [(15.0, 12.5, 0.43, 2.0), (14.0, 12.0, 1.0, 2.5),
                                                      (25.0, 24.0, 0.6, 2.5)])
def test_time_lost_by_coasting_is_the_integral(v0, v1, a_coast, a_brake):
    distance = (v0 * v0 - v1 * v1) / (2.0 * a_coast)  # the coasting car arrives at v1 at its end
    lost = _travel_time(v0, v1, a_coast, distance) - _travel_time(v0, v1, a_brake, distance)
    assert coasting_time_lost(v0, v1, a_coast, a_brake) == pytest.approx(lost, rel=1e-4)
    assert coasting_time_lost(v0, v1, 0.0, a_brake) == math.inf


def test_bends_are_the_profile_minima_not_its_ripples():
    p = np.r_[np.full(10, 20.0), np.linspace(20.0, 12.0, 9)[1:], [12.0, 12.0], np.linspace(12.0, 16.0, 5)[1:],
              [15.9, 16.0], np.linspace(16.0, 10.0, 4)[1:], np.full(5, 14.0)]
    s, v, lowest = bend_minima(p, 100.0, 1.0)
    first = 10 + 7  # the first node of the 12 m/s plateau
    assert s == [100.0 + first, 100.0 + int(np.argmin(p))]
    assert v == [12.0, 10.0] and lowest == [10.0, 10.0]
    assert 16.0 - 15.9 < BEND_DROP  # the dip to 15.9 is a ripple
    assert bend_minima(np.full(5, 13.0), 0.0, 1.0) == ([], [], [])


def test_the_driver_lifts_off_where_coasting_reaches_the_bend():
    bends = ([100.0], [12.0], [12.0])
    v, a_c, a_b = 14.0, 0.8, 2.5
    need = lambda s: (v * v - 12.0 * 12.0) / (2.0 * (100.0 - s))  # noqa: E731
    start = 100.0 - (v * v - 144.0) / (2.0 * COAST_START * a_c)  # where the bend needs COAST_START a_c
    assert not coast_for_bend(start - 1.0, v, bends, lambda: a_c, a_b, 0.15, False)
    assert coast_for_bend(start + 0.5, v, bends, lambda: a_c, a_b, 0.15, False)
    # once coasting it stays off the throttle down to COAST_HOLD a_c (no throttle pulse on the way)
    hold = 100.0 - (v * v - 144.0) / (2.0 * COAST_HOLD * a_c)
    assert need(hold + 0.5) < COAST_START * a_c
    assert coast_for_bend(hold + 0.5, v, bends, lambda: a_c, a_b, 0.15, True)
    assert not coast_for_bend(hold - 0.5, v, bends, lambda: a_c, a_b, 0.15, True)
    # the travel time it would cost: (1/0.8 - 1/2.5) 2^2 / 28 = 0.121 s
    assert not coast_for_bend(start + 0.5, v, bends, lambda: a_c, a_b, 0.12, False)
    # a closed throttle that hardly slows the car (downhill) does not coast into bends
    assert not coast_for_bend(start + 0.5, v, bends, lambda: 0.1, a_b, 0.15, False)
    # past the bend, or a bend that needs no less speed: nothing to coast for
    assert not coast_for_bend(101.0, v, bends, lambda: a_c, a_b, 0.15, True)
    assert not coast_for_bend(start + 0.5, 11.9, bends, lambda: a_c, a_b, 0.15, False)


def test_the_coasting_deceleration_is_asked_only_near_a_bend():
    def refuse() -> float:
        raise AssertionError("coasting deceleration computed for a far bend")
    assert not coast_for_bend(0.0, 14.0, ([300.0], [12.0], [12.0]), refuse, 2.5, 0.15, False)
    assert not coast_for_bend(0.0, 14.0, ([], [], []), refuse, 2.5, 0.15, False)
    # the next three bends are all faster than the car: one look-up
    assert not coast_for_bend(0.0, 14.0, ([50.0, 90.0, 120.0, 150.0], [15.0, 16.0, 14.5, 5.0], [14.5, 5.0, 5.0, 5.0]),
                              refuse, 2.5, 0.15, False)


@pytest.mark.parametrize("v, gear, grade", [(14.0, 2, 0.0), (14.0, 2, 0.05), (25.0, 4, 0.0), (8.0, 1, -0.02),
                                            (4.0, 0, 0.0)])  # (gear index; 0 = first, freewheeling)
def test_the_coasting_deceleration_is_the_vehicle_models(v, gear, grade):
    road = Road(grade=grade)
    state = VehicleState(0.0, 0.0, 0.0, v, 0.0, 0.0, gear)
    dt = 0.02
    after, _ = step(state, Controls(0.0, 0.0, 0.0), MP, road, dt, 0.001)
    assert after.gear == gear  # the overrun holds the gear
    assert (v - after.vx) / dt == pytest.approx(coast_decel(v, gear, MP, road), rel=0.01, abs=1e-3)


def _bend(folder, loss: float | None):
    """Straight 300 m, a 60 degree left arc of R 39 m (curve speed ~12.5 m/s against a 13.89 m/s lane),
    straight 300 m, vertex every 2 m; the ego alone."""
    toml = g._single_edge(folder, g.arc_points(39.0, 60.0, 2.0), 13.89, 60.0)
    if loss is not None:
        toml.write_text(toml.read_text() + f"\n[driver]\nbend_coast_loss = {loss}\n")
    summary = run_scenario(toml, folder / "out")
    ego = summary["egos"]["ego"]
    assert ego["end_reason"] == "arrived" and ego["collisions"] == 0
    return ego, trajectory(folder / "out", "ego")


def _switches(c) -> int:
    pedal = np.where(c["throttle"] > 0.02, 1, np.where(c["brake"] > 0.02, -1, 0))
    used = pedal[pedal != 0]
    return int(np.sum(used[1:] != used[:-1]))


@pytest.mark.sumo
def test_a_bend_that_needs_a_little_less_speed_is_rolled_into_without_the_brake(tmp_path):
    ego, c = _bend(tmp_path / "coast", None)
    braked_ego, braked = _bend(tmp_path / "brake", 0.0)
    moving = c["t"] > 2.0
    assert np.max(braked["brake"][braked["t"] > 2.0]) > 0.02 and _switches(braked) >= 2  # without: brake, throttle
    assert np.max(c["brake"][moving]) <= 0.02 and _switches(c) == 0
    assert np.min(c["vx"][moving]) < 13.0  # it did slow for the bend, on the closed throttle
    assert np.percentile(np.abs(c["ay"]), 99) <= 4.0  # and no faster through it than the braked car's limit
    # what it costs: the module's estimate is 0.15 s at most; the braked car is not a constant-deceleration ramp
    assert ego["travel_time_s"] - braked_ego["travel_time_s"] <= 0.3


def test_hold_for_bend_conditions():
    """Off the throttle for the next bend only when it needs less than the speed now, lies within the
    horizon, and the car could speed up by less than `rise` before it (profile, and SUMO's wish)."""
    from vdm_traffic.driver.bend_coast import hold_for_bend
    profile = [14.0] * 10 + [14.6] * 10 + [13.0 - 0.1 * i for i in range(10)] + [12.0] * 10  # nodes 1 m apart
    bends = bend_minima(profile, 0.0, 1.0)
    assert bends[0] == [30.0] and bends[1] == [12.0]

    def top(s1, s2):  # the profile's highest node from s1 to s2, written out
        return max(profile[int(s1):int(s2) + 1])

    assert hold_for_bend(5.0, 14.0, bends, top, 56.0, 1.0, 20.0)  # a 0.6 m/s rise: not worth it
    assert not hold_for_bend(5.0, 14.0, bends, top, 56.0, 0.5, 20.0)  # the rise is worth 0.5
    assert hold_for_bend(5.0, 14.0, bends, top, 56.0, 0.5, 14.3)  # but SUMO wants only 14.3
    assert not hold_for_bend(5.0, 14.0, bends, top, 20.0, 1.0, 20.0)  # the bend is beyond the horizon
    assert not hold_for_bend(5.0, 11.9, bends, top, 56.0, 1.0, 20.0)  # it needs no less than now
    assert not hold_for_bend(31.0, 14.0, bends, top, 56.0, 1.0, 20.0)  # past the last bend
    # at a bend's own speed the bend that counts is the next slower one (in an S-bend, the second)
    two = [14.0] * 9 + [13.6] + [13.0] * 5 + [13.5] * 10 + [11.0] * 5 + [12.0] * 5
    s_two = bend_minima(two, 0.0, 1.0)
    assert s_two[0] == [10.0, 25.0]

    def top_two(s1, s2):
        return max(two[int(s1):int(s2) + 1])

    assert hold_for_bend(9.0, 13.0, s_two, top_two, 56.0, 1.0, 20.0)  # bend 1 needs 13.0, bend 2 11.0
    assert not hold_for_bend(9.0, 13.0, s_two, top_two, 10.0, 1.0, 20.0)  # bend 2 beyond the horizon


@pytest.mark.sumo
def test_no_throttle_between_two_close_bends_when_it_would_buy_little(tmp_path):
    """An S-bend (R 50 m left, 10 m straight, R 30 m right; 22.2 m/s lane): braking into the first, the
    car could speed up by less than bend_hold_rise before the tighter second; it stays off the throttle
    (brake, throttle, brake, throttle before: two switches more) for ~0.1 s of travel time. (With a 15 m
    straight the second apex lies 4.2 s ahead when the car reaches the first's speed: beyond HOLD_TIME.)"""
    runs = {}
    for rise in (None, 0.0):
        folder = tmp_path / f"rise{rise}"
        toml = g.s_curve(folder, radius=50.0, degrees=60.0, spacing=5.0, speed=22.22, second_radius=30.0,
                         straight=10.0)
        if rise is not None:
            toml.write_text(toml.read_text() + f"\n[driver]\nbend_hold_rise = {rise}\n")
        summary = run_scenario(toml, folder / "out")
        ego = summary["egos"]["ego"]
        assert ego["end_reason"] == "arrived" and ego["collisions"] == 0
        runs[rise] = ego, trajectory(folder / "out", "ego")
    (held_ego, held), (free_ego, free) = runs[None], runs[0.0]
    assert _switches(held) == 2 and _switches(free) == 4
    assert np.percentile(np.abs(held["ay"]), 99) <= 4.0 and np.min(held["ax"]) >= -3.0
    assert held_ego["travel_time_s"] - free_ego["travel_time_s"] <= 0.2


def test_top_speed_is_the_profiles_highest_node_in_a_range():
    from vdm_traffic.driver.grid_line import GridLine
    line = GridLine()
    line._s0, line._h = 10.0, 2.0  # nodes at 10, 12, ..., 28 m
    line.profile = [5.0, 6.0, 9.0, 7.0, 4.0, 3.0, 8.0, 2.0, 1.0, 0.5]
    assert line.top_speed(12.0, 16.0) == 9.0  # nodes 12, 14, 16
    assert line.top_speed(17.0, 19.0) == 7.0  # from the node at or before 17 to the one at 18
    assert line.top_speed(-50.0, 11.0) == 5.0  # clamped at the first node
    assert line.top_speed(23.0, 99.0) == 8.0  # and at the last (nodes 22 to 28)
    line.profile = None
    assert line.top_speed(12.0, 16.0) == math.inf
