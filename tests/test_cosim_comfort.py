"""End to end on real libsumo: longitudinal comfort of the dynamic ego (issue 8's targets:
<= 10 throttle/brake switches per minute, longitudinal jerk RMS <= 5 m/s^3), short run."""

from __future__ import annotations

import numpy as np
import pytest

from cosim_helpers import SHIPPED, run_scenario, trajectory

pytestmark = pytest.mark.sumo


def switches(throttle: np.ndarray, brake: np.ndarray, threshold: float = 0.02) -> int:
    """Throttle -> brake and brake -> throttle changes (rows with neither pedal do not reset one)."""
    used = np.where(throttle > threshold, 1, np.where(brake > threshold, -1, 0))
    used = used[used != 0]
    return int(np.count_nonzero(np.diff(used)))


def test_switch_counter_counts_changes_of_pedal_not_coasting():
    th = np.array([0.1, 0.0, 0.1, 0.0, 0.0, 0.5, 0.01])
    br = np.array([0.0, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0])
    assert switches(th, br) == 2  # throttle, coast, throttle, brake (1), coast, throttle (2), ~nothing


def test_highway_merge_pedals_and_jerk_within_comfort_targets(tmp_path):
    summary = run_scenario(SHIPPED / "highway_merge" / "scenario.toml", tmp_path, "--duration", "150")
    ego = summary["egos"]["ego"]
    assert ego["collisions"] == 0 and ego["teleports"] == 0
    assert ego["speed_error_rms_mps"] <= 0.5  # the existing tracking bound still holds
    c = trajectory(tmp_path, "ego")
    dt = summary["step_length"]
    minutes = (c["t"][-1] - c["t"][0]) / 60.0
    assert minutes > 1.0  # the ego drove most of the run (it merges, follows and changes lane)
    assert switches(c["throttle"], c["brake"]) / minutes <= 10.0
    jerk = np.diff(c["ax"]) / dt
    assert float(np.sqrt(np.mean(jerk * jerk))) <= 5.0
    # no brake harder than 6 m/s^2 where SUMO did not ask for more than 4.5 m/s^2
    asked = np.concatenate([[0.0], (c["vx"][:-1] - c["v_desired"][1:]) / dt])
    assert not np.any((c["ax"] < -6.0) & (asked < 4.5))


def test_roundabout_no_throttle_towards_a_braking_leader(tmp_path):
    """The roundabout's entry: the leader brakes at its 4.5 m/s^2 in pulses, SUMO's wish for the ego
    alternates its bounds behind it (brake hard, accelerate for a few tenths, brake again). A driver
    seeing the brake lights keeps off the throttle (planner: Plan.coast). Without that rule: 7 rows
    with throttle right after the leader braked, 11.2 switches per minute."""
    summary = run_scenario(SHIPPED / "roundabout" / "scenario.toml", tmp_path)
    ego = summary["egos"]["ego"]
    assert ego["collisions"] == 0 and ego["end_reason"] == "arrived"
    c = trajectory(tmp_path, "ego")
    minutes = (c["t"][-1] - c["t"][0]) / 60.0
    same = np.r_[False, c["leader"][1:] == c["leader"][:-1]]
    drop = np.r_[0.0, np.diff(c["leader_speed"])]
    braking = same & (drop < -0.25) & (c["gap"] < 15.0) & (c["vx"] > 5.0)  # a close leader braking > 2.5 m/s^2
    assert braking.sum() >= 10  # the situation is there
    after = np.r_[False, braking[:-1]]  # a row's controls are those of the step that ended there
    assert np.count_nonzero(after & (c["throttle"] > 0.0)) <= 1
    assert switches(c["throttle"], c["brake"]) / minutes <= 10.0
