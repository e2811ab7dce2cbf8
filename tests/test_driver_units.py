"""Unit tests of the driver's pieces (no SUMO): paths, lane plans, target speed, lane-change wishes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vdm_traffic.driver.sumo_wish import next_target_speed
from vdm_traffic.driver.path import LanePath, build_path, plan_lanes
from vdm_traffic.sumo.adapter import lane_change_wish
from conftest import vehicle


def _circle(radius, arc, step=2.0):
    return [(radius * math.sin(a / radius), radius - radius * math.cos(a / radius))
            for a in np.arange(0.0, arc + 1e-9, step)]


def test_heading_curvature_and_speed_cap_on_a_circle():
    p = LanePath(["l"], [(x, 0.0) for x in range(-100, 1, 10)] + _circle(50.0, 60.0)[1:],
                 [0.0])
    s_curve = 100.0 + 30.0
    assert p.curvature(s_curve) == pytest.approx(1 / 50.0, rel=0.02)
    assert p.heading(s_curve) == pytest.approx(30.0 / 50.0, abs=0.01)
    assert p.curvature(50.0) == pytest.approx(0.0, abs=1e-9)
    # on the arc v = sqrt(a_y R); 40 m before it, braking at 3 m/s^2 allows sqrt(v^2 + 2 b d)
    assert p.speed_cap(s_curve, 3.0, 3.0) == pytest.approx(math.sqrt(3.0 * 50.0), rel=0.02)
    # 48 m before the full curvature (taken over +-4 m chords: reached at s = 104 m)
    before = p.speed_cap(56.0, 3.0, 3.0)
    assert before == pytest.approx(math.sqrt(3.0 * 50.0 + 2 * 3.0 * 48.0), rel=0.02)
    assert p.speed_cap(0.0, 3.0, 3.0) > before


@pytest.mark.parametrize("radius", [8.0, 25.0, 200.0])
def test_hinted_projection_equals_the_full_search(radius):
    p = LanePath(["l"], _circle(radius, min(150.0, 5.5 * radius)), [0.0])
    hint = None
    for s in np.arange(0.0, p.length, 0.3):
        x, y = p.point(s)
        h = p.heading(s)
        for off in (-1.0, 0.0, 0.4):
            q = (x - off * math.sin(h), y + off * math.cos(h))
            a, b = p.project(*q, hint), p.project(*q)
            assert a.s == pytest.approx(b.s, abs=1e-9) and a.offset == pytest.approx(b.offset, abs=1e-9)
        hint = a.segment
    assert p.project(0.0, 0.4).offset == pytest.approx(0.4, abs=0.01)  # + = left of the path (a chord: ~0.4)


class FakeNet:
    """A left turn across an internal junction (two internal lanes), then a straight junction."""

    shapes = {
        "a_0": ((0.0, 0.0), (100.0, 0.0)), "a_1": ((0.0, 3.2), (100.0, 3.2)),
        ":J_0_0": ((100.0, 3.2), (104.0, 4.0)), ":J_1_0": ((104.0, 4.0), (106.0, 10.0)),
        ":J_2_0": ((100.0, 0.0), (110.0, 0.0)),
        "b_0": ((106.0, 10.0), (106.0, 110.0)), "b_1": ((109.2, 10.0), (109.2, 110.0)),
        ":K_0_0": ((106.0, 110.0), (106.0, 116.0)), "c_0": ((106.0, 116.0), (106.0, 300.0)),
        "d_0": ((110.0, 0.0), (200.0, 0.0)),
    }
    links = {
        "a_1": (("b_0", ":J_0_0"), ("b_1", ":J_0_0")), ":J_0_0": (("b_0", ":J_1_0"),), ":J_1_0": (("b_0", ""),),
        "a_0": (("d_0", ":J_2_0"),),
        "b_0": (("c_0", ":K_0_0"),), ":K_0_0": (("c_0", ""),), "b_1": (),
    }

    def lane_shape(self, lane):
        return self.shapes[lane]

    def lane_links(self, lane):
        return self.links.get(lane, ())

    def lane_edge(self, lane):
        return lane.rsplit("_", 1)[0]


def test_lane_plan_through_an_internal_junction_and_preferred_lanes():
    net, route = FakeNet(), ["a", "b", "c"]
    lanes = plan_lanes(net, "a_1", route, 0, 1000.0, preferred=("a_1", "b_0", "c_0"))
    assert lanes == ["a_1", ":J_0_0", ":J_1_0", "b_0", ":K_0_0", "c_0"]
    path = build_path(net, lanes)
    assert path.edges == frozenset({"a", ":J_0", ":J_1", "b", ":K_0", "c"})
    assert path.lane_at(102.0) == ":J_0_0" and path.lane_at(150.0) == "b_0"
    # a lane that does not reach the next route edge ends the plan (SUMO will ask for a change)
    assert plan_lanes(net, "a_0", route, 0, 1000.0) == ["a_0"]
    # the plan stops once it is long enough
    assert plan_lanes(net, "a_1", route, 0, 50.0) == ["a_1"]


def test_next_target_speed_reads_sumo_krauss_style():
    dt, acc, dec = 0.1, 2.6, 4.5
    # inside the band: an absolute target (speed limit, safe speed)
    assert next_target_speed(13.89, 13.8, 13.7, acc, dec, dt) == 13.89
    # at the braking bound: SUMO brakes as hard as it may, applied from the present speed
    assert next_target_speed(10.0 - 0.45, 10.0, 9.8, acc, dec, dt) == pytest.approx(9.8 - 0.45)
    # at the acceleration bound likewise
    assert next_target_speed(5.26, 5.0, 5.1, acc, dec, dt) == pytest.approx(5.36)
    assert next_target_speed(0.0, 0.3, 0.1, acc, dec, dt) == 0.0  # never negative


def test_a_dawdled_acceleration_is_followed_at_sumos_mean_rate():
    """Krauss with sigma 0.5 wishes v_then + (1 - 0.5 r) accel dt, r uniform in [0, 1]: every such wish is
    SUMO accelerating (the bound tested at (1 - sigma) accel), followed at the mean (1 - sigma/2) accel
    from the present speed whatever the draw; as absolute targets one step late they halved it."""
    dt, acc, dec, sigma = 0.1, 2.6, 4.5, 0.5
    for r in (0.0, 0.4, 1.0):
        wish = 5.0 + (1.0 - sigma * r) * acc * dt
        v = next_target_speed(wish, 5.0, 5.1, (1.0 - sigma) * acc, dec, dt, (1.0 - 0.5 * sigma) * acc)
        assert v == pytest.approx(5.1 + 0.75 * acc * dt)


def test_lane_change_wish_decoding():
    LEFT, RIGHT, STAY, STRATEGIC, SPEEDGAIN, URGENT = 2, 4, 1, 8, 32, 256
    assert lane_change_wish(0, RIGHT | STRATEGIC | URGENT) == (-1, True, True)  # 268
    assert lane_change_wish(STAY | LEFT | STRATEGIC | SPEEDGAIN, 0) == (0, False, False)  # 43: stay wins
    assert lane_change_wish(0, RIGHT | STRATEGIC | URGENT | 2048) == (0, False, False)  # blocked by right leader
    assert lane_change_wish(LEFT | SPEEDGAIN, 0) == (1, False, False)
    assert lane_change_wish(LEFT | SPEEDGAIN, RIGHT | STRATEGIC) == (-1, False, True)  # the route wins


def test_blocked_bits_tell_a_follower_block_apart():
    """SUMO's LCA_BLOCKED_BY_{LEFT,RIGHT}_{LEADER,FOLLOWER} (512, 1024, 2048, 4096), LCA_OVERLAPPING (8192),
    LCA_INSUFFICIENT_SPACE (16384): 1 / 2 for any block left / right, + 4 / 8 when the follower alone blocks."""
    from vdm_traffic.sumo.adapter import blocked_bits
    LEFT, RIGHT = 2, 4
    assert blocked_bits(LEFT, RIGHT) == 0
    assert blocked_bits(LEFT | 1024, 0) == 1 | 4  # the left follower
    assert blocked_bits(LEFT | 512, 0) == 1  # the left leader
    assert blocked_bits(LEFT | 512 | 1024, 0) == 1  # both
    assert blocked_bits(LEFT | 1024 | 8192, 0) == 1  # and overlapping
    assert blocked_bits(0, RIGHT | 4096) == 2 | 8
    assert blocked_bits(0, RIGHT | 16384) == 2
    assert blocked_bits(LEFT | 1024, RIGHT | 2048) == 1 | 4 | 2


def test_pedals_for_force_invert_the_wheel_forces():
    """The map without engine drag (with it: tests/test_engine_drag.py)."""
    from vdm_traffic.vehicle.inverse import pedals_for_force
    sedan_mp = vehicle(engine_drag=None)
    from vdm_traffic.vehicle.backend import FloatOps
    from vdm_traffic.vehicle.dynamics import max_drive_force
    full = max_drive_force(20.0, 3, sedan_mp, FloatOps)
    assert pedals_for_force(0.25 * full, 20.0, 3, sedan_mp) == pytest.approx((0.25, 0.0))
    assert pedals_for_force(-0.5 * sedan_mp.brake_force, 20.0, 3, sedan_mp) == pytest.approx((0.0, 0.5))
    assert pedals_for_force(2.0 * full, 20.0, 3, sedan_mp)[0] == pytest.approx(2.0)  # not clipped: saturation shows
    # past the fuel cut no drive force exists: full throttle is what the force asks for
    beyond = 1.01 * sedan_mp.omega_max * sedan_mp.wheel_radius / sedan_mp.ratios[0]
    assert pedals_for_force(100.0, beyond, 0, sedan_mp) == (1.0, 0.0)


def test_rate_limit_moves_at_most_the_allowed_change():
    from vdm_traffic.vehicle.backend import rate_limit
    assert rate_limit(0.0, 1.0, 0.2) == pytest.approx(0.2)
    assert rate_limit(0.5, -1.0, 0.2) == pytest.approx(0.3)
    assert rate_limit(0.5, 0.55, 0.2) == pytest.approx(0.55)


def test_grade_is_clamped_and_filtered():
    """Both modes see (and record) the same grade: SUMO's slope clamped, then low-pass filtered."""
    from vdm_traffic.agents import RoadConditions
    limit = 0.35
    road = RoadConditions.of({}, {}, 0.5, limit, 0.1)
    gain = road.grade_gain
    assert gain == pytest.approx(0.2)
    g = road.filtered(0.0, 0.5 * limit)
    assert g == pytest.approx(gain * 0.5 * limit)
    g2 = road.filtered(g, 10.0)  # a spike of noisy elevation data: clamped first
    assert g2 == pytest.approx(g + gain * (limit - g))
    assert RoadConditions.of({}, {}, 0.0, limit, 0.1).grade_gain == 1.0  # no filter
    # off the network SUMO has no slope (Sumo.read: nan): the grade holds, and a start there is level
    assert road.filtered(g2, math.nan) == g2 and road.clamp(math.nan) == 0.0


def test_kinematic_rows_record_the_filtered_grade(sedan_mp):
    """SUMO drives: the row's grade force uses the filtered grade, like the dynamic ego's."""
    from vdm_traffic.agents import RoadConditions, SumoDrivenEgo
    from vdm_traffic.sumo.adapter import EgoReading
    from vdm_traffic.vehicle.model import KinematicBicycle
    from vdm_traffic.vehicle.params import load_preset

    class Net:
        def in_junction(self, lane):
            return False

    road = RoadConditions.of({}, {}, 0.5, 0.35, 0.1)
    agent = SumoDrivenEgo("ego", load_preset("midsize-sedan"), road, 0.1)
    agent.prev_yaw = None
    agent.model = KinematicBicycle(agent.mp)
    agent.reading = EgoReading(0.0, 0.0, 0.0, 0.0, 15.0, 0.0, "e_0", 0, "e", 10.0, 0.0, 0.2, 15.0, "", math.nan,
                               math.nan, 0, False, False, 0)
    agent.grade = road.filtered(0.0, agent.reading.slope)
    row = agent.row(Net(), 1.0)
    assert row.grade == pytest.approx(road.grade_gain * 0.2)  # filtered, not the raw slope
    assert row.slope == 0.2
    assert row.f_grade == pytest.approx(agent.mp.mass * 9.80665 * math.sin(row.grade))
    assert row.ego == "ego" and row.t == 1.0 and row.vx == 15.0


def test_partial_longitudinal_table_keeps_the_cosim_defaults():
    from vdm_traffic.driver.driver import COSIM_LONGITUDINAL, DriverConfig
    assert DriverConfig().longitudinal.kp == COSIM_LONGITUDINAL["kp"]
    gains = DriverConfig.model_validate({"longitudinal": {"ki": 0.1}}).longitudinal
    assert gains.kp == COSIM_LONGITUDINAL["kp"] and gains.ki == 0.1
    assert DriverConfig.model_validate({"longitudinal": {"kp": 2.0}}).longitudinal.kp == 2.0


def test_a_lane_change_starts_along_the_line_driven_and_ends_on_the_target_lane():
    """The offset profile is a quintic Hermite: offset, slope and curvature of the line driven when
    the change begins, (0, 0, 0) at its end, and its derivatives are the profile's own."""
    from vdm_traffic.driver.driver import LaneChange, lane_change_offset, lane_change_slope_curvature
    lc = LaneChange(10.0, 40.0, 3.2, 0.02, -0.003)
    start, end = 10.0 + 1e-9, 50.0 - 1e-9
    assert lane_change_offset(lc, start) == pytest.approx(3.2)
    assert lane_change_slope_curvature(lc, start) == pytest.approx((0.02, -0.003), abs=1e-9)
    assert lane_change_offset(lc, end) == pytest.approx(0.0, abs=1e-9)
    assert lane_change_slope_curvature(lc, end) == pytest.approx((0.0, 0.0), abs=1e-9)
    h = 1e-4
    for s in (12.0, 20.0, 30.0, 45.0):
        d1 = (lane_change_offset(lc, s + h) - lane_change_offset(lc, s - h)) / (2 * h)
        d2 = (lane_change_offset(lc, s + h) - 2 * lane_change_offset(lc, s) + lane_change_offset(lc, s - h)) / h ** 2
        slope, bend = lane_change_slope_curvature(lc, s)
        assert slope == pytest.approx(d1, abs=1e-7) and bend == pytest.approx(d2, abs=1e-5)


@pytest.mark.parametrize("lc", [(0.0, 35.0, -3.2, 0.0, 0.0), (5.0, 20.0, 0.42, 0.08, -0.002),
                                (0.0, 8.0, 3.2, -0.3, 0.05)])
def test_a_lane_changes_peak_curvature_is_the_largest_on_its_rest(lc):
    """lane_change_peak_curvature (closed form: the quintic's d'' at its ends and stationary points)
    against the largest |d''| sampled on a fine grid from s to the end; 10/sqrt(3) 3.2 / 35^2 parallel."""
    from vdm_traffic.driver.driver import LaneChange, lane_change_peak_curvature, lane_change_slope_curvature
    lc = LaneChange(*lc)
    for s in (lc.start_s, lc.start_s + 0.3 * lc.length, lc.start_s + 0.7 * lc.length):
        grid = np.linspace(s, lc.start_s + lc.length, 4001)[:-1]
        sampled = max(abs(lane_change_slope_curvature(lc, x)[1]) for x in grid)
        assert lane_change_peak_curvature(lc, s) == pytest.approx(sampled, rel=1e-4)
    if lc.initial_slope == 0.0:
        assert lane_change_peak_curvature(lc, lc.start_s) == pytest.approx(10 / math.sqrt(3) * 3.2 / 35.0 ** 2)


def test_the_lane_change_length_covers_the_speed_reached_during_it():
    from vdm_traffic.driver.driver import DriverConfig
    from vdm_traffic.driver.lane_choice import lane_change_length
    cfg = DriverConfig()
    steady = lane_change_length(3.2, 8.7, cfg)
    accelerating = lane_change_length(3.2, 8.7, cfg, accel=2.9, v_max=13.9)
    # peak a_y of the quintic, 10/sqrt(3) offset v^2 / L^2, at the top speed reached stays at the limit
    v_top = min(8.7 + 2.9 * accelerating / 8.7, 13.9)
    assert accelerating > steady
    assert 5.7735 * 3.2 * v_top ** 2 / accelerating ** 2 <= cfg.lane_change_lateral_accel * 1.2


def test_a_path_extended_keeps_the_lanes_behind_the_ego():
    """An extension starts at the lanes behind (a junction turn spread beyond it stays in the line)."""
    from types import SimpleNamespace
    from vdm_traffic.driver.path import shape_length
    from vdm_traffic.driver.path_update import path_from
    net, route = FakeNet(), ["a", "b", "c"]
    behind = ("a_1", ":J_0_0", ":J_1_0")
    path = path_from(net, "ego", route, "b_0", 1, 150.0, SimpleNamespace(lanes=("b_0", "c_0")), behind=behind)
    assert path.lanes[:4] == (*behind, "b_0")
    assert path.lane_starts[3] == pytest.approx(sum(shape_length(net.lane_shape(b)) for b in behind))


def test_the_lane_change_speed_keeps_curve_and_change_within_the_curves_lateral_acceleration():
    from vdm_traffic.driver.lane_choice import LC_SPEED_MARGIN, lane_change_speed
    a_lc, a_y = 1.5, 4.0
    peak = 0.02  # 1/m: an 8 m change's |d''|
    alone = LC_SPEED_MARGIN * math.sqrt(a_lc / peak)
    assert lane_change_speed(peak, math.inf, a_lc, a_y) == pytest.approx(alone)  # on a straight: the change's own cap
    kappa = 0.035  # a bend of R 29 m, v_curve = sqrt(4 / 0.035) = 10.7 m/s
    v = lane_change_speed(peak, math.sqrt(a_y / kappa), a_lc, a_y)
    assert v * v * (kappa + peak) == pytest.approx(a_y)  # v^2 (kappa + d'') = a_y exactly
    assert v < alone
    assert lane_change_speed(peak, 0.5, a_lc, a_y) == pytest.approx(alone)  # a braking floor near standstill


def test_a_change_begun_held_at_the_lanes_end_is_the_shortest(sedan_mp):
    """Held at its lane's end (SUMO waits for the change there) the car creeps through the change: it is
    lane_change_min_length long, whatever acceleration a creep pulse before it left in memory (planned for
    2 m/s^2 up to the lane's limit it was 48.7 m: the car left the network beyond the lane's end; Bologna,
    seed 1). Elsewhere the acceleration still lengthens it (test_the_lane_change_length_covers...)."""
    from types import SimpleNamespace
    from vdm_traffic.driver.driver import DriverConfig, DriverMemory
    from vdm_traffic.driver.path import shape_length
    from vdm_traffic.driver.path_update import _change_to
    from vdm_traffic.sumo.records import EgoReading

    class Net(FakeNet):
        def lane_length(self, lane):
            return shape_length(self.shapes[lane])

        def lane_max_speed(self, lane):
            return 13.89

    def length_at(pos, accel):
        r = EgoReading(pos, 0.0, 0.0, 0.0, 0.3, 0.0, "a_0", 0, "a", pos, 0.0, 0.0, 0.5, "", math.nan, math.nan,
                       1, True, True, 0)
        best = SimpleNamespace(lanes=("a_1", ":J_0_0", ":J_1_0", "b_0", ":K_0_0", "c_0"))
        _, memory = _change_to(Net(), "ego", ["a", "b", "c"], r, "a_1", best, None,
                               DriverMemory()._replace(accel=accel), (pos, 0.0), DriverConfig(), sedan_mp, 2.5,
                               1.8, 0.3, 200.0)
        return memory.lane_change.length

    assert length_at(99.0, 2.0) == DriverConfig().lane_change_min_length == length_at(99.0, 0.0)
    assert length_at(50.0, 2.0) > 40.0
