"""Bad scenario files: one line naming the problem, exit 2, no traceback, nothing written."""

from __future__ import annotations

import textwrap

import pytest

from cosim_helpers import SHIPPED, run_cli
from vdm_traffic.errors import InputError
from vdm_traffic.scenario import load_scenario

CFG = SHIPPED / "highway_merge" / "highway_merge.sumocfg"
NET = SHIPPED / "highway_merge" / "highway_merge.net.xml"
ROU = SHIPPED / "highway_merge" / "highway_merge.rou.xml"

GOOD = f"""
[sumo]
config = "{CFG}"
duration = 30.0

[[ego]]
id = "ego"
"""

BAD = {
    "unknown key": (GOOD + "colour = 'red'\n", "ego.0.colour: unknown key"),
    "unknown section": (GOOD + "[radar]\nrange = 3\n", "radar: unknown key"),
    "missing config file": (GOOD.replace(str(CFG), "nope.sumocfg"), "SUMO config 'nope.sumocfg' not found"),
    "ego id not in routes": (GOOD.replace('id = "ego"', 'id = "ghost"'), "ego 'ghost' is not a vehicle in the route files"),
    "edge not in net": (f'[sumo]\nnet = "{NET}"\nroutes = ["{ROU}"]\nduration = 30.0\n[[ego]]\nid = "new"\n'
                        'route = ["hw_in", "no_such_edge"]\ndepart = 5.0\n', "edge 'no_such_edge' is not in the network"),
    "disconnected route": (f'[sumo]\nnet = "{NET}"\nroutes = ["{ROU}"]\nduration = 30.0\n[[ego]]\nid = "new"\n'
                           'route = ["hw_out", "hw_in"]\ndepart = 5.0\n', "route is disconnected"),
    "no route between edges": (f'[sumo]\nnet = "{NET}"\nduration = 30.0\n[[ego]]\nid = "new"\n'
                               'from_edge = "hw_out"\nto_edge = "ramp"\ndepart = 5.0\n', "no route from 'hw_out' to 'ramp'"),
    "step_length <= 0": (GOOD.replace("duration = 30.0", "duration = 30.0\nstep_length = 0.0"), "sumo.step_length"),
    "negative duration": (GOOD.replace("duration = 30.0", "duration = -1.0"), "sumo.duration"),
    "missing duration": (GOOD.replace("duration = 30.0\n", ""), "sumo.duration: missing field"),
    "config and net": (GOOD.replace("duration = 30.0", f'duration = 30.0\nnet = "{NET}"'), "exactly one of config or net"),
    "no ego": (f'[sumo]\nconfig = "{CFG}"\nduration = 30.0\n', "ego: missing field"),
    "duplicate ego": (GOOD + '[[ego]]\nid = "ego"\n', "duplicate ego id 'ego'"),
    "inserted ego without depart": (f'[sumo]\nnet = "{NET}"\nduration = 30.0\n[[ego]]\nid = "new"\n'
                                    'route = ["hw_in"]\n', "needs depart"),
    "unknown preset": (GOOD + 'preset = "batmobile"\n', "unknown preset 'batmobile'"),
    "bad override": (GOOD + "overrides = { mass = -5.0 }\n", "mass"),
    "missing params file": (GOOD + 'params = "car.toml"\n', "params file 'car.toml' not found"),
    "bad driver gain": (GOOD + "[driver]\nsteer_rate = -1\n", "driver.steer_rate"),
    "bad mode": (GOOD + "[driver]\nmode = 'teleport'\n", "driver.mode"),
    "bank in degrees": (GOOD + "[road]\nbank = { hw_in = 5.0 }\n", "bank of edge 'hw_in' is in rad"),
    "irreproducible": (GOOD.replace("duration = 30.0", 'duration = 30.0\nextra_args = ["--random"]'), "--random"),
    "not toml": ("[sumo\nconfig =", "not valid TOML"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scenario_is_rejected_before_sumo_starts(tmp_path, case):
    text, expected = BAD[case]
    f = tmp_path / "scenario.toml"
    f.write_text(textwrap.dedent(text))
    with pytest.raises(InputError) as err:
        load_scenario(f)
    msg = str(err.value)
    assert expected in msg and "\n" not in msg


@pytest.mark.parametrize("case", ["unknown key", "ego id not in routes", "disconnected route", "step_length <= 0"])
def test_cli_exit_2_one_line_nothing_written(tmp_path, case):
    text, expected = BAD[case]
    f = tmp_path / "scenario.toml"
    f.write_text(textwrap.dedent(text))
    out = tmp_path / "out"
    proc = run_cli("run", str(f), "--out", str(out))
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and expected in proc.stderr
    assert not out.exists()


def test_missing_scenario_file_and_bad_duration(tmp_path):
    proc = run_cli("run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "scenario file not found" in proc.stderr
    proc = run_cli("run", str(SHIPPED / "roundabout" / "scenario.toml"), "--duration", "0", "--out",
                   str(tmp_path / "o"))
    assert proc.returncode == 2 and "--duration" in proc.stderr
    assert not (tmp_path / "o").exists()


def test_good_scenario_resolves_paths_and_defaults():
    scn = load_scenario(SHIPPED / "highway_merge" / "scenario.toml")
    assert scn.net == NET.resolve() and scn.routes == (ROU.resolve(),)
    assert scn.begin == 0.0 and scn.end == 300.0
    assert scn.egos[0].vehicle.name == "midsize-sedan"
    assert len(scn.config_hash()) == 16
    args = scn.sumo_args()
    assert "--collision.action" in args and "warn" in args and "--collision.check-junctions" in args


def test_a_directory_given_as_a_file_is_a_one_line_error(tmp_path):
    """run/compare/batch/--params on a directory: one line naming it, exit 2, no traceback."""
    for args in (["run", str(SHIPPED)], ["batch", str(SHIPPED), "--out", str(tmp_path / "b")],
                 ["maneuver", "accel", "--params", str(SHIPPED), "--out", str(tmp_path / "a.csv")]):
        proc = run_cli(*args)
        assert proc.returncode == 2, (args, proc.stderr)
        assert "is a directory" in proc.stderr and "Traceback" not in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())
