"""Unit tests (no SUMO) of the drivable reference path, the speed profile, the intention filter and
the driving-quality measures."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from vdm_traffic.driver.driver import DriverConfig, DriverMemory
from vdm_traffic.driver.path import LanePath
from vdm_traffic.driver.lane_choice import lane_change_length
from vdm_traffic.driver.path_update import lookahead
from vdm_traffic.driver.reference import REFINE_CUTOFF, drawn_arcs, drive_path
from vdm_traffic.driver.speed_profile import (braking_profile, cog_curvature, comfortable_lateral_accel, curve_speed,
                                              drivable_curvature, full_lock_curvature, turn_speed)
from vdm_traffic.driver.sumo_wish import intention
from vdm_traffic.vehicle.dynamics import derivatives
from vdm_traffic.vehicle.state import Controls, VehicleState

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import driving_quality as dq  # noqa: E402

E = (3.2 - 1.85) / 2  # corridor half-width of a 3.2 m lane for a 1.85 m car


def _arc(radius, arc, spacing, lead=150.0):
    """Straight `lead` m, a left arc of `radius` and length `arc` with a vertex every `spacing` m (or
    just less) from (0, 0), straight `lead` m on."""
    n = max(int(math.ceil(arc / spacing)), 1)
    pts = [(-lead, 0.0), (0.0, 0.0)]
    pts += [(radius * math.sin(a / radius), radius - radius * math.cos(a / radius))
            for a in (arc * k / n for k in range(1, n + 1))]
    end = arc / radius
    x, y = pts[-1]
    return pts + [(x + lead * math.cos(end), y + lead * math.sin(end))]


def test_a_curve_has_the_road_curvature_at_any_vertex_spacing():
    radius, arc = 200.0, 250.0
    means = []
    for spacing in (1.0, 2.0, 10.0, 25.0):
        # corners spread over at most 4 s of driving at 20 m/s (as the planner asks)
        p = drive_path(LanePath(["l"], _arc(radius, arc, spacing), [0.0]), [E], longest=80.0)
        s = np.asarray(p.s)
        middle = (s > 150.0 + 0.3 * arc) & (s < 150.0 + 0.7 * arc)
        means.append(float(np.mean(p.kappa[middle])))
        assert np.max(np.abs(p.kappa[middle] * radius - 1.0)) <= 0.10
        assert np.max(np.abs(p.offsets)) <= E
    assert np.all(np.abs(np.array(means) * radius - 1.0) <= 0.03)


# the spacings; a 60 m arc drawn every 25 m has a sagitta of 1.30 m, more than the corridor's 1.25 m
# (2 x (0.675 - 0.05)): the line may bend by 5 % about 1/R at the vertices to stay inside the lane
@pytest.mark.parametrize("radius", [60.0, 150.0, 400.0])
@pytest.mark.parametrize("spacing", [1.0, 2.0, 10.0, 25.0])
def test_the_same_curve_drawn_at_any_spacing_has_curvature_1_over_r(spacing, radius):
    arc, lead = 200.0, 150.0
    longest = 4.0 * math.sqrt(3.0 * radius)  # the planner's 4 s of driving, at about the curve's speed
    p = drive_path(LanePath(["l"], _arc(radius, arc, spacing, lead), [0.0]), [E], longest=longest)
    s, kappa = np.asarray(p.s), np.asarray(p.kappa)
    interior = (s > lead + REFINE_CUTOFF) & (s < lead + arc - REFINE_CUTOFF)  # one cutoff from the arc's ends
    assert np.max(np.abs(kappa[interior] * radius - 1.0)) <= 0.10
    assert np.max(np.abs(kappa)) * radius <= 1.10  # nor tighter anywhere (the speed is planned for the peak)
    assert np.max(np.abs(p.offsets)) <= E


def test_the_drawings_arcs_pass_through_its_vertices_and_leave_corners_alone():
    """Nodes between the vertices of an arc drawn every 25 m lie on the circle (|c - centre| = R); a
    lone corner between straights and a zigzag get no arc (the drawing is taken as it is)."""
    radius, lead = 150.0, 150.0
    raw = LanePath(["l"], _arc(radius, 200.0, 25.0, lead), [0.0])
    s = np.arange(0.0, raw.length, 1.0)
    q, heading = drawn_arcs(raw, s)
    x = np.interp(s, raw.s, raw.xs) - q * np.sin(heading)
    y = np.interp(s, raw.s, raw.ys) + q * np.cos(heading)
    on_arc = (s > lead) & (s < lead + 200.0)
    assert np.hypot(x[on_arc], y[on_arc] - radius) == pytest.approx(radius, abs=1e-6)
    assert np.all(q[~on_arc] == 0.0)
    assert np.min(q[on_arc]) == pytest.approx(-radius * (1 - math.cos(12.5 / radius)), rel=2e-3)  # the sagitta
    t = math.radians(11.0)
    kink = LanePath(["l"], [(-300.0, 0.0), (0.0, 0.0), (300 * math.cos(t), 300 * math.sin(t))], [0.0])
    zigzag = LanePath(["l"], [(0.0, 0.0)] + [(2.0 * k, 0.3 * (k % 2)) for k in range(1, 20)] + [(200.0, 0.0)], [0.0])
    for path in (kink, zigzag):
        assert np.all(drawn_arcs(path, np.arange(0.0, path.length, 1.0))[0] == 0.0)


# r_min: the radius at which the comfort curve allows the speeds (5 deg: 33 m/s at 2.0 m/s^2
# needs 536 m; 11 deg: 20 m/s at 3.4 m/s^2, 118 m; 17 deg: 14 m/s at 4 m/s^2, 49 m)
# r_cut: the radius the kink was cut with before the drawing's arcs (issue 8; it must not get tighter)
@pytest.mark.parametrize("degrees, r_min, r_cut", [(3.0, 1200.0, 1561.0), (5.0, 536.0, 541.0), (11.0, 120.0, 123.0),
                                                   (17.0, 55.0, 57.5)])
def test_a_polyline_kink_is_cut_inside_the_corridor(degrees, r_min, r_cut):
    t = math.radians(degrees)
    p = drive_path(LanePath(["l"], [(-300.0, 0.0), (0.0, 0.0), (300 * math.cos(t), 300 * math.sin(t))], [0.0]), [E])
    assert 1.0 / np.max(np.abs(p.kappa)) >= max(r_min, r_cut)
    assert np.max(np.abs(p.offsets)) <= E
    # the path turns by the kink's angle, smoothly (curvature ramps: no step above 25 % of its peak per metre)
    assert p.heading(p.length) - p.heading(0.0) == pytest.approx(t, abs=1e-3)
    assert np.max(np.abs(np.diff(p.kappa))) <= 0.25 * np.max(np.abs(p.kappa)) + 1e-9


def test_a_straight_lane_is_its_centreline_and_the_ego_offset_is_kept_then_left():
    p = drive_path(LanePath(["l"], [(0.0, 0.0), (500.0, 0.0)], [0.0]), [E], 0.0, 50.0, 0.4, 60.0)
    assert p.offset_at(50.0) == pytest.approx(0.4, abs=1e-6)
    assert abs(p.offset_at(200.0)) < 1e-4  # (the smoothing spline spreads the blend by micrometres)
    assert p.project(100.0, 0.0).s == pytest.approx(100.0, abs=1e-3)


def test_comfortable_lateral_acceleration_and_curve_speed():
    cfg = DriverConfig()
    args = (cfg.curve_lateral_accel, cfg.curve_lateral_accel_high, cfg.curve_speed_low, cfg.curve_speed_high)
    assert comfortable_lateral_accel(5.0, *args) == pytest.approx(4.0)
    assert comfortable_lateral_accel(40.0, *args) == pytest.approx(2.0)
    for kappa in (1 / 8.0, 1 / 60.0, 1 / 150.0, 1 / 600.0, 1 / 3000.0):
        v = float(curve_speed(np.array([kappa]), *args)[0])
        assert v * v * kappa == pytest.approx(float(comfortable_lateral_accel(v, *args)), rel=1e-6)


def test_braking_profile_reaches_each_limit_at_the_given_deceleration():
    v = np.full(301, 30.0)
    v[200] = 10.0
    prof = braking_profile(v, 1.0, 2.5)
    assert prof[200] == pytest.approx(10.0)
    assert prof[100] == pytest.approx(math.sqrt(100.0 + 2 * 2.5 * 100.0))
    assert prof[0] == pytest.approx(30.0) and prof[250] == pytest.approx(30.0)


def test_full_lock_curvature_is_the_vehicle_models_tightest_turn(sedan_mp):
    """The dynamic model at full lock, its lateral states relaxed with the speed frozen: yaw rate / vx
    tends to tan(delta_max) / L at walking pace (the kinematic bicycle) and is below it faster (the
    tyres slip: 0.87 of it at 3 m/s), so no more lateral acceleration than v^2 times it is realised."""
    cap = full_lock_curvature(sedan_mp.wheelbase, sedan_mp.max_steer)
    assert cap == pytest.approx(math.tan(0.6) / 2.7)  # R 3.95 m for the sedan
    for v in (0.3, 0.8, 2.0, 3.2):
        vy = r = 0.0
        for _ in range(800):
            d, _ = derivatives(VehicleState(0.0, 0.0, 0.0, v, vy, r, 0), Controls(0.0, 0.0, 1.0), sedan_mp)
            vy, r = vy + 0.005 * d.vy, r + 0.005 * d.yaw_rate
        assert r / v <= cap
        if v < 0.5:
            assert r / v == pytest.approx(cap, rel=0.025)


def test_drivable_curvature_is_the_cogs_circle_capped_at_full_lock():
    d, lr, cap = 2.55, 1.6, full_lock_curvature(2.7, 0.6)
    kappa = np.array([1 / 300.0, -1 / 12.0, 1 / 1.5, -1 / 0.8])  # the last two: netconvert turns tighter than lock
    got = drivable_curvature(kappa, d, lr, cap)
    for k, g in zip(kappa[:2], got[:2]):  # R_cog^2 = R^2 - d^2 - 2 lr d (closed form)
        assert g == pytest.approx(1.0 / math.sqrt(1.0 / k ** 2 - d * d - 2 * lr * d), rel=1e-9)
        assert g == pytest.approx(abs(float(cog_curvature(np.array([k]), d, lr)[0])))
    assert np.all(got[2:] == cap)
    # the speed a drawing tighter than full lock allows is the full-lock turn's: sqrt(a_y L / tan(delta_max))
    v = curve_speed(got, 4.0, 2.0, 14.0, 33.3)
    assert v[2] == pytest.approx(math.sqrt(4.0 * 2.7 / math.tan(0.6)))


def test_turn_speed_keeps_the_cars_own_turn_at_the_comfortable_lateral_acceleration():
    args = (4.0, 2.0, 14.0, 33.3)
    for v, r in ((3.0, 0.66), (8.0, 0.5), (20.0, 0.15)):
        vt = turn_speed(r, v, 0.0, 2.6, *args)
        kappa = r / v  # the turn it drives now; at vt: vt^2 kappa = a_y(v)
        assert vt * vt * kappa == pytest.approx(float(comfortable_lateral_accel(v, *args)), rel=1e-9)
        assert turn_speed(-r, v, 0.0, 2.6, *args) == vt
    # at the sideslip of full lock (vy = vx tan(beta)) accelerating adds tan(beta) ax: the allowance shrinks
    vt = turn_speed(0.66, 3.0, 0.99, 2.6, *args)
    assert vt * vt * 0.66 / 3.0 == pytest.approx(4.0 - 0.33 * 2.6, rel=1e-9)
    assert turn_speed(0.0, 10.0, 0.0, 2.6, *args) == math.inf


def test_look_ahead_covers_braking_distance_and_two_seconds():
    assert lookahead(33.33, 2.5) >= 33.33 ** 2 / 5.0 + 2 * 33.33


def test_intention_ignores_dawdle_dips_but_passes_real_drops():
    cfg, mem = DriverConfig(), DriverMemory()
    mem = mem._replace(v_intent=intention(20.0, mem, cfg, 0.1))
    for dip in (19.9, 20.0, 19.88, 20.0, 19.95):  # Krauss dawdling: one-step dips
        f = intention(dip, mem, cfg, 0.1)
        mem = mem._replace(v_intent=f)
        assert f >= 20.0 - cfg.intent_decay * 0.1 - 1e-9
    f = intention(18.0, mem, cfg, 0.1)  # braking for a leader
    mem = mem._replace(v_intent=f)
    assert f == pytest.approx(18.0 + cfg.intent_band)
    f = intention(18.0, mem, cfg, 0.1, at_bound=True)
    assert f == 18.0


def test_intention_at_low_speed_filters_only_without_a_leader_close():
    """A junction turn at 3 m/s: SUMO's wish alternating 3.12 / 3.19 (Monaco's hairpin) is jitter
    without a leader; behind one closer than FILTER_GAP (a queue) and when stopping it is followed."""
    from vdm_traffic.driver.sumo_wish import FILTER_GAP, FILTER_STOP_SPEED
    cfg, mem = DriverConfig(), DriverMemory()
    for gap, filtered in ((math.nan, True), (FILTER_GAP + 5.0, True), (FILTER_GAP - 5.0, False)):
        m = mem._replace(v_intent=intention(3.19, mem, cfg, 0.1, gap=gap))
        f = intention(3.12, m, cfg, 0.1, gap=gap)
        assert f == (pytest.approx(3.19 - cfg.intent_decay * 0.1) if filtered else 3.12)
    m = mem._replace(v_intent=intention(1.1, mem, cfg, 0.1))
    assert intention(FILTER_STOP_SPEED - 0.05, m, cfg, 0.1) == FILTER_STOP_SPEED - 0.05  # stopping


def test_lane_change_length_keeps_its_lateral_acceleration():
    cfg = DriverConfig()
    for v in (3.0, 10.0, 20.0, 33.0):
        length = lane_change_length(3.2, v, cfg)
        assert 5.7735 * 3.2 * v * v / length ** 2 <= cfg.lane_change_lateral_accel + 1e-9
        assert length >= cfg.lane_change_min_length


def test_quality_measures():
    throttle = np.array([0.3, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.1])
    brake = np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.2, 0.0])
    assert dq.pedal_switches(throttle, brake) == 4  # coasting between does not reset a switch
    lanes = np.array(["e_0", "e_0", "e_1", "e_1", "e_0", "f_0", "f_1"])
    cols = {"lane": lanes, "edge": np.array(["e", "e", "e", "e", "e", "f", "f"]), "t": np.arange(7.0)}
    assert dq.lane_changes(cols) == (3, 1)
    # SUMO's lane flickering at a boundary mid-change (0.1 s steps): one change, no reversal
    lanes = np.array(["e_0", "e_0", "e_1", "e_0", "e_1", "e_1", "e_1"])
    assert dq.lane_changes({"lane": lanes, "edge": np.array(["e"] * 7), "t": np.arange(7) * 0.1}) == (1, 0)


def test_hard_braking_is_the_pedals_and_the_road_load_not_the_cornering_drag():
    """hard_brk counts rows with ax < -6 m/s^2 that SUMO did not ask for and whose pedals and road load,
    (F_drive - F_brake - F_aero - F_roll - F_grade) / m, give < -6 m/s^2 too: a row whose ax passes -6 m/s^2
    by the tires' cornering drag does not count, nor the brake holding the car at rest."""
    n, mass = 6, 1500.0
    cols = {k: np.zeros(n) for k in ("ay", "f_drive", "f_aero", "f_roll", "f_grade", "steer", "lane_change",
                                     "curve_limited", "throttle", "brake", "rpm")}
    cols.update(lane=np.array(["e_0"] * n), edge=np.array(["e"] * n))
    cols.update(t=np.arange(n) * 0.1, vx=np.array([10.0] * 5 + [0.0]), v_desired=np.array([10.0] * 5 + [0.0]),
                ax=np.array([0.0, -8.0, -8.0, -7.0, 0.0, 0.0]),  # rows 1, 2: -4.5 braked, -3.5 cornering drag
                f_brake=mass * np.array([0.0, 4.5, 4.5, 7.0, 0.0, 8.0]))  # row 5: the brake holds the car at rest
    assert dq.quality(cols, 0.1, mass)["hard_brk"] == 1


def test_a_curve_drawn_coarsely_has_the_curvature_of_the_road():
    """A 150 m arc drawn with a vertex every 26 m (sagitta 0.57 m, most of the corridor) is driven on
    a line whose curvature stays within 5 % of 1/150 m over the arc's middle half (before the
    drawing's arcs: 0.86-1.14, the chords' ripple)."""
    radius, spacing = 150.0, 25.0
    n = int(radius * math.pi / 2 / spacing)
    pts = [(-300.0, 0.0)] + [(radius * math.sin(a), radius - radius * math.cos(a))
                             for a in np.linspace(0.0, math.pi / 2, n + 1)] + [(radius, radius + 300.0)]
    p = drive_path(LanePath(["l"], pts, [0.0]), [E], longest=133.0)
    s, kappa = np.asarray(p.s), np.asarray(p.kappa) * radius
    middle = (s > 300.0 + 0.25 * radius * math.pi / 2) & (s < 300.0 + 0.75 * radius * math.pi / 2)
    assert np.all(np.abs(kappa[middle] - 1.0) <= 0.05)
    assert np.max(np.abs(p.offsets)) <= E


def test_a_rebuilt_path_continues_the_line_driven():
    """With `previous` the new line is the old one up to the ego and blends into its own: same
    position and heading at the ego though its kernels differ (without it the heading steps)."""
    t = math.radians(17.0)
    raw = LanePath(["l"], [(-300.0, 0.0), (0.0, 0.0), (300 * math.cos(t), 300 * math.sin(t))], [0.0])
    old = drive_path(raw, [E])
    s_car = 290.0
    args = (raw, [E], 0.0, s_car, old.offset_at(s_car), 40.0, 20.0)  # a shorter kernel: another free line
    cont, fresh = drive_path(*args, previous=old), drive_path(*args)
    assert cont.point(s_car) == pytest.approx(old.point(s_car), abs=1e-9)
    assert cont.heading(s_car) == pytest.approx(old.heading(s_car), abs=1e-5)  # (central differences)
    assert abs(fresh.heading(s_car) - old.heading(s_car)) > 1e-3
    s = np.asarray(cont.s)
    near = (s > s_car) & (s < s_car + 40.0)
    assert np.max(np.abs(np.diff(np.asarray(cont.kappa)[near]))) <= 0.25 * np.max(np.abs(cont.kappa)) + 1e-9
    assert np.max(np.abs(cont.offsets)) <= E


def test_the_cog_runs_on_a_tighter_circle_than_the_front_bumper():
    """Kinematic geometry: the car turns about a point on the rear axle's line; the bumper lr + d ahead of
    it on radius R, the CoG lr ahead: R_cog = sqrt(R^2 - d^2 - 2 lr d) (Pythagoras on that line)."""
    from vdm_traffic.driver.speed_profile import cog_curvature
    d, lr, radius = 2.3, 1.5, 7.0
    rear = math.sqrt(radius ** 2 - (lr + d) ** 2)  # the rear axle's radius
    assert cog_curvature(1.0 / radius, d, lr) == pytest.approx(1.0 / math.hypot(rear, lr), rel=1e-12)
    assert cog_curvature(np.array([1.0 / radius]), d, lr)[0] == pytest.approx(1.0 / math.hypot(rear, lr))
    assert cog_curvature(1e-4, d, lr) == pytest.approx(1e-4, rel=1e-6)  # wide curves: the same line
