"""The traffic reacts to where the dynamic ego really is (real libsumo)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from cosim_helpers import SHIPPED, run_scenario, trajectory
from sumo_nets import priority_crossing, stop_and_follower
from vdm_traffic.vehicle.params import load_preset

SEDAN = load_preset("midsize-sedan")  # the scenarios' default ego

pytestmark = pytest.mark.sumo


def _sumo_speeds(scenario, out, watch, until):
    """Run the scenario in a subprocess, recording SUMO's view of `watch` vehicles every step."""
    code = f"""
import json, sys
from pathlib import Path
from vdm_traffic.scenario import load_scenario
from vdm_traffic.simulation import Simulation
from vdm_traffic.sumo.adapter import StepListener
seen = {{}}
sim = Simulation(load_scenario(sys.argv[1], duration={until}), Path(sys.argv[2]))
sim.start()
class Watch(StepListener):  # a user's listener after the plug-in's: SUMO's view once the egos have moved
    def step(self, t=0):
        for vid in {watch!r}:
            if vid in sim.sumo.vehicle_ids():
                r = sim.sumo.read(vid)
                seen.setdefault(vid, []).append((sim.sumo.time, r.speed, r.lane, r.lane_pos, r.x_front, r.y_front))
        return True
sim.sumo.add_listener(Watch())
sim.run()
print(json.dumps(seen))
"""
    proc = subprocess.run([sys.executable, "-c", code, str(scenario), str(out)], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_follower_slows_when_the_dynamic_ego_brakes(tmp_path):
    scenario = stop_and_follower(tmp_path / "net")
    seen = _sumo_speeds(scenario, tmp_path / "out", ["follower"], 60.0)
    ego = trajectory(tmp_path / "out", "ego")
    stopped = ego["vx"] == 0.0
    assert stopped.sum() * 0.1 >= 5.0, "the ego should stop for its SUMO stop"
    brake_rows = ego["ax"] < -3.0
    assert brake_rows.any(), "the ego should brake hard"
    fol = np.array([(t, v) for t, v, *_ in seen["follower"]])
    t_stop = ego["t"][np.argmax(stopped)]
    during = (fol[:, 0] >= t_stop) & (fol[:, 0] <= t_stop + 5.0)
    assert fol[:, 1].max() > 15.0  # it was driving
    assert fol[during, 1].min() < 1.0  # and it slowed to a stop behind the ego (SUMO's own speed of it)
    # it stayed behind the ego's front bumper minus its length
    to_front = SEDAN.lf + SEDAN.front_overhang
    ego_front = {round(t, 1): x for t, x in zip(ego["t"], ego["x"] + to_front * np.cos(ego["yaw"]))}
    for t, v, lane, pos, x, y in seen["follower"]:
        if round(t, 1) in ego_front:
            assert x < ego_front[round(t, 1)] - SEDAN.length + 0.1
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["egos"]["ego"]["collisions"] == 0 and not summary["events"]


def test_minor_road_vehicle_yields_to_the_dynamic_ego(tmp_path):
    scenario = priority_crossing(tmp_path / "net")
    seen = _sumo_speeds(scenario, tmp_path / "out", ["minor"], 50.0)
    ego = trajectory(tmp_path / "out", "ego")
    minor = seen["minor"]
    # when the minor car entered the crossing, the ego had already left it
    t_minor_in = next(t for t, v, lane, *_ in minor if lane.startswith(":c"))
    ego_in_junction = ego["t"][np.array([lane.startswith(":c") for lane in ego["lane"]])]
    assert ego_in_junction.size and t_minor_in > ego_in_junction.max()
    # and it slowed down for the ego on its way
    speeds_before = [v for t, v, lane, *_ in minor if lane == "sc_0"]
    assert min(speeds_before) < 8.0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert not summary["events"]


def test_grade_slows_an_underpowered_car_as_the_power_balance_says(tmp_path):
    """Hilly road, +6 %: a 25 kW car at full throttle settles where drive force = aero + rolling + grade."""
    from vdm_traffic.vehicle.params import load_preset, with_overrides
    from vdm_traffic.vehicle.state import GRAVITY

    weak = {"rpm": [850, 2000, 3000, 5500, 6300], "torque": [30, 42, 45, 40, 32]}
    toml = tmp_path / "weak.toml"
    toml.write_text((SHIPPED / "hilly_rural" / "scenario.toml").read_text()
                    .replace('config = "hilly_rural.sumocfg"', f'config = "{SHIPPED / "hilly_rural" / "hilly_rural.sumocfg"}"')
                    .replace('preset = "midsize-sedan"', 'preset = "city-car"\noverrides = { torque_curve = '
                             '{ rpm = [850, 2000, 3000, 5500, 6300], torque = [30, 42, 45, 40, 32] } }'))
    summary = run_scenario(toml, tmp_path / "out")
    assert summary["egos"]["ego"]["end_reason"] == "arrived"
    c = trajectory(tmp_path / "out", "ego")
    climb = np.array([lane == "fwd_climb_0" for lane in c["lane"]]) & (c["grade"] > 0.055)
    assert climb.sum() > 100
    full = climb & (c["throttle"] > 0.99)
    assert full.sum() > 50, "the weak car should need full throttle on the climb"
    p = with_overrides(load_preset("city-car"), {"torque_curve": weak})
    v, gear = c["vx"][full], c["gear"][full] - 1
    alpha = c["grade"][full]

    def drive_full(v, g):  # independent of the code's tables: np.interp on the file's curve, SI
        ratio = np.asarray(p.gear_ratios)[g] * p.final_drive
        rpm = np.maximum(ratio * v / p.wheel_radius * 60 / (2 * math.pi), p.idle_rpm)
        return p.drivetrain_efficiency * ratio / p.wheel_radius * np.interp(rpm, weak["rpm"], weak["torque"])

    def load(v, a):
        return 0.5 * p.air_density * p.area * p.drag_coefficient * v * v + p.mass * GRAVITY * (
            p.rolling_resistance * np.cos(a) + np.sin(a))

    # on the climb, at full throttle, the car decelerates as the force balance says (consecutive rows
    # in the same gear; the balance at the step's mean speed) ...
    idx = np.flatnonzero(full)
    pair = (np.diff(idx) == 1) & (np.diff(c["gear"][idx]) == 0)
    i0, i1 = idx[:-1][pair], idx[1:][pair]
    vm, g = 0.5 * (c["vx"][i0] + c["vx"][i1]), c["gear"][i0] - 1
    accel = (c["vx"][i1] - c["vx"][i0]) / (c["t"][i1] - c["t"][i0])
    # the climb's bends cost the front tires' cornering drag F_yf sin(delta) (the recorded lateral force)
    turn = 0.5 * (c["f_yf"][i0] * np.sin(c["delta"][i0]) + c["f_yf"][i1] * np.sin(c["delta"][i1]))
    residual = p.mass * accel - (drive_full(vm, g) - load(vm, c["grade"][i1]) - turn)  # grade used over the step
    assert i0.size > 50
    assert np.max(np.abs(residual)) < 0.05 * p.mass * GRAVITY * 0.06  # (curves add r v_y)
    # ... towards the power-balance speed: decreasing, from above, well below the limit SUMO wants
    g_end, a_end = int(gear[-1]), float(np.median(alpha))  # the climb's grade
    lo, hi = 1.0, 30.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if drive_full(mid, g_end) > load(mid, a_end) else (lo, mid)
    assert v[-1] < v[0] - 3.0 and v.min() >= 0.98 * lo
    # (0.85, 1.15: the shift schedule kicks down to 3rd at 2,850 rpm, ~19 m/s, where 3rd still pulls
    # nearly as much as the climb needs, so the climb ends at ~18.3 m/s, 12 % above the 3rd-gear balance)
    assert v[-1] < 0.85 * 22.22 and v[-1] < lo * 1.15
    assert summary["egos"]["ego"]["speed_error_rms_mps"] < 0.5  # where it can follow, it does
