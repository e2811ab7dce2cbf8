"""End to end on real libsumo: four driver behaviours of issue 8, each on a small net built here
(tests/behaviour_nets.py): a blocked lane change goes back, a car held at its lane's end creeps
into the change, a corner seen too late is braked for harder, and Krauss' dawdling is followed as
SUMO's mean acceleration. The known answers are SUMO's rules and the driver's documented bounds."""

from __future__ import annotations

import json

import numpy as np
import pytest

import behaviour_nets as b
from cosim_helpers import run_scenario, trajectory
from vdm_traffic.driver.driver import DriverConfig
from vdm_traffic.driver.lane_choice import LC_SPEED_MARGIN
from vdm_traffic.driver.path_update import CURVE_BRAKE_MAX
from vdm_traffic.driver.planner import CREEP_SPEED
from vdm_traffic.driver.sumo_wish import next_target_speed

pytestmark = pytest.mark.sumo
CFG = DriverConfig()
HALF_WIDTH = 1.85 / 2  # m, the ego's (midsize-sedan)
EGO_LENGTH = 4.7  # m
VTYPE_ACCEL, VTYPE_DECEL = 2.6, 6.0  # m/s^2, behaviour_nets.EGO_VTYPE


def _summary(out):
    return json.loads((out / "summary.json").read_text())


def _first(indices, what):
    """The first of `indices` (an iterator), or a failure saying what never happened."""
    i = next(indices, None)
    assert i is not None, f"never: {what}"
    return i


def _no_collision(out):
    s = _summary(out)
    assert s["egos"]["ego"]["collisions"] == 0 and s["egos"]["ego"]["teleports"] == 0
    assert not [e for e in s["events"] if e["event"] in ("collision", "teleport")], s["events"]


# -- 1. a lane change SUMO reports blocked while the ego is still on its lane goes back -------------
@pytest.mark.parametrize("fast_pos", [
    80.0,  # blocked 0.5 s into the change, 0.09 m across
    65.0,  # 1.1 s, 0.58 m (the body's edge 1.48 m from the lane centre: still in a_0)
])
def test_a_blocked_lane_change_goes_back_and_is_made_later(tmp_path, fast_pos):
    out = tmp_path / "out"
    seen = b.probe(b.blocked_change(tmp_path, fast_pos), out, 25.0, ("fast",))
    steps = seen["steps"]
    t = np.array([s[0] for s in steps])
    lane = [s[1] for s in steps]
    pos = np.array([s[2] for s in steps])
    blocked = np.array([s[4] for s in steps])
    changing = np.array([s[6] for s in steps], bool)
    target = [s[7] for s in steps]
    # the change SUMO wants (strategic: a_0 does not lead to b) begins at once, towards a_1
    start = _first((i for i in range(len(t)) if changing[i] and target[i] == "a_1" and lane[i] == "a_0"),
                   "a change from a_0 to a_1 began")
    assert t[start] < 1.0
    # SUMO then reports it blocked (the fast car within its secure gap) with the ego still on a_0 ...
    first_blocked = _first((i for i in range(start, len(t)) if blocked[i] & 1), "SUMO reported the change blocked")
    assert lane[first_blocked] == "a_0"
    # ... and in that very plan the change goes back: the reference follows a_0 again
    assert changing[first_blocked] and target[first_blocked] == "a_0"
    assert all(target[i] == "a_1" for i in range(start, first_blocked))  # not before
    back = _first((i for i in range(first_blocked, len(t)) if not changing[i]), "the return completed")
    assert lane[back] == "a_0"

    fast = {round(f[0], 1): f for f in seen["others"]["fast"]}
    passed = t[_first((i for i in range(len(t)) if fast[round(t[i], 1)][2] - b.FAST_LENGTH > pos[i]),
                      "the fast car passed the ego")]
    c = trajectory(out, "ego")
    rows = {round(x, 1): k for k, x in enumerate(c["t"])}
    for i in range(first_blocked, len(t)):
        if t[i] >= passed:
            break
        # SUMO never had the ego in the blocked lane in front of the fast car
        assert lane[i] == "a_0", (t[i], lane[i])
        f_front = fast[round(t[i], 1)][2]
        alongside = f_front > pos[i] - EGO_LENGTH and f_front - b.FAST_LENGTH < pos[i]
        if alongside:  # the body stays within a_0 (its half width from the front bumper's offset)
            k = rows[round(t[i], 1)]
            assert c["lane"][k] == "a_0" and c["lateral_offset"][k] + HALF_WIDTH <= b.LANE_WIDTH / 2 + 0.05
    _no_collision(out)
    # the change is made later, behind the fast car (SUMO asks again once it is no longer blocked)
    later = [i for i in range(len(t)) if t[i] > passed and lane[i] == "a_1"]
    assert later, "the ego never changed to a_1 after the fast car had passed"
    assert "b_0" in lane[later[0]:]


def test_a_change_blocked_only_by_the_follower_once_the_body_is_across_is_completed(tmp_path):
    """Blocked 1.5 s into the change, 1.15 m across (the body 0.45 m into a_1; past path_update.LC_COMMITTED):
    SUMO's block is the fast car behind (its secure gap for an instantaneous change), and the change is
    made, not called off half-way (before: the return overshot to 1.98 m, and on the busy motorway of
    highway_merge such returns ended at the merge lane's end, standing). The fast car brakes for the ego
    within its vType's decel (4.5 m/s^2), no emergency braking, no collision, the gap never below 20 m."""
    from vdm_traffic.driver.path_update import LC_COMMITTED
    out = tmp_path / "out"
    seen = b.probe(b.blocked_change(tmp_path, 60.0), out, 25.0, ("fast",))
    steps = seen["steps"]
    lane = [s[1] for s in steps]
    blocked = np.array([s[4] for s in steps])
    first_blocked = _first((i for i in range(len(steps)) if blocked[i] & 1), "SUMO reported the change blocked")
    assert blocked[first_blocked] & 4  # by the follower alone (adapter.blocked_bits)
    on_target = _first((i for i in range(len(steps)) if lane[i] == "a_1"), "the ego reached a_1")
    assert "a_0" not in lane[on_target:]  # and stayed there (then b_0)
    assert LC_COMMITTED == pytest.approx(0.35)
    fast = [f for f in seen["others"]["fast"] if f[1] == "a_1"]
    t_f, p_f = np.array([f[0] for f in fast]), np.array([f[2] for f in fast])
    v_f = np.diff(p_f) / np.diff(t_f)
    assert np.min(np.diff(v_f) / np.diff(t_f[1:])) >= -4.5 - 0.05
    t_e = np.array([s[0] for i, s in enumerate(steps) if lane[i] == "a_1"])
    p_e = np.array([s[2] for i, s in enumerate(steps) if lane[i] == "a_1"])
    both = (t_f >= t_e[0]) & (t_f <= t_e[-1])
    assert np.min(np.interp(t_f[both], t_e, p_e) - EGO_LENGTH - p_f[both]) >= 20.0
    c = trajectory(out, "ego")
    assert np.max(np.abs(c["ay"])) <= 1.5  # no swerve back
    _no_collision(out)
    s = json.loads((out / "summary.json").read_text())
    assert s["egos"]["ego"]["emergency_brakings_near_ego"] == 0


@pytest.mark.parametrize("seed", [1, 3])
def test_merging_onto_a_busy_motorway_neither_stalls_nor_turns_back(tmp_path, seed):
    """highway_merge with other SUMO seeds than its own (42): the merge lane's change was called off
    half-way when SUMO found the target lane's follower too close (seed 3), or went back and forth at
    the merge lane's end, standing, for 200 s (seed 1: the ego never arrived). Now it merges like SUMO's
    own ego: travel time within 3 % of it, no lane-change reversal, no hard braking of its own."""
    from cosim_helpers import SHIPPED
    hm = SHIPPED / "highway_merge" / "scenario.toml"
    times = {}
    for mode in ("dynamic", "kinematic"):
        s = run_scenario(hm, tmp_path / mode, "--seed", str(seed), "--mode", mode)
        ego = s["egos"]["ego"]
        assert ego["end_reason"] == "arrived" and ego["collisions"] == 0, ego
        times[mode] = ego["travel_time_s"]
    assert times["dynamic"] <= 1.03 * times["kinematic"]
    c = trajectory(tmp_path / "dynamic", "ego")
    merging = np.array([str(x).startswith("hw_merge") for x in c["lane"]])
    assert np.min(c["vx"][merging]) > 15.0  # never slowed towards the merge lane's end
    assert np.min(c["ax"]) >= -3.0
    assert np.max(np.abs(c["ay"])) <= 2.5  # no swerve back


def test_a_change_the_route_needs_through_a_bend_keeps_curve_and_change_within_the_curve_limit(tmp_path):
    """A two-lane R 40 m, 150 degree bend whose right lane ends (the route needs the left one), the ego
    inserted on the right lane inside the bend at 12 m/s: the change runs through the bend. Its speed is
    held to v^2 (kappa + d'') <= curve_lateral_accel (lane_choice.lane_change_speed): |a_y| during the
    change 4.38 m/s^2 (within the 0.5 of realised over planned); with the change's own cap alone 5.57."""
    from geometry_nets import _shape, arc_points
    from sumo_nets import _netconvert
    pts = arc_points(40.0, 150.0, 2.0, lead=300.0)[:-1]  # to the arc's end
    (x0, y0), (x1, y1) = pts[0], pts[-1]
    _netconvert(tmp_path, f"""\
        <node id="n0" x="{x0}" y="{y0}"/>
        <node id="n1" x="{x1:.3f}" y="{y1:.3f}" type="priority"/>
        <node id="n2" x="{x1:.3f}" y="{y1 + 400.0:.3f}"/>
        """, f"""\
        <edge id="a" from="n0" to="n1" numLanes="2" speed="13.89" shape="{_shape(pts)}"/>
        <edge id="b" from="n1" to="n2" numLanes="1" speed="13.89"/>
        """, """\
        <connection from="a" to="b" fromLane="1" toLane="0"/>
        """)
    toml = b._scenario(tmp_path, f"""\
        {b.EGO_VTYPE.format(sigma=0)}
        <vehicle id="ego" type="ego_type" depart="0" departLane="0" departPos="320" departSpeed="12">
            <route edges="a b"/></vehicle>
        """, 40.0, b.EGO)
    s = run_scenario(toml, tmp_path / "out")
    assert s["egos"]["ego"]["end_reason"] == "arrived"
    c = trajectory(tmp_path / "out", "ego")
    changing = c["lane_change"].astype(bool)
    assert changing.sum() > 20
    assert np.max(np.abs(c["ay"][changing])) <= CFG.curve_lateral_accel + 0.5
    _no_collision(tmp_path / "out")


# -- 2. held at its lane's end for a change: the car creeps into it at CREEP_SPEED -------------------
def test_a_car_held_at_its_lane_end_creeps_into_the_change(tmp_path):
    toml, end = b.lane_end_wait(tmp_path)
    out = tmp_path / "out"
    steps = b.probe(toml, out, 40.0)["steps"]
    t = np.array([s[0] for s in steps])
    lane = [s[1] for s in steps]
    pos = np.array([s[2] for s in steps])
    vx = np.array([s[3] for s in steps])
    changing = np.array([s[6] for s in steps], bool)
    # SUMO holds the ego at the end of a_0 (the long vehicle alongside blocks the change)
    held = np.array([ln == "a_0" for ln in lane]) & (vx < 0.05) & (pos > end - 3.0) & ~changing
    assert held.sum() * 0.1 >= 5.0
    t_held = t[held][-1]
    # the change begins at standstill once the long vehicle has gone ...
    start = _first((i for i in range(len(t)) if t[i] > t_held and changing[i]), "a change began after the wait")
    assert vx[start] < 0.5 and lane[start] == "a_0"
    # ... and the car rolls into it at about CREEP_SPEED until SUMO has it on the target's lanes
    on = _first((i for i in range(start, len(t)) if lane[i] and lane[i] != "a_0"), "SUMO had the ego off a_0")
    assert lane[on] in (":n1_0_0", "b_0")
    creep = vx[start:on]
    assert creep.max() <= CREEP_SPEED * 1.15, creep.max()  # measured 1.66 m/s (the speed loop's overshoot)
    assert creep.max() >= CREEP_SPEED * 0.9
    # the change is 8 m at standstill (lane_change_min_length), SUMO maps the car over at mid-change:
    # 4 m at 1.5 m/s plus the ramp to it, ~3 s (measured 2.6 s)
    assert t[on] - t[start] <= 5.0
    assert "b_0" in lane[on:]
    _no_collision(out)
    # the 8 m change is driven no faster than its profile allows (LC_SPEED_MARGIN x the speed that
    # gives lane_change_lateral_accel at its peak curvature) as SUMO accelerates the car out of the
    # queue: without that cap it reached 6.1 m/s inside the change, |a_y| 8.6 m/s^2 (measured 2.5 with it)
    c = trajectory(out, "ego")
    k0 = int(np.argmin(np.abs(c["t"] - t[start])))
    k1 = k0 + int(np.argmax(~c["lane_change"][k0:].astype(bool)))
    assert k1 > k0 and c["lane_change"][k0:k1].all()
    assert np.abs(c["ay"][k0:k1]).max() <= LC_SPEED_MARGIN ** 2 * CFG.lane_change_lateral_accel + 0.5


# -- 3. a corner seen too late is braked for harder than CURVE_BRAKE_MAX x curve_decel ---------------
def _corner_run(tmp_path, lead, speed):
    out = tmp_path / "out"
    summary = run_scenario(b.corner(tmp_path, lead, speed), out)
    assert summary["egos"]["ego"]["end_reason"] == "arrived"
    _no_collision(out)
    return trajectory(out, "ego")


@pytest.mark.parametrize("lead, speed", [(10.0, 16.0), (15.0, 16.0), (25.0, 18.0)])
def test_a_corner_seen_late_is_braked_for_up_to_the_vtypes_decel(tmp_path, lead, speed):
    """Inserted at the limit `lead` m before an R 20 m corner (~9 m/s allowed): the comfortable
    1.4 x curve_decel (3.5 m/s^2) would enter it too fast."""
    c = _corner_run(tmp_path, lead, speed)
    firm = CURVE_BRAKE_MAX * CFG.curve_decel
    assert c["ax"].min() < -(firm + 1.0)  # beyond the firm braking
    # the speed's rate: at most the vType's decel but for the row its hard braking ends (6.14 m/s^2 at
    # 15 m, 6.0 otherwise; the body-frame ax there 6.19)
    assert (np.diff(c["vx"]) / 0.1).min() >= -VTYPE_DECEL * 1.03
    assert np.abs(c["ay"]).max() <= CFG.curve_lateral_accel + 0.5


def test_a_corner_seen_in_time_is_braked_for_comfortably(tmp_path):
    c = _corner_run(tmp_path, 200.0, 16.0)
    assert c["curve_limited"].any() and c["vx"].min() < 10.0  # it slowed for the corner
    assert c["ax"].min() >= -CURVE_BRAKE_MAX * CFG.curve_decel
    assert np.abs(c["ay"]).max() <= CFG.curve_lateral_accel + 0.5


# -- 4. Krauss' dawdling: SUMO accelerating at (1 - sigma/2) accel on average is followed as such -----
def _crossing(t, v, level):
    """The time v first reaches `level`, interpolated between rows."""
    i = int(np.argmax(v >= level))
    assert v[i] >= level and i > 0
    return t[i - 1] + (level - v[i - 1]) / (v[i] - v[i - 1]) * (t[i] - t[i - 1])


@pytest.mark.parametrize("sigma", [
    0.0, 0.5, 0.9,  # (before SUMO's rate was followed as a rate: 2.77, 1.71, 0.99 m/s^2)
])
def test_dawdled_acceleration_is_followed_at_sumos_mean_rate(tmp_path, sigma):
    """Free road from standstill to the limit (20 m/s). Krauss dawdles by sigma accel dt times a
    uniform [0, 1) draw per step (for speeds above accel x 1 s), so SUMO's own mean is (1 - sigma/2) accel;
    measured from 5 m/s to 90 % of the limit (below accel x 1 s SUMO dawdles less; at the limit it hovers)."""
    out = tmp_path / "out"
    run_scenario(b.free_road(tmp_path, sigma), out)
    c = trajectory(out, "ego")
    mean = (18.0 - 5.0) / (_crossing(c["t"], c["vx"], 18.0) - _crossing(c["t"], c["vx"], 5.0))
    assert mean == pytest.approx((1.0 - sigma / 2.0) * VTYPE_ACCEL, rel=0.10)
    assert c["vx"].max() <= 20.0 * 1.03  # and no sprint past the limit


def test_next_target_speed_reads_sumos_bounds_with_dawdling():
    """sigma 0.5, accel 2.6: the wish's upper bound as dawdling reaches it is (1 - 0.5) 2.6 = 1.3 m/s^2,
    its mean (1 - 0.25) 2.6 = 1.95 m/s^2; decel 4.5; dt 0.1; SUMO's wish was computed from 10 m/s,
    the ego is at 10.05 m/s now."""
    acc, mean, dec, dt, v_then, v_now = 1.3, 1.95, 4.5, 0.1, 10.0, 10.05
    for wish in (10.26, 10.20, 10.13):  # undawdled, partly dawdled, fully dawdled: SUMO accelerating
        assert next_target_speed(wish, v_then, v_now, acc, dec, dt, mean) == pytest.approx(v_now + 0.195)
        assert next_target_speed(wish, v_then, v_now, acc, dec, dt) == pytest.approx(v_now + wish - v_then)
    for wish in (10.12, 10.0, 9.6):  # inside the band: an absolute target (a limit, a safe speed)
        assert next_target_speed(wish, v_then, v_now, acc, dec, dt, mean) == wish
    # at the braking bound (10 - 0.45): the rate from the present speed, never below standstill
    assert next_target_speed(9.55, v_then, v_now, acc, dec, dt, mean) == pytest.approx(v_now - 0.45)
    assert next_target_speed(0.0, 0.3, 0.2, acc, dec, dt, mean) == 0.0
