"""Following a leader without SUMO's one step of delay (planner.follow_target): the logic, that
SUMO's followSpeed asked for the present state is the wish SUMO computes in the next step (the
premise), and stop-and-go behind a leader end to end on real libsumo."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cosim_helpers import trajectory
from sumo_nets import _scenario, stop_and_go_leader, straight_road
from test_cosim_comfort import switches
from vdm_traffic import Simulation
from vdm_traffic.driver.sumo_wish import follow_target, land_on, wish_bound

DT, ACC, DEC = 0.1, 2.6, 4.5


def test_a_leader_that_bound_the_wish_is_asked_for_now():
    # SUMO's wish 9.8 was the follow speed then: the follow speed now (9.6) is the target
    assert follow_target(9.8, 10.0, 9.9, 9.8, 9.6, ACC, DEC, DT) == (9.6, False)
    # the wish far below the follow speed then: another limit bound it (a light, a junction)
    assert follow_target(9.5, 10.0, 9.9, 9.8, 9.6, ACC, DEC, DT) is None
    # no leader then or now
    assert follow_target(9.8, 10.0, 9.9, math.nan, 9.6, ACC, DEC, DT) is None
    assert follow_target(9.8, 10.0, 9.9, 9.8, math.nan, ACC, DEC, DT) is None


def test_dawdling_below_the_follow_speed_still_counts_as_the_leader():
    sigma = 0.5
    acc, mean = (1.0 - sigma) * ACC, (1.0 - 0.5 * sigma) * ACC  # as agents.DynamicEgo.start sets them
    dawdled = 9.8 - 0.9 * sigma * ACC * DT  # Krauss lowers the wish by up to sigma accel dt
    assert follow_target(dawdled, 10.0, 9.9, 9.8, 9.6, acc, DEC, DT, mean) == (9.6, False)
    assert follow_target(9.8 - 1.1 * sigma * ACC * DT, 10.0, 9.9, 9.8, 9.6, acc, DEC, DT, mean) is None


def test_at_the_bounds_the_follow_speed_is_a_rate():
    # accelerating as hard as SUMO allows: at the dawdled mean rate from the present speed
    acc, mean = 0.8 * ACC, 0.9 * ACC  # sigma 0.2
    v, ok = follow_target(10.25, 10.0, 9.9, 10.26, 9.9 + ACC * DT, acc, DEC, DT, mean)
    assert ok and v == pytest.approx(9.9 + 0.9 * ACC * DT)
    # ... but never beyond the follow speed now: at the bound with the safe speed a little above the
    # bound as the wish reaches it (0.8 ACC dt), below the mean rate (0.9 ACC dt): the safe speed
    v, ok = follow_target(10.25, 10.0, 9.9, 10.26, 9.9 + 0.85 * ACC * DT, acc, DEC, DT, mean)
    assert ok and v == pytest.approx(9.9 + 0.85 * ACC * DT)
    # braking at least at the vType's decel: the follow speed now, never below zero
    assert follow_target(9.55, 10.0, 9.9, 9.3, 9.3, ACC, DEC, DT) == (9.3, True)
    assert follow_target(0.0, 0.3, 0.2, -0.5, -0.4, ACC, DEC, DT) == (0.0, True)


@pytest.mark.sumo
def test_follow_speed_now_is_the_wish_sumo_computes_next_step(tmp_path):
    """The premise of follow_target: with no dawdling, SUMO's wish read after step k+1 equals the
    follow speed asked after step k wherever the leader binds, and never exceeds it."""
    scenario = stop_and_go_leader(tmp_path / "net")
    asked, wish = [], []
    with Simulation(scenario) as sim:
        while sim.step():
            agent = sim.plugin.agents.get("ego")
            if agent is None or agent.status.phase != "active" or agent.reading is None:
                continue
            wish.append(agent.reading.v_desired)
            asked.append(agent.follow_then)  # computed in this step's plan, at the state of this step
    asked, wish = np.array(asked[:-1]), np.array(wish[1:])
    both = np.isfinite(asked)
    assert both.sum() > 300  # the ego follows the leader for most of the run
    assert np.all(wish[both] <= asked[both] + 1e-6)
    equal = np.abs(wish[both] - asked[both]) < 1e-6
    assert equal.mean() > 0.5  # the leader binds for most of the run: there it is exactly the next wish


@pytest.mark.sumo
def test_stop_and_go_behind_a_leader_is_comfortable_and_safe(tmp_path):
    scenario = stop_and_go_leader(tmp_path / "net")
    out = tmp_path / "out"
    with Simulation(scenario, out_dir=out) as sim:
        sim.run()
    summary = sim.result.summary
    ego = summary["egos"]["ego"]
    assert ego["collisions"] == 0 and ego["teleports"] == 0
    c = trajectory(out, "ego")
    minutes = (c["t"][-1] - c["t"][0]) / 60.0
    stopped = np.count_nonzero(c["vx"] < 0.1) * DT
    assert stopped >= 2.0  # the leader's stops made the ego stop too (stop-and-go, not a free run)
    # following SUMO's one-step-old wish: 25.8 switches per minute and jerk rms 7.1 m/s^3 here; now 4.1
    # and 5.4 (three stops from 16.7 m/s at 4.5 m/s^2 in a minute: harsher than the shipped scenarios)
    assert switches(c["throttle"], c["brake"]) / minutes <= 10.0
    jerk = np.diff(c["ax"]) / DT
    assert float(np.sqrt(np.mean(jerk * jerk))) <= 6.0
    assert np.nanmin(c["gap"]) > 0.0  # never inside SUMO's minGap of the leader
    # standing close behind the standing leader, the car waits (no throttle for SUMO's 0.1 m/s nudges)
    waiting = (c["vx"] <= 0.1) & (c["gap"] < 1.0) & (c["leader_speed"] < 0.5)
    assert waiting.sum() >= 20
    assert np.all(c["throttle"][waiting] == 0.0)


def test_an_acceleration_lands_on_the_speed_limit_without_overshoot():
    """Accelerating at 2.5 m/s^2 towards 15 m/s with the acceleration falling at most at 10 m/s^3:
    the landing target keeps the overshoot below 0.02 m/s (a^2 / (2 j) = 0.31 m/s without it)."""
    jerk, dt, top = 10.0, 0.01, 15.0
    for landing in (False, True):
        v, a = 10.0, 2.5
        peak = v
        for _ in range(1000):
            target = v + 2.5 * dt if v + 2.5 * dt < top else top  # SUMO's wish: its bound up to the limit
            if landing:
                target = land_on(target, top, v, a, 0.0, jerk, dt)
            wanted = (target - v) / dt
            a = min(max(wanted, a - jerk * dt), a + jerk * dt)  # the jerk limit
            v += a * dt
            peak = max(peak, v)
        overshoot = peak - top
        if landing:
            assert overshoot < 0.02
        else:
            assert overshoot == pytest.approx(2.5 ** 2 / (2 * jerk), rel=0.15)
    assert land_on(12.0, 15.0, 12.0, 2.5, 0.25, jerk, 0.1) == 12.0  # not accelerating: untouched
    assert land_on(15.3, 15.0, 15.2, 1.0, 0.25, jerk, 0.1) == 15.3  # above the limit: untouched


@pytest.mark.parametrize("accel, top", [(1.95, 15.0), (2.34, 15.0), (2.6, 14.9)])
def test_a_rate_lands_on_the_limit_through_its_half_step_without_ringing(accel, top):
    """SUMO accelerating at its bound is followed as a rate: the demand (target - v) / dt, not
    low-passed, jerk-limited at 10 m/s^3, dt 0.1 s. Landing through dt / 2 (the steps' own lag):
    no overshoot, no dip below zero, the acceleration falls without rising again (by more than half a
    jerk step: 0.31 m/s^2 tops up once from 14.9); through the demand low-pass's 0.25 s (before) it rang
    between the bound biting and letting go (1.84, 1.87, 0.87, 1.87, 0.87 m/s^2)."""
    jerk, dt = 10.0, 0.1

    def run(lag):
        v, a_ff, a, accels, peak = 12.0, accel, accel, [], 12.0
        for _ in range(60):
            target = land_on(min(v + accel * dt, top), top, v, a_ff, lag, jerk, dt)
            a_ff = (target - v) / dt  # a rate: the demand as asked
            a = min(max(a_ff, a - jerk * dt), a + jerk * dt)
            v += a * dt
            accels, peak = accels + [a], max(peak, v)
        da = np.diff(accels)
        return peak - top, min(accels), int(np.sum((da[1:] > 0.5) & (da[:-1] < -1e-9)))  # rises by half a jerk step

    overshoot, lowest, rises = run(0.5 * dt)
    assert overshoot < 0.005 and lowest > -0.05 and rises == 0
    assert run(0.25)[2] >= 1  # the old lag: the acceleration fell and rose again by a jerk step


def test_wish_bound_classifies_krauss_band():
    # from 10 m/s with accel 2.6, decel 4.5, dt 0.1 the band is [9.55, 10.26]
    assert wish_bound(10.26, 10.0, ACC, DEC, DT) == 1
    assert wish_bound(10.1, 10.0, ACC, DEC, DT) == 0
    assert wish_bound(9.55, 10.0, ACC, DEC, DT) == -1
    assert wish_bound(8.0, 10.0, ACC, DEC, DT) == -1  # below it: SUMO braking harder (emergency)


@pytest.mark.sumo
@pytest.mark.parametrize("sigma", ["0", "0.5"])
def test_accelerating_onto_the_limit_on_real_sumo_does_not_ring(tmp_path, sigma):
    """From standstill up to a 15 m/s limit, SUMO at its acceleration bound (a rate): the
    acceleration falls onto the limit without rising again by a jerk step and without the brake
    (a rate landing through the demand low-pass's 0.25 s went 1.57, 1.58, 0.38, 1.58, 0.58 m/s^2 with
    sigma 0 and 1.81, 0.81, 1.81, 0.81 with sigma 0.5)."""
    straight_road(tmp_path, 800, 15.0)
    toml = _scenario(tmp_path, f"""\
        <vType id="ego_type" length="4.70" width="1.85" accel="2.6" decel="4.5" sigma="{sigma}" speedDev="0"/>
        <vehicle id="ego" type="ego_type" depart="0" departSpeed="0"><route edges="ab"/></vehicle>
        """, 30.0)
    Simulation(toml, tmp_path / "out").run()
    c = trajectory(tmp_path / "out", "ego")
    landing = c["vx"] > 12.5
    ax = c["ax"][landing][:30]
    da = np.diff(ax)
    assert not np.any((da[1:] > 0.5) & (da[:-1] < -0.3)), np.round(ax, 2)  # measured: none (two before)
    assert c["vx"].max() < 15.0 + 0.1  # measured 15.06 / 15.02
    assert np.all(c["brake"][landing] <= 0.02)


@pytest.mark.sumo
def test_accelerating_into_a_lower_limit_after_a_junction_lands_on_it(tmp_path):
    """Edge `ab` (22 m/s, 40 m: from 3 m/s SUMO's car reaches 13.89 m/s at its end), then `bc` (13.89 m/s):
    the ego accelerates at SUMO's bound along `ab` and lands on the lower limit of the lane it reaches
    within LAND_AHEAD, not on the one it is on (Monaco: 22.8 m/s on a junction lane, 15.2 after it; the
    car overshot to 15.4 and braked at 3 m/s^2)."""
    from sumo_nets import _netconvert
    from vdm_traffic.driver.sumo_wish import LAND_AHEAD, allowed_speed
    _netconvert(tmp_path, """\
        <node id="a" x="0" y="0"/>
        <node id="b" x="40" y="0"/>
        <node id="c" x="600" y="0"/>
        """, """\
        <edge id="ab" from="a" to="b" numLanes="1" speed="22.0"/>
        <edge id="bc" from="b" to="c" numLanes="1" speed="13.89"/>
        """)
    toml = _scenario(tmp_path, """\
        <vType id="ego_type" length="4.70" width="1.85" accel="2.6" decel="4.5" sigma="0" speedDev="0"/>
        <vehicle id="ego" type="ego_type" depart="0" departSpeed="3"><route edges="ab bc"/></vehicle>
        """, 40.0)
    Simulation(toml, tmp_path / "out").run()
    c = trajectory(tmp_path / "out", "ego")
    on_bc = np.array([str(x) == "bc_0" for x in c["lane"]])
    assert on_bc.any() and c["vx"][~on_bc].max() > 13.0  # it was still accelerating when it got there
    assert c["vx"][on_bc].max() < 13.89 + 0.1
    assert np.all(c["brake"][c["t"] > 1.0] <= 0.02)
    assert LAND_AHEAD == 2.0
    cache: dict[str, float] = {}

    class Net:
        def lane_max_speed(self, lane):
            return {"ab_0": 22.0, "bc_0": 13.89}[lane]
    assert allowed_speed(cache, Net(), "ab_0", 1.1, 30.0) == pytest.approx(24.2)
    assert allowed_speed(cache, Net(), "ab_0", 1.1, 20.0) == pytest.approx(24.2)  # cached per lane (static)
    assert allowed_speed({}, Net(), "ab_0", 1.1, 20.0) == 20.0  # at most the vType's maxSpeed
    assert allowed_speed(cache, Net(), "", 1.1, 30.0) == math.inf  # off the network


@pytest.mark.sumo
def test_a_leader_on_the_path_is_kept_where_sumo_maps_the_car_off_it(tmp_path):
    """A one-lane road widens into two at a junction; the route goes on from the left lane, where a car
    is parked 12 m past the junction. Both internal lanes start where the car is and SUMO maps it onto
    the first (to the right lane) for ~0.5 s: no leader there, and its wish stopped braking (the car
    accelerated at 1.9 m/s^2 towards the parked car, then braked at 6.5; Ingolstadt, seed 1: into it).
    The driver keeps the leader it followed on its path, at its gap dead-reckoned."""
    from sumo_nets import _netconvert
    _netconvert(tmp_path, """\
        <node id="n0" x="0" y="0"/>
        <node id="n1" x="200" y="0"/>
        <node id="n2" x="400" y="0"/>
        <node id="n3" x="600" y="0"/>
        """, """\
        <edge id="a" from="n0" to="n1" numLanes="1" speed="13.89"/>
        <edge id="b" from="n1" to="n2" numLanes="2" speed="13.89"/>
        <edge id="c" from="n2" to="n3" numLanes="1" speed="13.89"/>
        """, """\
        <connection from="a" to="b" fromLane="0" toLane="0"/>
        <connection from="a" to="b" fromLane="0" toLane="1"/>
        <connection from="b" to="c" fromLane="1" toLane="0"/>
        """)
    scenario = _scenario(tmp_path, """\
        <vType id="car" sigma="0" speedDev="0"/>
        <vehicle id="parked" type="car" depart="0" departLane="1" departPos="12" departSpeed="0">
            <route edges="b c"/><stop lane="b_1" endPos="13" duration="60"/></vehicle>
        <vehicle id="ego" type="car" depart="1" departSpeed="13"><route edges="a b c"/></vehicle>
        """, 25.0)
    out = tmp_path / "out"
    with Simulation(scenario, out) as sim:
        while sim.step():
            pass
    c = trajectory(out, "ego")
    off_path = np.array([lane == ":n1_0_0" for lane in c["lane"]])
    assert off_path.sum() >= 3  # SUMO had the car on the internal lane to b_0 (premise)
    assert not any(c["leader"][off_path])  # ... and no leader for it there
    assert np.all(c["ax"][off_path] < 0.0)  # the car kept braking for the parked one (was +1.9 m/s^2)
    assert c["ax"].min() > -4.5 - 0.5  # at most SUMO's decel (was -6.5)
    assert c["vx"][-1] == pytest.approx(0.0, abs=0.01) and c["lane"][-1] == "b_1"  # stopped behind it
    s = json.loads((out / "summary.json").read_text())
    assert s["egos"]["ego"]["collisions"] == 0 and not [e for e in s["events"] if e["event"] == "collision"]
