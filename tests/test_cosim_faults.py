"""Faults in a run end it cleanly: end_reason set, what was recorded kept (real libsumo)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import numpy as np
import pytest

from cosim_helpers import ROOT, SHIPPED, run_scenario, trajectory

pytestmark = pytest.mark.sumo


def _variant(tmp_path, name, extra_sumo="", extra=""):
    src = SHIPPED / name / "scenario.toml"
    text = src.read_text().replace(f'config = "{name}.sumocfg"', f'config = "{SHIPPED / name / (name + ".sumocfg")}"')
    text = text.replace("seed = 42", "seed = 42\n" + extra_sumo) + extra
    f = tmp_path / f"{name}.toml"
    f.write_text(text)
    return f


def test_teleported_ego_ends_the_run_with_the_recording_kept(tmp_path):
    # waiting at a red light longer than SUMO's teleport time gets the ego teleported
    f = _variant(tmp_path, "urban_grid", 'extra_args = ["--time-to-teleport", "4"]')
    summary = run_scenario(f, tmp_path / "out")
    ego = summary["egos"]["ego"]
    assert ego["end_reason"] == "teleported" and ego["teleports"] == 1
    rows = trajectory(tmp_path / "out", "ego")
    assert rows["t"].size > 50 and ego["rows"] == rows["t"].size
    assert (tmp_path / "out" / "fcd.xml").exists()


@pytest.mark.parametrize("mode", ["dynamic", "kinematic"])
def test_ego_removed_by_sumo_is_not_an_arrival(tmp_path, mode):
    """--time-to-teleport.remove: SUMO removes the waiting ego (and lists it among the arrived)."""
    f = _variant(tmp_path, "urban_grid", 'extra_args = ["--time-to-teleport", "4", "--time-to-teleport.remove", "true"]')
    summary = run_scenario(f, tmp_path / "out", "--mode", mode)
    ego = summary["egos"]["ego"]
    assert ego["end_reason"] == "removed"
    assert {"event": "removed", "t": ego["end_time"], "vehicle": "ego"} in summary["events"]
    others = [e for e in summary["events"] if e["event"] == "removed" and e["vehicle"] != "ego"]
    assert others and all(e["reason"].startswith("waited too long") for e in others)  # background vehicles too
    assert trajectory(tmp_path / "out", "ego")["t"][-1] < ego["end_time"]


def test_removed_ego_is_detected(tmp_path):
    code = """
import sys
from pathlib import Path
from vdm_traffic.scenario import load_scenario
from vdm_traffic.simulation import Simulation
from vdm_traffic.sumo.adapter import StepListener
sim = Simulation(load_scenario(sys.argv[1]), Path(sys.argv[2]))
sim.start()
class RemoveAt45(StepListener):
    def step(self, t=0):
        if abs(sim.sumo.time - 45.0) < 1e-6:
            sim.sumo.remove("ego")   # someone else removes the ego (after the plug-in's row at 45 s)
        return True
sim.sumo.add_listener(RemoveAt45())
res = sim.run()
print(res.summary["egos"]["ego"]["end_reason"])
"""
    proc = subprocess.run([sys.executable, "-c", code, str(SHIPPED / "roundabout" / "scenario.toml"),
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().splitlines()[-1] == "removed"
    rows = trajectory(tmp_path / "out", "ego")
    assert rows["t"][-1] == pytest.approx(45.0)  # the last row before the removal


def test_sumo_error_ends_cleanly_with_reason(tmp_path):
    """The CLI's pre-check refuses what SUMO refuses (exit 2, nothing written); a Simulation started
    without it (the API) ends cleanly with SUMO's reason."""
    f = _variant(tmp_path, "roundabout", 'extra_args = ["--no-such-option", "1"]')
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "vdm_traffic.cli", "run", str(f), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 2 and "SUMO refuses the scenario" in proc.stderr and not out.exists()
    code = "import sys; from vdm_traffic.simulation import Simulation; Simulation(sys.argv[1], sys.argv[2]).run()"
    proc = subprocess.run([sys.executable, "-c", code, str(f), str(out)], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["egos"]["ego"]["end_reason"].startswith("error: SUMO did not start")
    assert summary["failure"].startswith("error:")
    assert (out / "trajectory.parquet").exists()


# a real signal at a known point: the run sends it to itself there (no sleeps, no races)
_SIGNAL_AT = """
import os, signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)  # as at a terminal (a background job inherits SIG_IGN)
import vdm_traffic.outputs as O
import vdm_traffic.plugin as P
from vdm_traffic.cli import main
where, signum = sys.argv.pop(1), int(sys.argv.pop(1))
if where == "run":
    step = P.DynamicVehicles.step
    def signalled(self, t=0.0):
        step(self, t)
        if abs(self.sumo.time - 100.0) < 1e-6:
            os.kill(os.getpid(), signum)
        return True
    P.DynamicVehicles.step = signalled
else:  # while the outputs are written
    write_table = O.write_table
    def signalled_write(*args, **kwargs):
        os.kill(os.getpid(), signum)
        return write_table(*args, **kwargs)
    O.write_table = signalled_write
sys.exit(main(sys.argv[1:]))
"""


def _signalled_run(tmp_path, where, signum):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-c", _SIGNAL_AT, where, str(int(signum)), "run",
                           str(SHIPPED / "highway_merge" / "scenario.toml"), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    return proc.returncode, proc.stderr, out


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_during_the_run_keeps_what_was_recorded(tmp_path, signum, code):
    """Ctrl-C or SIGTERM in the middle of a run (at t = 100 s simulated): exit 130/143, a summary
    with failure "interrupted", the rows up to that moment."""
    rc, err, out = _signalled_run(tmp_path, "run", signum)
    assert rc == code, err[-2000:]
    assert "Traceback" not in err and "interrupted" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failure"] == "interrupted"
    assert summary["egos"]["ego"]["end_reason"] == "interrupted"
    rows = trajectory(out, "ego")
    assert rows["t"][0] == pytest.approx(60.1) and rows["t"][-1] == pytest.approx(100.0)
    assert (out / "fcd.xml").exists()


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_while_writing_outputs_loses_nothing(tmp_path, signum, code):
    """A signal while the outputs are written waits for them: complete files, then exit 130/143."""
    rc, err, out = _signalled_run(tmp_path, "write", signum)
    assert rc == code, err[-2000:]
    assert "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["egos"]["ego"]["end_reason"] == "arrived"  # the run itself had finished
    assert trajectory(out, "ego")["t"].size == summary["egos"]["ego"]["rows"] > 100
    assert not list(out.glob(".*.tmp"))


def test_several_egos_batch_and_single_integration_agree(tmp_path):
    """Two inserted egos: integrated one by one (default below BATCH_MIN_EGOS) or as one numpy batch."""
    f = tmp_path / "two.toml"
    f.write_text(f"""
[sumo]
config = "{SHIPPED / 'highway_merge' / 'highway_merge.sumocfg'}"
duration = 200.0
[[ego]]
id = "a"
route = ["hw_in", "hw_merge", "hw_out"]
depart = 20.0
preset = "suv"
[[ego]]
id = "b"
route = ["hw_in", "hw_merge", "hw_out"]
depart = 24.0
depart_lane = "2"
preset = "electric-sedan"
""")
    code = """
import sys
from pathlib import Path
import vdm_traffic.plugin as P
from vdm_traffic.simulation import Simulation
P.BATCH_MIN_EGOS = int(sys.argv[3])
Simulation(sys.argv[1], Path(sys.argv[2])).run()
"""
    for name, threshold in (("single", "40"), ("batch", "2")):
        proc = subprocess.run([sys.executable, "-c", code, str(f), str(tmp_path / name), threshold],
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
    a, b = trajectory(tmp_path / "single"), trajectory(tmp_path / "batch")
    assert set(a["ego"]) == {"a", "b"}
    for col in ("x", "y", "yaw", "vx", "vy", "yaw_rate"):
        np.testing.assert_allclose(a[col], b[col], rtol=1e-7, atol=1e-6, err_msg=col)
    summary = json.loads((tmp_path / "single" / "summary.json").read_text())
    for ego in ("a", "b"):
        assert summary["egos"][ego]["end_reason"] == "arrived"
        assert summary["egos"][ego]["lateral_offset_max_m"] <= 0.5


def test_inserted_egos_have_no_random_speed_factor():
    """An inserted ego's type has no speed deviation: SUMO's intention for it is the lane's limit."""
    code = f"""
import libsumo
from vdm_traffic.sumo.adapter import start_sumo
sumo = start_sumo(["-c", "{SHIPPED / 'highway_merge' / 'highway_merge.sumocfg'}", "--no-step-log", "--seed", "7"])
vtype = sumo.ego_type("vdm_ego_type", 4.7, 1.85)
for i in range(3):
    sumo.add_vehicle(f"e{{i}}", ["hw_in", "hw_merge", "hw_out"], 1.0 + i, vtype)
while len(set(libsumo.vehicle.getIDList()) & {{"e0", "e1", "e2"}}) < 3:
    sumo.step()
print(*(libsumo.vehicle.getSpeedFactor(f"e{{i}}") for i in range(3)))
sumo.close()
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert [float(v) for v in proc.stdout.split()] == [1.0, 1.0, 1.0]


def test_a_run_closed_mid_step_does_not_break_the_next_in_the_same_process(tmp_path):
    """libsumo keeps moved vehicles in a static list until the next step; a run closed right after the
    plug-in moved its ego must not crash the next SUMO of the process (batch workers reuse processes)."""
    code = """
import sys
from pathlib import Path
from vdm_traffic.simulation import Simulation
out = Path(sys.argv[2])
with Simulation(sys.argv[1], out / "first") as sim:
    while sim.sumo.time < 40.0:   # the ego departs at 30 s: it is driven (and moved) now
        sim.step()
print(sim.result.summary["egos"]["ego"]["end_reason"])
second = Simulation(sys.argv[1], out / "second").run()
print(second.summary["egos"]["ego"]["end_reason"])
"""
    proc = subprocess.run([sys.executable, "-c", code, str(SHIPPED / "roundabout" / "scenario.toml"), str(tmp_path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["duration", "arrived"]
    assert trajectory(tmp_path / "first", "ego")["t"][-1] == pytest.approx(40.0)


def test_disk_full_is_one_line_and_keeps_what_was_written(tmp_path):
    """No space left while the outputs are written: a one-line error, exit 1, the files written before stay whole."""
    code = """
import errno, sys
import vdm_traffic.outputs as O
from vdm_traffic.cli import main
def full(*args, **kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")
O.write_fcd = full   # the trajectory is written, then the disk is full
sys.exit(main(sys.argv[1:]))
"""
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-c", code, "run", str(SHIPPED / "roundabout" / "scenario.toml"), "--out",
                           str(out), "--quiet"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("vdm-traffic: error: cannot write the outputs to")
    assert "No space left on device" in proc.stderr
    assert trajectory(out, "ego")["t"].size > 100  # written before the disk filled up: complete
    assert not list(out.glob(".*.tmp"))


def test_a_batch_survives_a_run_whose_outputs_cannot_be_written(tmp_path):
    matrix = tmp_path / "m.toml"
    matrix.write_text(f'scenarios = ["{SHIPPED / "roundabout" / "scenario.toml"}"]\nseeds = [1, 2]\nduration = 40.0\n')
    code = """
import errno, sys
from pathlib import Path
import vdm_traffic.outputs as O
from vdm_traffic.batch import run_batch
calls = []
write_fcd = O.write_fcd
def full_once(*args, **kwargs):
    calls.append(1)
    if len(calls) == 1:
        raise OSError(errno.ENOSPC, "No space left on device")
    return write_fcd(*args, **kwargs)
O.write_fcd = full_once
r = run_batch(Path(sys.argv[1]), Path(sys.argv[2]), executor="sequential", progress=False)
print(r.ok, r.failed)
"""
    proc = subprocess.run([sys.executable, "-c", code, str(matrix), str(tmp_path / "out")], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split()[-2:] == ["1", "1"]
    import pyarrow.parquet as pq
    rows = pq.read_table(tmp_path / "out" / "results.parquet").to_pylist()
    failed = [r for r in rows if r["status"] == "failed"]
    assert len(rows) == 2 and len(failed) == 1 and "No space left on device" in failed[0]["reason"]


def test_progress_reaches_the_end_when_every_ego_ended_early(tmp_path):
    code = """
import sys
from pathlib import Path
from vdm_traffic.scenario import load_scenario
from vdm_traffic.simulation import Simulation
seen = []
r = Simulation(load_scenario(sys.argv[1], duration=200.0), Path(sys.argv[2]), progress=lambda d, t: seen.append((d, t))).run()
print(r.summary["egos"]["ego"]["end_reason"], seen[-2][0] < 200.0, seen[-1] == (200.0, 200.0))
"""
    proc = subprocess.run([sys.executable, "-c", code, str(SHIPPED / "roundabout" / "scenario.toml"), str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["arrived", "True", "True"]  # ended before the duration, the bar still completes
