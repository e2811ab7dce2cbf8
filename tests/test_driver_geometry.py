"""The dynamic ego on drawn geometry (tests/geometry_nets.py): corners of the drawing are not
curves of the road, the curve of the road is driven at its speed, the body stays in its lane."""

from __future__ import annotations

import math

import numpy as np
import pytest

import geometry_nets as g
from vdm_traffic.driver.driver import DriverConfig
from cosim_helpers import run_scenario, trajectory

pytestmark = pytest.mark.sumo
HALF_FREE = (g.LANE_WIDTH - 1.85) / 2  # m the front-bumper centre may deviate with the body inside the lane


def _drive(folder, toml):
    summary = run_scenario(toml, folder / "out")
    ego = summary["egos"]["ego"]
    assert ego["end_reason"] == "arrived", ego
    assert ego["collisions"] == 0 and ego["teleports"] == 0
    return ego, trajectory(folder / "out", "ego")


def _comfort(c, ay_p99=4.0):
    assert np.percentile(np.abs(c["ay"]), 99) <= ay_p99
    # nothing but the driver's own braking for curves on an empty road: curve_decel 2.5 plus the drag
    # (the profile's ramp is asked for as a rate, not a step: before, the onset overshot to -3.7)
    assert np.min(c["ax"]) >= -3.0
    assert np.all(np.abs(c["lateral_offset"][~c["in_junction"].astype(bool)]) <= HALF_FREE + 0.05)


@pytest.mark.parametrize("degrees, v_min", [(3.0, 33.0), (5.0, 33.0), (11.0, 20.0), (17.0, 14.0)])
def test_polyline_kink_is_cut_within_the_lane(tmp_path, degrees, v_min):
    ego, c = _drive(tmp_path, g.kink(tmp_path, degrees))
    assert np.min(c["vx"][c["t"] > 5.0]) >= v_min  # (departure at 33.33 m/s)
    _comfort(c)


def test_one_curve_drawn_coarse_or_fine_is_driven_alike(tmp_path):
    radius = 150.0
    res = {}
    for spacing in (2.0, 25.0):
        folder = tmp_path / f"s{spacing:g}"
        ego, c = _drive(folder, g.curve(folder, spacing, radius))
        # the arc's middle half (it starts 300 m along the edge; netconvert moves the network's origin)
        arc = radius * math.pi / 2
        on_arc = (c["lane_pos"] > 300.0 + 0.25 * arc) & (c["lane_pos"] < 300.0 + 0.75 * arc)
        assert on_arc.sum() > 20
        kappa = c["yaw_rate"][on_arc] / c["vx"][on_arc]
        steer = c["steer"][on_arc]
        res[spacing] = (float(np.mean(c["vx"][on_arc])), float(np.mean(kappa)), float(np.std(steer) / np.mean(steer)))
        _comfort(c)
    (v2, k2, s2), (v25, k25, s25) = res[2.0], res[25.0]
    assert v25 == pytest.approx(v2, rel=0.05)
    for k in (k2, k25):
        assert k == pytest.approx(1.0 / radius, rel=0.15)
    assert s2 <= 0.15 and s25 <= 0.15


def test_s_curve_and_hairpin(tmp_path):
    for name, make, ay_p99 in (("s", g.s_curve, 4.0), ("hairpin", g.hairpin, 4.3)):
        folder = tmp_path / name
        ego, c = _drive(folder, make(folder))
        _comfort(c, ay_p99)  # the hairpin (R 15 m): realised a_y a little above the planned 4 m/s^2
        assert ego["lateral_offset_max_m"] <= 0.8


def test_city_right_turn(tmp_path):
    ego, c = _drive(tmp_path, g.city_right_turn(tmp_path))
    assert np.percentile(np.abs(c["ay"]), 99) <= 4.0
    assert np.min(c["ax"]) >= -4.5
    assert ego["lateral_offset_max_m"] <= 0.8


def test_driving_quality_tool_prints_a_row_per_scenario():
    from cosim_helpers import ROOT
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "driving_quality.py"), "--only", "roundabout",
                           "--no-shared"], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr
    rows = [line for line in proc.stdout.splitlines() if line.startswith("roundabout | ego |")]
    assert len(rows) == 1
    cells = rows[0].split(" | ")
    assert float(cells[2]) == pytest.approx(1.0, abs=0.1)  # travel time dynamic / kinematic
    assert cells[-1] == "arrived/arrived"
    # then the bounds of issue 8 over the runs (tests/test_driving_quality_tool.py: the counts)
    assert any(line.startswith("pedal/min_dyn (<= 10): mean ") for line in proc.stdout.splitlines())
    # --seeds: once per SUMO seed (the figures move with the traffic's draws)
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "driving_quality.py"), "--only", "roundabout",
                           "--no-shared", "--seeds", "3", "4"], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert [line.split(" | ")[0] for line in proc.stdout.splitlines() if line.startswith("roundabout")] == [
        "roundabout-seed3", "roundabout-seed4"]


def test_a_hairpin_tighter_than_full_lock_is_driven_at_the_full_lock_turns_speed(tmp_path, sedan_mp):
    """A lane drawn at R 2.5 m (netconvert's junction turns: R 1-4 m) is tighter than the car turns at
    full lock (R = L / tan(delta_max) = 3.95 m): the profile plans for the car's turn, v = sqrt(a_y L /
    tan(delta_max)), not for the drawing (sqrt(4 * 2.5) = 3.2 m/s and less on the CoG's tighter
    circle), and the car at lock accelerates out of it no harder than a_y allows."""
    from vdm_traffic.driver.speed_profile import full_lock_curvature
    ego, c = _drive(tmp_path, g.hairpin(tmp_path, radius=2.5, spacing=0.5))
    v_lock = math.sqrt(DriverConfig().curve_lateral_accel / full_lock_curvature(sedan_mp.wheelbase, sedan_mp.max_steer))
    lock = np.abs(c["steer"]) >= 0.999
    assert lock.sum() >= 10  # the turn is driven at full lock
    assert np.min(c["vx"][c["t"] > 5.0]) == pytest.approx(v_lock, rel=0.1)
    assert np.max(np.abs(c["ay"][lock])) <= 4.3  # at lock: planned 4.0, the sideslip's share while accelerating
    assert np.percentile(np.abs(c["ay"]), 99) <= 4.0
