"""The plug-in in a user's own TraCI loop (real SUMO: libsumo, the socket traci client, a Connection)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from cosim_helpers import ROOT, trajectory
from sumo_nets import CAR_TYPE, _netconvert
from vdm_traffic.schema import TRAJECTORY_COLUMNS

pytestmark = pytest.mark.sumo


def _user_config(folder):
    """A user's own SUMO setup: a 1.2 km two-lane road with a bend, some traffic, a plain sumocfg
    (SUMO's default 1 s step is overridden to 0.1 s; no collision options)."""
    folder.mkdir(parents=True, exist_ok=True)
    net = _netconvert(folder, """\
        <node id="a" x="0" y="0"/>
        <node id="b" x="600" y="0"/>
        <node id="c" x="1150" y="150"/>
        """, """\
        <edge id="ab" from="a" to="b" numLanes="2" speed="25"/>
        <edge id="bc" from="b" to="c" numLanes="2" speed="25"/>
        """)
    (folder / "traffic.rou.xml").write_text(textwrap.dedent(f"""\
        <routes>
            {CAR_TYPE}
            <route id="main" edges="ab bc"/>
            <flow id="f" type="car" route="main" begin="0" end="60" period="6" departLane="random" departSpeed="max"/>
        </routes>
        """))
    cfg = folder / "my.sumocfg"
    cfg.write_text(textwrap.dedent(f"""\
        <configuration>
            <input><net-file value="{net.name}"/><route-files value="traffic.rou.xml"/></input>
            <time><step-length value="0.1"/></time>
            <report><no-step-log value="true"/><no-warnings value="true"/></report>
        </configuration>
        """))
    return cfg


# The README/docs example, with the checks a test needs. argv: API (libsumo|traci|connection), cfg, out
USER_LOOP = """
import json, sys, warnings
api, cfg, out = sys.argv[1:4]
warnings.simplefilter("always")
import vdm_traffic
from vdm_traffic.sumo.adapter import sumo_binary
if api == "libsumo":
    import libsumo as traci
else:
    import traci
with warnings.catch_warnings(record=True) as caught:
    traci.start([sumo_binary("sumo"), "-c", cfg], **({"label": "mine"} if api == "connection" else {}))
    conn = traci.getConnection("mine") if api == "connection" else traci
    conn.route.add("ego_route", ["ab", "bc"])
    conn.vehicle.add("veh42", "ego_route", depart="5", departLane="0", departSpeed="10")
    plugin = vdm_traffic.DynamicVehicles(conn, {"veh42": "midsize-sedan"})
    conn.addStepListener(plugin)
speeds, braked = [], []
while conn.simulation.getMinExpectedNumber() > 0:
    conn.simulationStep()
    t = conn.simulation.getTime()
    if plugin.status("veh42").phase == "active":
        speeds.append((t, conn.vehicle.getSpeed("veh42")))
        if 30.0 <= t < 32.0:   # an external controller: full brake for 2 s
            plugin.set_controls("veh42", throttle=0.0, brake=1.0, steer=0.0)
            braked.append((t, plugin.state("veh42").forces.ax))
summary = plugin.write(out)
conn.close()
print(json.dumps({"speeds": speeds, "braked": braked, "status": plugin.status("veh42")._asdict(),
                  "warnings": [str(w.message) for w in caught], "mode": summary["mode"]}))
"""


@pytest.mark.parametrize("api", ["libsumo", "traci", "connection"])
def test_users_own_loop_drives_the_vehicle_to_its_route_end(tmp_path, api):
    cfg = _user_config(tmp_path / "net")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-c", USER_LOOP, api, str(cfg), str(out)], capture_output=True,
                          text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    st = res["status"]
    assert st["phase"] == "ended" and st["end_reason"] == "arrived" and 5.0 <= st["depart_time"] <= 5.2
    # the user's SUMO runs without collision checks of moved vehicles: said once
    assert sum("collision.action" in w for w in res["warnings"]) == 1
    rows = trajectory(out, "veh42")
    assert list(trajectory(out)) == list(TRAJECTORY_COLUMNS)
    assert rows["edge"][-1] == "bc" and rows["lane_pos"][-1] > 500.0  # driven to the end of its route
    # SUMO's speed of the vehicle is the model's (published each step)
    model_vx = dict(zip(np.round(rows["t"], 1), rows["vx"]))
    errors = [abs(v - model_vx[round(t, 1)]) for t, v in res["speeds"] if round(t, 1) in model_vx]
    assert len(errors) > 300 and float(np.median(errors)) <= 0.05
    # the external full brake decelerates the car hard (brake torque / (m r_w), capped by mu g)
    braking = (rows["t"] > 30.3) & (rows["t"] < 32.0)
    assert rows["brake"][braking].min() == 1.0 and rows["ax"][braking].max() < -6.0
    assert max(a for _, a in res["braked"]) < -6.0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["egos"]["veh42"]["end_reason"] == "arrived" and summary["step_length"] == pytest.approx(0.1)
    assert (out / "fcd.xml").exists()


RELEASE_AND_ADD = """
import json, sys
import libsumo
import vdm_traffic
from vdm_traffic.sumo.adapter import sumo_binary
cfg = sys.argv[1]
libsumo.start([sumo_binary("sumo"), "-c", cfg, "--collision.action", "warn"])
plugin = vdm_traffic.DynamicVehicles(libsumo)   # nothing handed over yet
libsumo.addStepListener(plugin)
modes_before = None
log = []
while libsumo.simulation.getMinExpectedNumber() > 0 and libsumo.simulation.getTime() < 80:
    libsumo.simulationStep()
    t = round(libsumo.simulation.getTime(), 1)
    if t == 10.0:   # a vehicle already driving is taken over at once
        modes_before = (libsumo.vehicle.getSpeedMode("f.0"), libsumo.vehicle.getLaneChangeMode("f.0"))
        plugin.add("f.0", "suv")
    if t == 20.0:
        plugin.release("f.0")
        log.append((libsumo.vehicle.getSpeedMode("f.0"), libsumo.vehicle.getLaneChangeMode("f.0")))
    if 20.0 < t < 25.0 and "f.0" in libsumo.vehicle.getIDList():
        log.append(libsumo.vehicle.getSpeed("f.0"))
s = plugin.write(sys.argv[2])
print(json.dumps({"status": plugin.status("f.0")._asdict(), "before": modes_before, "log": log,
                  "rows": s["egos"]["f.0"]["rows"]}))
"""


def test_add_a_driving_vehicle_then_release_it_to_sumo(tmp_path):
    cfg = _user_config(tmp_path / "net")
    proc = subprocess.run([sys.executable, "-c", RELEASE_AND_ADD, str(cfg), str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    st = res["status"]
    assert st["end_reason"] == "released" and st["depart_time"] == pytest.approx(10.0)
    assert st["end_time"] == pytest.approx(20.0)
    assert res["log"][0] == res["before"]  # SUMO's own speed and lane-change modes are back
    assert len(res["log"]) > 10 and min(res["log"][1:]) > 5.0  # and SUMO drives it on
    rows = trajectory(tmp_path / "out", "f.0")
    assert rows["t"][0] == pytest.approx(10.0) and rows["t"][-1] == pytest.approx(20.0)
    assert res["rows"] == rows["t"].size


def test_bad_handles_are_clear_errors(tmp_path):
    cfg = _user_config(tmp_path / "net")
    code = """
import sys, libsumo, vdm_traffic
from vdm_traffic.sumo.adapter import sumo_binary
libsumo.start([sumo_binary("sumo"), "-c", sys.argv[1], "--collision.action", "warn"])
plugin = vdm_traffic.DynamicVehicles(libsumo, {"later": "city-car"})
for call in (lambda: plugin.set_controls("nobody", brake=1.0), lambda: plugin.set_controls("later", brake=1.0),
             lambda: plugin.state("later"), lambda: plugin.add("later", "city-car"),
             lambda: plugin.add("x", "no-such-preset")):
    try:
        call()
        print("accepted")
    except Exception as err:
        print(type(err).__name__, str(err).splitlines()[0])
libsumo.simulationStep()
"""
    proc = subprocess.run([sys.executable, "-c", code, str(cfg)], capture_output=True, text=True, timeout=120,
                          cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.strip().splitlines()
    assert lines[0] == "ValueError vehicle 'nobody' is not handled by the plug-in"
    assert lines[1] == "ValueError vehicle 'later' is not driven by the model now (pending)"
    assert lines[2] == "ValueError vehicle 'later' has no model state (pending)"
    assert lines[3] == "ValueError vehicle 'later' is already handled by the plug-in"
    assert "no-such-preset" in lines[4] and "accepted" not in lines


@pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="needs xvfb-run (a virtual display for sumo-gui)")
def test_the_same_loop_drives_sumo_gui(tmp_path):
    """sumo-gui through the socket client, on a virtual display: the plug-in drives the vehicle there too."""
    cfg = _user_config(tmp_path / "net")
    code = USER_LOOP.replace('traci.start([sumo_binary("sumo"), "-c", cfg]',
                             'traci.start([sumo_binary("sumo-gui"), "-c", cfg, "--start", "--quit-on-end"]')
    assert code != USER_LOOP
    out = tmp_path / "out"
    proc = subprocess.run(["xvfb-run", "-a", sys.executable, "-c", code, "traci", str(cfg), str(out)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["status"]["end_reason"] == "arrived"
    rows = trajectory(out, "veh42")
    assert rows["edge"][-1] == "bc" and rows["ax"][(rows["t"] > 30.3) & (rows["t"] < 32.0)].max() < -6.0


COMMANDS = """
import json, sys
import libsumo
import vdm_traffic
from vdm_traffic.sumo.adapter import sumo_binary
libsumo.start([sumo_binary("sumo"), "-c", sys.argv[1], "--collision.action", "warn"])
libsumo.route.add("r", ["ab", "bc"])
libsumo.vehicle.add("me", "r", depart="1", departLane="0", departSpeed="15")
plugin = vdm_traffic.DynamicVehicles(libsumo, {"me": "midsize-sedan"})
libsumo.addStepListener(plugin)
lanes, speeds = [], []
while libsumo.simulation.getTime() < 40.0:
    libsumo.simulationStep()
    t = round(libsumo.simulation.getTime(), 1)
    if t == 5.0:
        plugin.command("me", lane_change=1, max_speed=12.0)   # one change to the left, then at most 12 m/s
    if t > 5.0 and plugin.status("me").phase == "active":
        lanes.append(libsumo.vehicle.getLaneIndex("me"))
        speeds.append(plugin.state("me").state.vx)
print(json.dumps({"lanes": lanes, "speeds": speeds}))
"""


def test_commands_change_lane_once_and_cap_the_speed(tmp_path):
    cfg = _user_config(tmp_path / "net")
    proc = subprocess.run([sys.executable, "-c", COMMANDS, str(cfg)], capture_output=True, text=True, timeout=300,
                          cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    lanes = res["lanes"]
    assert lanes[0] == 0 and lanes[-1] == 1  # changed to the left lane...
    assert sum(a != b for a, b in zip(lanes, lanes[1:])) == 1  # ...once, and stayed there
    assert max(res["speeds"][100:]) <= 12.3  # 10 s later the cap holds


def test_a_vehicle_is_a_preset_a_parameter_file_or_parameters(tmp_path):
    from vdm_traffic.plugin import vehicle_params
    from vdm_traffic.vehicle.params import load_preset, names_a_file

    f = tmp_path / "van.toml"
    f.write_text((ROOT / "vdm_traffic" / "vehicle" / "presets" / "suv.toml").read_text())
    suv = load_preset("suv")
    assert vehicle_params("suv") == suv and vehicle_params(suv) is suv
    assert vehicle_params(f) == vehicle_params(str(f)) == suv  # a Path or a *.toml string: a file
    assert names_a_file("dir/van") and not names_a_file("midsize-sedan")


DIRECT_CALLS = """
import json, sys
import libsumo
from vdm_traffic.sumo.adapter import _DIRECT, _Direct, sumo_binary
libsumo.start([sumo_binary("sumo"), "-c", sys.argv[1]])
vehicle, simulation = _Direct(libsumo.vehicle, "vehicle"), _Direct(libsumo.simulation, "simulation")
args = {"getLeader": (250.0,), "getLaneChangeState": (1,)}
checked, differ = 0, []
while libsumo.simulation.getTime() < 40.0:
    libsumo.simulationStep()
    for name in _DIRECT["simulation"]:
        checked += 1
        if getattr(simulation, name)() != getattr(libsumo.simulation, name)():
            differ.append(name)
    for veh in libsumo.vehicle.getIDList():
        for name in _DIRECT["vehicle"]:
            if name.startswith("get") and name not in ("getIDList", "getFollowSpeed", "getDecel"):
                direct, wrapped = (getattr(d, name)(veh, *args.get(name, ())) for d in (vehicle, libsumo.vehicle))
                checked += 1
                if direct != wrapped and not (name == "getLeader" and wrapped is None and direct[0] == ""):
                    differ.append(name)
        checked += 1
        follow = (veh, 10.0, 20.0, 8.0, 4.5, "")
        if vehicle.getFollowSpeed(*follow) != libsumo.vehicle.getFollowSpeed(*follow):
            differ.append("getFollowSpeed")
unbound = [n for d, names in ((vehicle, _DIRECT["vehicle"]), (simulation, _DIRECT["simulation"])) for n in names
           if not type(getattr(d, n)).__name__ == "builtin_function_or_method"]
libsumo.close()
print(json.dumps({"checked": checked, "differ": sorted(set(differ)), "unbound": unbound}))
"""


def test_libsumo_calls_without_their_wrappers_answer_alike(tmp_path):
    """The adapter's per-step libsumo calls bound to the C functions (`adapter._DIRECT`) answer what
    libsumo's Python wrappers answer (getLeader: ("", -1) where the wrapper says None)."""
    cfg = _user_config(tmp_path)
    proc = subprocess.run([sys.executable, "-c", DIRECT_CALLS, str(cfg)], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["checked"] > 1000 and result["differ"] == [] and result["unbound"] == []


def _turn_config(folder):
    """A flat one-lane road, 300 m east then 300 m north (a right-angle turn at b), no other traffic."""
    net = _netconvert(folder, """\
        <node id="a" x="0" y="0"/>
        <node id="b" x="300" y="0"/>
        <node id="c" x="300" y="300"/>
        """, """\
        <edge id="ab" from="a" to="b" numLanes="1" speed="15"/>
        <edge id="bc" from="b" to="c" numLanes="1" speed="15"/>
        """)
    (folder / "r.rou.xml").write_text(f'<routes>{CAR_TYPE}<route id="r" edges="ab bc"/></routes>')
    (folder / "c.sumocfg").write_text(
        f'<configuration><input><net-file value="{net.name}"/><route-files value="r.rou.xml"/></input>'
        '<time><step-length value="0.1"/></time></configuration>')


# the head of the scripts below: the ego on _turn_config's road, driven by the plug-in (argv: its folder)
TURN_LOOP = """
import json, sys
folder = sys.argv[1]
import libsumo as traci, vdm_traffic
from vdm_traffic.sumo.adapter import sumo_binary
traci.start([sumo_binary("sumo"), "-c", folder + "/c.sumocfg", "--no-warnings", "true"])
traci.vehicle.add("ego", "r", depart="0", departSpeed="10")
plugin = vdm_traffic.DynamicVehicles(traci, {"ego": "midsize-sedan"})
traci.addStepListener(plugin)
"""


def _turn_run(folder, body: str) -> dict:
    _turn_config(folder)
    proc = subprocess.run([sys.executable, "-c", TURN_LOOP + body, str(folder)], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


# an external controller drives the car off the road and, later, straight on past the turn
OFF_THE_NETWORK = """
for _ in range(300):
    traci.simulationStep()
    t, x = traci.simulation.getTime(), plugin.state("ego").state.x
    if 10.0 <= t < 14.0:
        plugin.set_controls("ego", throttle=0.2, steer=-0.6)  # off the road to the right, and back
    elif x > 270.0:
        plugin.set_controls("ego", throttle=0.1, steer=0.0)  # straight on past the turn at x = 300 m
lengths = {lane: traci.lane.getLength(lane) for lane in traci.lane.getIDList()}
rows = [(r.lane, r.lane_pos, r.lateral_offset, r.slope, r.grade, r.f_grade) for r in plugin.recorder.rows]
traci.close()
print(json.dumps({"rows": rows, "lengths": lengths}))
"""


def test_off_the_network_the_grade_holds_and_clamped_offsets_are_nan(tmp_path):
    """Off the network SUMO's getSlope answers INVALID_DOUBLE_VALUE (-2^30 degrees): read as a slope, the
    grade filter ran to its -0.35 rad clamp and the car braked against a phantom 35 % descent on a flat
    road (5 kN; Hamburg, Monaco). And a position beyond a lane's end, which SUMO clamps to the lane's
    length - 0.1 m, has its lateral offset measured off the lane's end point: not an offset (1.3 m)."""
    res = _turn_run(tmp_path, OFF_THE_NETWORK)
    rows, lengths = res["rows"], res["lengths"]
    off = [r for r in rows if r[0] == ""]
    assert len(off) > 20  # both excursions left the network
    assert all(r[3] != r[3] for r in off)  # no slope there (nan)
    assert all(r[4] == 0.0 and r[5] == 0.0 for r in rows)  # the flat road's grade throughout: no grade force
    on = [r for r in rows if r[0]]
    assert all(abs(r[3]) < 1e-9 for r in on)
    clamped = [r for r in on if r[1] >= lengths[r[0]] - 0.1 - 1e-6]
    assert clamped and all(r[2] != r[2] for r in clamped)  # (SUMO 1.28 clamps the run past the turn's end)
    assert all(abs(r[2]) < 2.5 for r in on if r[2] == r[2])


# an external controller drives the car off the road, stops it there and hands it back to the driver
STOPPED_OFF_THE_NETWORK = """
lanes = []
while traci.simulation.getMinExpectedNumber() > 0 and traci.simulation.getTime() < 200.0:
    traci.simulationStep()
    t = traci.simulation.getTime()
    if plugin.status("ego").phase != "active":
        break
    if 10.0 <= t < 12.0:
        plugin.set_controls("ego", throttle=0.2, steer=-0.6)  # off the road to the right
    elif 12.0 <= t < 16.0:
        plugin.set_controls("ego", brake=1.0)  # and stopped there
    lanes.append((t, plugin.recorder.rows[-1].lane, plugin.state("ego").state.vx))
status = plugin.status("ego")._asdict()
traci.close()
print(json.dumps({"lanes": lanes, "status": status}))
"""


def test_a_car_handed_back_standing_off_the_network_creeps_back_onto_its_path(tmp_path):
    """Off the network SUMO has no wish for the car (it decays to 0): handed back to the driver standing
    there, the car stood for good (Monaco veh500, seed 3: 217 s after a lane change begun at a short lane's
    end). It creeps on along its path until SUMO has it on a lane again, and drives its route to the end."""
    res = _turn_run(tmp_path, STOPPED_OFF_THE_NETWORK)
    handed = [(t, lane, v) for t, lane, v in res["lanes"] if 16.0 <= t < 16.15]
    assert handed and handed[0][1] == "" and handed[0][2] < 0.05  # handed back standing off the network
    back = [t for t, lane, _ in res["lanes"] if t > 16.0 and lane]
    assert back and back[0] < 40.0  # on a lane again
    assert res["status"]["end_reason"] == "arrived"  # and on to the end of its route
