"""End to end on real libsumo: the shipped scenarios, outputs, modes, determinism."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from cosim_helpers import SHIPPED, run_cli, run_scenario, trajectory
from vdm_traffic.recording import TRAJECTORY_COLUMNS
from vdm_traffic.vehicle.params import load_preset
from vdm_traffic.vehicle.state import compile_params

pytestmark = pytest.mark.sumo

SCENARIOS = ["highway_merge", "urban_grid", "hilly_rural", "roundabout"]
NUMERIC = ["x", "y", "z", "yaw", "vx", "vy", "yaw_rate", "ax", "ay", "throttle", "brake", "steer", "delta", "rpm",
           "f_drive", "f_brake", "f_aero", "f_roll", "f_grade", "f_yf", "f_yr", "slope", "grade"]


@pytest.fixture(scope="module")
def dynamic_runs(tmp_path_factory):
    out = {}
    for name in SCENARIOS:
        d = tmp_path_factory.mktemp(name)
        out[name] = (run_scenario(SHIPPED / name / "scenario.toml", d), d)
    return out


@pytest.mark.parametrize("name", SCENARIOS)
def test_dynamic_ego_completes_route_within_bounds(dynamic_runs, name):
    summary, out = dynamic_runs[name]
    ego = summary["egos"]["ego"]
    assert ego["end_reason"] == "arrived"
    # the reference path cuts polyline corners inside the lane corridor ((3.2 - 1.85) / 2 = 0.675 m)
    assert ego["lateral_offset_rms_m"] <= 0.25
    assert ego["lateral_offset_max_m"] <= 0.8
    assert ego["speed_error_rms_mps"] <= 0.5
    assert ego["collisions"] == 0 and ego["teleports"] == 0
    assert not [e for e in summary["events"] if "ego" in (e.get("collider"), e.get("victim"), e.get("vehicle"))]
    cols = trajectory(out, "ego")
    for name_ in NUMERIC:
        assert np.all(np.isfinite(cols[name_])), name_
    assert np.all(cols["vx"] >= 0.0)
    # the route was driven: the last row is on the route's last edge, near its end
    assert ego["distance_m"] > 500.0


def test_outputs_formats(dynamic_runs):
    summary, out = dynamic_runs["roundabout"]
    cols = trajectory(out)
    assert list(cols) == list(TRAJECTORY_COLUMNS)
    for key in ("config_hash", "config", "versions", "seed", "steps", "wall_time_s", "egos"):
        assert key in summary
    assert summary["versions"]["sumo"].startswith("SUMO 1.28") and summary["versions"]["libsumo"]
    ego = summary["egos"]["ego"]
    for key in ("end_reason", "lateral_offset_rms_m", "lateral_offset_max_m", "speed_error_rms_mps", "collisions",
                "teleports", "travel_time_s", "distance_m"):
        assert key in ego
    assert ego["travel_time_s"] == pytest.approx(cols["t"][-1] - cols["t"][0])
    # fcd.xml: SUMO's FCD format, readable by sumolib, front-bumper positions
    import sumolib
    steps = list(sumolib.xml.parse(str(out / "fcd.xml"), "timestep"))
    assert len(steps) == len(cols["t"])
    v = steps[10].vehicle[0]
    yaw = cols["yaw"][10]
    assert float(v.x) == pytest.approx(cols["x"][10] + 2.0 * math.cos(yaw), abs=0.02)  # lf 1.1 + overhang 0.9
    assert float(v.angle) == pytest.approx((90 - math.degrees(yaw)) % 360, abs=0.02)
    assert (out / "sumo.log").exists()


def test_kinematic_mode_records_the_same_columns(tmp_path, dynamic_runs):
    summary = run_scenario(SHIPPED / "roundabout" / "scenario.toml", tmp_path, "--mode", "kinematic")
    assert summary["mode"] == "kinematic"
    assert summary["egos"]["ego"]["end_reason"] == "arrived"
    kin = trajectory(tmp_path, "ego")
    dyn = trajectory(dynamic_runs["roundabout"][1], "ego")
    assert list(kin) == list(dyn)
    for name in NUMERIC:
        assert np.all(np.isfinite(kin[name])), name
    # the inverse model's forces match its pedals: the brake force is the brake pedal's, the rest of the
    # wheel force is the engine's (negative on the overrun: engine braking, not a brake force without a pedal)
    brake_force = compile_params(load_preset("midsize-sedan")).brake_force
    np.testing.assert_allclose(kin["f_brake"], kin["brake"] * brake_force, rtol=1e-9, atol=1e-6)
    assert np.any((kin["f_drive"] < 0.0) & (kin["brake"] == 0.0))  # decelerations met by the engine's drag
    # same departure (identical traffic until then), similar trip
    assert kin["t"][0] == dyn["t"][0]
    assert summary["egos"]["ego"]["travel_time_s"] == pytest.approx(
        dynamic_runs["roundabout"][0]["egos"]["ego"]["travel_time_s"], rel=0.1)


def test_same_inputs_same_outputs(tmp_path, dynamic_runs):
    run_scenario(SHIPPED / "roundabout" / "scenario.toml", tmp_path)
    a, b = trajectory(tmp_path), trajectory(dynamic_runs["roundabout"][1])
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_red_light_stop_wait_go_no_creep_no_rollback(dynamic_runs):
    """Urban grid: the ego stops at a red light, waits, and goes; never creeps or rolls back."""
    _, out = dynamic_runs["urban_grid"]
    c = trajectory(out, "ego")
    v = c["vx"]
    assert np.all(v >= 0.0)
    stopped = v == 0.0
    assert stopped.sum() * 0.1 >= 5.0, "the ego never waited at a light"
    # each standstill: the pose does not move at all, and the ego drives on afterwards
    edges = np.flatnonzero(np.diff(stopped.astype(int)))
    starts, ends = edges[::2] + 1, edges[1::2] + 1
    assert len(starts) >= 1 and len(ends) >= 1
    for s, e in zip(starts, ends):
        assert np.ptp(c["x"][s:e]) == 0.0 and np.ptp(c["y"][s:e]) == 0.0 and np.ptp(c["yaw"][s:e]) == 0.0
        assert c["lane_pos"][s] > 0 and not c["lane"][s].startswith(":")
        if c["leader"][s] == "" or c["gap"][s] > 5.0:  # at a light, not creeping up a queue (stop and go there)
            assert v[min(e + 50, len(v) - 1)] > 3.0
    # it stopped for a signal, not behind a vehicle: nothing just ahead
    s = starts[0]
    assert c["leader"][s] == "" or c["gap"][s] > 5.0


def test_lane_changes_happen_smoothly(dynamic_runs):
    """Highway merge: the ego leaves the acceleration lane by a lane change SUMO asked for."""
    _, out = dynamic_runs["highway_merge"]
    c = trajectory(out, "ego")
    assert c["lane_change"].any()
    lanes_on_merge = {lane for lane in c["lane"] if lane.startswith("hw_merge")}
    assert "hw_merge_0" in lanes_on_merge and len(lanes_on_merge) >= 2
    # steering stays moderate during lane changes at highway speed
    lc = c["lane_change"] & (c["vx"] > 15)
    assert np.max(np.abs(c["delta"][lc])) < 0.05
    assert np.max(np.abs(c["ay"][lc])) < 3.5  # a 3 s quintic change of one lane peaks near 2 m/s^2


def test_cli_one_line_summary_and_schema(tmp_path):
    proc = run_cli("run", str(SHIPPED / "roundabout" / "scenario.toml"), "--out", str(tmp_path / "o"),
                   "--duration", "40", "--quiet")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dynamic run: ego:")
    assert "Warning" not in proc.stderr  # SUMO's messages go to sumo.log
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["egos"]["ego"]["end_reason"] == "duration"  # departs at 30 s, 40 s simulated
    proc = run_cli("schema", "scenario")
    schema = json.loads(proc.stdout)
    assert {"sumo", "ego", "driver", "road"} <= set(schema["properties"])


def test_fcd_replays_in_sumo_gui_format(dynamic_runs):
    _, out = dynamic_runs["hilly_rural"]
    root = ET.parse(out / "fcd.xml").getroot()
    assert root.tag == "fcd-export"
    first = root.find("timestep/vehicle")
    for attr in ("id", "x", "y", "z", "angle", "speed", "lane", "pos", "slope"):
        assert attr in first.attrib


def test_gui_without_display_is_a_clean_error(tmp_path, monkeypatch):
    import os
    import subprocess
    import sys
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    proc = subprocess.run([sys.executable, "-m", "vdm_traffic.cli", "run", str(SHIPPED / "roundabout" / "scenario.toml"),
                           "--gui", "--out", str(tmp_path / "o")], capture_output=True, text=True, env=env)
    assert proc.returncode == 2 and "--gui needs a display" in proc.stderr
    assert not (tmp_path / "o").exists()


def test_edge_bank_and_friction_reach_the_vehicle_model():
    """[road] bank/friction per edge become the Road the model integrates with on that edge."""
    from vdm_traffic.agents import RoadConditions
    from vdm_traffic.scenario import RoadSection
    section = RoadSection.model_validate({"bank": {"fwd_climb": 0.04}, "friction": {"fwd_descent": 0.35}})
    road = RoadConditions.of(section.bank, section.friction, section.grade_filter_time, section.max_grade, 0.1)
    assert road.road(0.05, "fwd_climb") == (0.05, 0.04, 0.0)
    assert road.road(0.05, "fwd_descent") == (0.05, 0.0, 0.35)
    assert road.road(0.05, ":junction_0") == (0.05, 0.0, 0.0)


def test_seed_on_the_command_line_overrides_the_scenarios(tmp_path):
    """`run --seed N` is the scenario with [sumo] seed = N: recorded in summary.json, the same
    traffic for the same seed, other traffic for another (SUMO's dawdling draws)."""
    hm = SHIPPED / "highway_merge" / "scenario.toml"
    runs = {name: run_scenario(hm, tmp_path / name, "--duration", "75", *extra)
            for name, extra in (("s7", ("--seed", "7")), ("s7b", ("--seed", "7")), ("own", ()))}
    assert runs["s7"]["seed"] == 7 and runs["own"]["seed"] == 42
    ahead = {name: trajectory(tmp_path / name, "ego")["leader_speed"] for name in runs}  # the traffic the ego meets
    assert np.array_equal(ahead["s7"], ahead["s7b"], equal_nan=True)
    assert not np.array_equal(ahead["s7"], ahead["own"], equal_nan=True)
