"""Every bad input refused cleanly: one line naming the problem, exit code 2, no traceback, nothing
written. Table-driven: each case is the input and a fragment of the expected message. Most are
checked in-process through the loaders (load_scenario, load_matrix, with_overrides) and the CLI's
main(); a representative subset runs through the CLI subprocess; the SUMO pre-check cases start
the sumo binary (about 0.1 s each)."""

from __future__ import annotations

import gzip
import json
import math
import shutil
import subprocess
import textwrap
from pathlib import Path

import pytest

from cosim_helpers import SHIPPED, run_cli
from vdm_traffic.batch.matrix import check_runs_with_sumo, load_matrix
from vdm_traffic.cli import main
from vdm_traffic.errors import InputError
from vdm_traffic.scenario import check_with_sumo, load_scenario
from vdm_traffic.vehicle.params import PHYSICAL_RANGES, VehicleParams, load_preset, with_overrides

HM = SHIPPED / "highway_merge"
CFG, NET, ROU = HM / "highway_merge.sumocfg", HM / "highway_merge.net.xml", HM / "highway_merge.rou.xml"

# a route-file ego (no sumolib needed) and an inserted one
CONFIG_SCN = f'[sumo]\nconfig = "{CFG}"\nduration = 90.0\n\n[[ego]]\nid = "ego"\n'
INSERTED_SCN = (f'[sumo]\nnet = "{NET}"\nroutes = ["{ROU}"]\nduration = 30.0\n\n[[ego]]\nid = "new"\n'
                'route = ["hw_in", "hw_merge"]\ndepart = 5.0\n')


def _sumo(text: str, line: str) -> str:
    """`line` added to the [sumo] table."""
    return text.replace("[sumo]\n", f"[sumo]\n{line}\n", 1)


def _ego(text: str, line: str) -> str:
    return text + line + "\n"


def _without_duration(text: str) -> str:
    return text.replace("duration = 90.0\n", "").replace("duration = 30.0\n", "")


SCENARIO_CASES: dict[str, tuple[str, str]] = {
    # times
    "duration inf": (_without_duration(_sumo(CONFIG_SCN, "duration = inf")), "sumo.duration: must be a finite number"),
    "duration -inf": (_without_duration(_sumo(CONFIG_SCN, "duration = -inf")), "must be a finite number"),
    "duration nan": (_without_duration(_sumo(CONFIG_SCN, "duration = nan")), "must be a finite number"),
    "duration true": (_without_duration(_sumo(CONFIG_SCN, "duration = true")), "sumo.duration: Input should be a valid number"),
    "duration string": (_without_duration(_sumo(CONFIG_SCN, 'duration = "30"')), "sumo.duration"),
    "duration huge": (_without_duration(_sumo(CONFIG_SCN, "duration = 1e300")), "sumo.duration: Input should be less than"),
    "duration zero": (_without_duration(_sumo(CONFIG_SCN, "duration = 0.0")), "sumo.duration: Input should be greater than 0"),
    "begin negative": (_sumo(CONFIG_SCN, "begin = -100.0"), "sumo.begin: Input should be greater than or equal to 0"),
    "begin nan": (_sumo(CONFIG_SCN, "begin = nan"), "sumo.begin: must be a finite number"),
    "begin inf": (_sumo(CONFIG_SCN, "begin = inf"), "sumo.begin: must be a finite number"),
    "begin string": (_sumo(CONFIG_SCN, 'begin = "abc"'), "sumo.begin"),
    "begin huge": (_sumo(CONFIG_SCN, "begin = 1e12"), "sumo.begin: Input should be less than"),
    "step 1e-9": (_sumo(CONFIG_SCN, "step_length = 1e-9"), "sumo.step_length: Input should be greater than or equal to 0.001"),
    "step 0.0004": (_sumo(CONFIG_SCN, "step_length = 0.0004"), "sumo.step_length: Input should be greater than or equal to 0.001"),
    "step zero": (_sumo(CONFIG_SCN, "step_length = 0.0"), "sumo.step_length"),
    "step too long": (_sumo(CONFIG_SCN, "step_length = 2.0"), "sumo.step_length: Input should be less than or equal to 1"),
    "step inf": (_sumo(CONFIG_SCN, "step_length = inf"), "sumo.step_length: must be a finite number"),
    "step bool": (_sumo(CONFIG_SCN, "step_length = false"), "sumo.step_length"),
    # seeds
    "seed huge": (_sumo(CONFIG_SCN, "seed = 99999999999999"), "sumo.seed: Input should be less than or equal to 2147483647"),
    "seed 2^31": (_sumo(CONFIG_SCN, "seed = 2147483648"), "sumo.seed"),
    "seed negative": (_sumo(CONFIG_SCN, "seed = -1"), "sumo.seed: Input should be greater than or equal to 0"),
    "seed float": (_sumo(CONFIG_SCN, "seed = 1.5"), "sumo.seed"),
    "seed bool": (_sumo(CONFIG_SCN, "seed = true"), "sumo.seed"),
    # extra_args: outputs, saves, randomness, what the scenario sets
    "tripinfo output": (_sumo(CONFIG_SCN, 'extra_args = ["--tripinfo-output", "/srv/elsewhere/x.xml"]'), "'--tripinfo-output' makes SUMO read or write a file"),
    "tripinfo output =": (_sumo(CONFIG_SCN, 'extra_args = ["--tripinfo-output=/srv/elsewhere/x.xml"]'), "makes SUMO read or write a file"),
    "tripinfo synonym": (_sumo(CONFIG_SCN, 'extra_args = ["--tripinfo", "x.xml"]'), "makes SUMO read or write a file"),
    "fcd output": (_sumo(CONFIG_SCN, 'extra_args = ["--fcd-output", "x.xml"]'), "set by the scenario: use output.fcd"),
    "summary output": (_sumo(CONFIG_SCN, 'extra_args = ["--summary-output", "x.xml"]'), "makes SUMO read or write a file"),
    "netstate dump short": (_sumo(CONFIG_SCN, 'extra_args = ["--ndump", "x.xml"]'), "makes SUMO read or write a file"),
    "save configuration": (_sumo(CONFIG_SCN, 'extra_args = ["--save-configuration", "x.cfg"]'), "'--save-configuration'"),
    "save config short C": (_sumo(CONFIG_SCN, 'extra_args = ["-C", "x.cfg"]'), "'-C'"),
    "save template": (_sumo(CONFIG_SCN, 'extra_args = ["--save-template", "x.cfg"]'), "'--save-template'"),
    "save state": (_sumo(CONFIG_SCN, 'extra_args = ["--save-state.times", "10"]'), "'--save-state.times'"),
    "log file": (_sumo(CONFIG_SCN, 'extra_args = ["--log", "x.log"]'), "use output.sumo_log"),
    "error log": (_sumo(CONFIG_SCN, 'extra_args = ["--error-log", "x.log"]'), "'--error-log'"),
    "ssm file": (_sumo(CONFIG_SCN, 'extra_args = ["--device.ssm.file", "ssm.xml"]'), "'--device.ssm.file'"),
    "random": (_sumo(CONFIG_SCN, 'extra_args = ["--random"]'), "--random"),
    "random=true": (_sumo(CONFIG_SCN, 'extra_args = ["--random=true"]'), "'--random=true' changes the random numbers"),
    "random true": (_sumo(CONFIG_SCN, 'extra_args = ["--random", "true"]'), "changes the random numbers"),
    "seed in extra": (_sumo(CONFIG_SCN, 'extra_args = ["--seed", "7"]'), "use sumo.seed"),
    "thread rngs": (_sumo(CONFIG_SCN, 'extra_args = ["--thread-rngs", "4"]'), "changes the random numbers"),
    "begin in extra": (_sumo(CONFIG_SCN, 'extra_args = ["--begin", "abc"]'), "'--begin' is set by the scenario: use sumo.begin"),
    "begin short": (_sumo(CONFIG_SCN, 'extra_args = ["-b", "5"]'), "use sumo.begin"),
    "end in extra": (_sumo(CONFIG_SCN, 'extra_args = ["--end", "5"]'), "use sumo.duration"),
    "step in extra": (_sumo(CONFIG_SCN, 'extra_args = ["--step-length", "0.5"]'), "use sumo.step_length"),
    "second net": (_sumo(CONFIG_SCN, f'extra_args = ["-n", "{NET}"]'), "'-n' is set by the scenario: use sumo.net"),
    "route files": (_sumo(CONFIG_SCN, f'extra_args = ["--route-files", "{ROU}"]'), "use sumo.routes"),
    "additional files": (_sumo(CONFIG_SCN, 'extra_args = ["-a", "x.add.xml"]'), "use sumo.additional"),
    "config in extra": (_sumo(CONFIG_SCN, f'extra_args = ["-c", "{CFG}"]'), "use sumo.config"),
    "collision action": (_sumo(CONFIG_SCN, 'extra_args = ["--collision.action", "none"]'), "set by vdm-traffic itself"),
    "no step log": (_sumo(CONFIG_SCN, 'extra_args = ["--no-step-log"]'), "set by vdm-traffic itself"),
    "remote port": (_sumo(CONFIG_SCN, 'extra_args = ["--remote-port", "8813"]'), "'--remote-port' is not allowed"),
    "load state": (_sumo(CONFIG_SCN, 'extra_args = ["--load-state", "s.xml"]'), "'--load-state'"),
    "output prefix": (_sumo(CONFIG_SCN, 'extra_args = ["--output-prefix", "/srv/elsewhere/"]'), "'--output-prefix'"),
    "dangling value": (_sumo(CONFIG_SCN, 'extra_args = ["5"]'), "'5' is a value without an option"),
    "missing value": (_sumo(CONFIG_SCN, 'extra_args = ["--time-to-teleport"]'), "'--time-to-teleport' needs a value"),
    "extra_args not list": (_sumo(CONFIG_SCN, 'extra_args = "--random"'), "sumo.extra_args"),
    "short switches combined": (_sumo(CONFIG_SCN, 'extra_args = ["-vC", "x"]'), "'-vC'"),
    # egos
    "preset typo": (_ego(CONFIG_SCN, 'preset = "midsize-sedn"'), "ego.0.preset: unknown preset 'midsize-sedn'"),
    "preset typo, no duration": (_without_duration(_ego(CONFIG_SCN, 'preset = "midsize-sedn"')), "ego.0.preset: unknown preset"),
    "override inf": (_ego(CONFIG_SCN, "overrides = { mass = inf }"), "ego.0.overrides.mass: must be a finite number"),
    "override nan gear": (_ego(CONFIG_SCN, "overrides = { gear_ratios = [3.5, nan] }"), "gear_ratios.1: must be a finite number"),
    "override tiny wheel": (_ego(CONFIG_SCN, "overrides = { wheel_radius = 1e-9 }"), "wheel_radius = 1e-09 is outside the physical range"),
    "override bool": (_ego(CONFIG_SCN, "overrides = { mass = true }"), "mass: Input should be a valid number"),
    "depart lane word": (_ego(INSERTED_SCN, 'depart_lane = "middle"'),
                         "ego.0.depart_lane: expected one of random, free, allowed, best, first or a number (got 'middle')"),
    "key typo": (_sumo(CONFIG_SCN, "steplength = 0.1"), "sumo.steplength: unknown key (did you mean 'step_length'?)"),
    "ego key typo": (_ego(CONFIG_SCN, 'prest = "suv"'), "ego.0.prest: unknown key (did you mean 'preset'?)"),
    "section typo": (CONFIG_SCN + "[rood]\n", "rood: unknown key (did you mean 'road'?)"),
    "driver mode": (CONFIG_SCN + "[driver]\nmode = 'fast'\n", "driver.mode: expected one of dynamic, kinematic"),
    "depart lane index": (_ego(INSERTED_SCN, 'depart_lane = "7"'), "depart_lane 7 does not exist: edge 'hw_in' has"),
    "depart lane negative": (_ego(INSERTED_SCN, 'depart_lane = "-1"'), "ego.0.depart_lane"),
    "depart speed word": (_ego(INSERTED_SCN, 'depart_speed = "fast"'), "ego.0.depart_speed"),
    "unknown vtype": (_ego(INSERTED_SCN, 'vtype = "racecar"'), "vtype 'racecar' is not defined in the route or additional files"),
    "depart after end": (INSERTED_SCN.replace("depart = 5.0", "depart = 40.0"), "depart 40.0 s is not before the end of the run (30 s"),
    "depart at end": (INSERTED_SCN.replace("depart = 5.0", "depart = 30.0"), "is not before the end of the run"),
    "depart inf": (INSERTED_SCN.replace("depart = 5.0", "depart = inf"), "ego.0.depart: must be a finite number"),
    "depart nan": (INSERTED_SCN.replace("depart = 5.0", "depart = nan"), "ego.0.depart: must be a finite number"),
    "route-file ego departs before begin": (_sumo(CONFIG_SCN, "begin = 70.0"), "departs at 60 s, before the begin 70 s"),
    "route-file ego departs after end": (CONFIG_SCN.replace("duration = 90.0", "duration = 50.0"), "ego 'ego' departs at 60 s, not before the end"),
    # road
    "friction unknown edge": (_ego(CONFIG_SCN, "") + "[road]\nfriction = { nowhere = 0.5 }\n", "road.friction: edge 'nowhere' is not in the network"),
    "bank unknown edge": (CONFIG_SCN + "[road]\nbank = { nowhere = 0.05 }\n", "road.bank: edge 'nowhere' is not in the network"),
    "friction inf": (CONFIG_SCN + "[road]\nfriction = { hw_in = inf }\n", "road.friction.hw_in: must be a finite number"),
    "friction zero": (CONFIG_SCN + "[road]\nfriction = { hw_in = 0.0 }\n", "friction of edge 'hw_in' must be in (0, 2]"),
    "bank nan": (CONFIG_SCN + "[road]\nbank = { hw_in = nan }\n", "road.bank.hw_in: must be a finite number"),
    "bank degrees": (CONFIG_SCN + "[road]\nbank = { hw_in = 90.0 }\n", "is in rad"),
    "max grade inf": (CONFIG_SCN + "[road]\nmax_grade = inf\n", "road.max_grade: must be a finite number"),
    "grade filter huge": (CONFIG_SCN + "[road]\ngrade_filter_time = 1e9\n", "road.grade_filter_time"),
    # driver (its own model; non-finite numbers are caught for every table)
    "driver gain inf": (CONFIG_SCN + "[driver]\nsteer_rate = inf\n", "driver.steer_rate: must be a finite number"),
    "driver nested nan": (CONFIG_SCN + "[driver.longitudinal]\nkp = nan\n", "driver.longitudinal.kp: must be a finite number"),
}

# SUMO files: a config or network SUMO cannot load, refused before libsumo sees it
_NET_HEAD = '<?xml version="1.0"?>\n'
NET_CASES: dict[str, tuple[str, str]] = {
    "garbage net": ("<net><edge id='a'></net>", "<net> has no version"),
    "garbage net with version": ("<net version='1.20'><edge id='a'></net>", "not a valid SUMO network: XML error at line 1"),
    "net without version": ("<net><edge id='a'><lane id='a_0' shape='0,0 1,0'/></edge></net>", "<net> has no version"),
    "edge without lanes": ("<net version='1.20'><edge id='a'/></net>", "edge 'a' has no lanes"),
    "lane without shape": ("<net version='1.20'><edge id='a'><lane id='a_0'/></edge></net>", "lane 'a_0' needs an id and a shape"),
    "lane one point": ("<net version='1.20'><edge id='a'><lane id='a_0' shape='0,0'/></edge></net>", "shape of 2+ points"),
    "root not net": ("<routes><vehicle id='x'/></routes>", "not a SUMO network (root element <routes>"),
    "no edges": ("<net version='1.20'></net>", "the network has no edges"),
    "empty file": ("", "not a valid SUMO network: XML error at line 1"),
    "truncated": (_NET_HEAD + "<net version='1.20'>\n<edge id='a'>\n", "XML error at line 4"),
}

CONFIG_CASES: dict[str, tuple[str, str]] = {
    "begin abc": ('<begin value="abc"/>', "<begin value='abc'>: expected a time in seconds"),
    "begin nan": ('<begin value="nan"/>', "must be a finite time"),
    "begin negative": ('<begin value="-100"/>', "must be a finite time"),
    "tripinfo in config": ('<tripinfo-output value="/srv/elsewhere/t.xml"/>', "<tripinfo-output>: "),
    "save config in config": ('<save-configuration value="x.cfg"/>', "<save-configuration>"),
    "random in config": ('<random value="true"/>', "changes the random numbers"),
    "unknown option in config": ('<no-such-thing value="1"/>', "SUMO has no option 'no-such-thing'"),
    "log in config": ('<log value="x.log"/>', "'log' is set by the scenario: use output.sumo_log"),
    "output prefix in config": ('<output-prefix value="/srv/elsewhere/"/>', "<output-prefix>"),
    "two nets": (None, "net-file names 2 files"),
    "broken xml": (None, "not a valid SUMO config: XML error at line"),
}


def _write_config(tmp_path: Path, extra: str | None, case: str) -> Path:
    cfg = tmp_path / "c.sumocfg"
    if case == "broken xml":
        cfg.write_text("<configuration><input>\n<net-file value='x'/>")
        return cfg
    net = f"{NET},{NET}" if case == "two nets" else str(NET)
    cfg.write_text(f'<configuration><input><net-file value="{net}"/><route-files value="{ROU}"/></input>'
                   f'<time>{extra or ""}</time></configuration>')
    return cfg


def _expect_refused(fn, fragment: str) -> str:
    with pytest.raises(InputError) as info:
        fn()
    msg = str(info.value)
    assert fragment in msg, msg
    assert "\n" not in msg and "Traceback" not in msg
    return msg


@pytest.mark.parametrize("case", sorted(SCENARIO_CASES))
def test_bad_scenario(tmp_path, case):
    text, fragment = SCENARIO_CASES[case]
    f = tmp_path / "scenario.toml"
    f.write_text(text)
    msg = _expect_refused(lambda: load_scenario(f), fragment)
    assert str(f) in msg or "--" in msg


@pytest.mark.parametrize("case", sorted(NET_CASES))
def test_bad_network(tmp_path, case):
    text, fragment = NET_CASES[case]
    net = tmp_path / "bad.net.xml"
    net.write_text(text)
    f = tmp_path / "scenario.toml"
    f.write_text(f'[sumo]\nnet = "{net}"\nduration = 30.0\n[[ego]]\nid = "new"\nroute = ["a"]\ndepart = 1.0\n')
    msg = _expect_refused(lambda: load_scenario(f), fragment)
    assert str(net) in msg


def test_bad_gzipped_network(tmp_path):
    net = tmp_path / "bad.net.xml.gz"
    net.write_bytes(gzip.compress(b"<net version='1.20'><edge id='a'></net>"))
    cfg = tmp_path / "c.sumocfg"
    cfg.write_text(f'<configuration><input><net-file value="{net.name}"/></input></configuration>')
    f = tmp_path / "scenario.toml"
    f.write_text(f'[sumo]\nconfig = "{cfg}"\nduration = 30.0\n[[ego]]\nid = "new"\nroute = ["a"]\ndepart = 1.0\n')
    _expect_refused(lambda: load_scenario(f), "not a valid SUMO network: XML error at line 1")


@pytest.mark.parametrize("case", sorted(CONFIG_CASES))
def test_bad_sumocfg(tmp_path, case):
    extra, fragment = CONFIG_CASES[case]
    cfg = _write_config(tmp_path, extra, case)
    f = tmp_path / "scenario.toml"
    f.write_text(f'[sumo]\nconfig = "{cfg}"\nduration = 30.0\n[[ego]]\nid = "ego"\n')
    msg = _expect_refused(lambda: load_scenario(f), fragment)
    assert str(cfg) in msg


ADDITIONAL_CASES = {
    "edgeData file": ('<additional><edgeData id="d" file="/srv/elsewhere/ed.xml"/></additional>', "<edgeData file=...>"),
    "detector file": ('<additional><e1Detector id="d" lane="hw_in_0" pos="5" freq="60" file="d.xml"/></additional>',
                      "<e1Detector file=...>"),
    "timed event dest": ('<additional><timedEvent type="SaveTLSStates" dest="tls.xml"/></additional>', "dest=...>"),
    "broken additional": ("<additional><vType id='x'", "not a valid additional file: XML error at line 1"),
}


@pytest.mark.parametrize("case", sorted(ADDITIONAL_CASES))
def test_additional_files_that_write_are_refused(tmp_path, case):
    text, fragment = ADDITIONAL_CASES[case]
    add = tmp_path / "x.add.xml"
    add.write_text(text)
    f = tmp_path / "scenario.toml"
    f.write_text(_sumo(CONFIG_SCN, f'additional = ["{add}"]'))
    _expect_refused(lambda: load_scenario(f), fragment)


def test_broken_route_file(tmp_path):
    rou = tmp_path / "r.rou.xml"
    rou.write_text("<routes>\n<vehicle id='ego' depart='0'>\n")
    f = tmp_path / "scenario.toml"
    f.write_text(f'[sumo]\nnet = "{NET}"\nroutes = ["{rou}"]\nduration = 30.0\n[[ego]]\nid = "ego"\n')
    _expect_refused(lambda: load_scenario(f), "not a valid route file: XML error at line 3")


def test_a_sumocfg_given_as_scenario_says_what_a_scenario_is():
    _expect_refused(lambda: load_scenario(CFG), "is a SUMO file, not a scenario file; a scenario file is TOML")


@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan, 0.0, -5.0, 2e7])
def test_bad_duration_argument(value):
    _expect_refused(lambda: load_scenario(HM / "scenario.toml", duration=value), "--duration must be a finite number")


# -- vehicles: every numeric field, non-finite and outside its physical range --------------------
_FIELDS = [n for n in PHYSICAL_RANGES if n in VehicleParams.model_fields and n != "gear_ratios"]


def _vehicle_cases() -> dict[str, tuple[dict, str]]:
    cases: dict[str, tuple[dict, str]] = {}
    for name in _FIELDS:
        low, high = PHYSICAL_RANGES[name]
        cases[f"{name} inf"] = ({name: math.inf}, f"{name}: ")
        cases[f"{name} nan"] = ({name: math.nan}, f"{name}: ")
        cases[f"{name} huge"] = ({name: high * 10 + 1}, name)
        if low > 0:
            cases[f"{name} tiny"] = ({name: low / 1000}, name)
        cases[f"{name} bool"] = ({name: True}, name)
    cases.update({
        "gear nan": ({"gear_ratios": [3.5, math.nan]}, "gear_ratios.1: "),
        "gear inf": ({"gear_ratios": [math.inf]}, "gear_ratios.0: "),
        "gear huge": ({"gear_ratios": [300.0, 2.0]}, "gear_ratios = 300"),
        "gear empty": ({"gear_ratios": []}, "gear_ratios"),
        "torque point nan": ({"torque_curve": {"rpm": [800.0, 6500.0], "torque": [200.0, math.nan]}}, "torque_curve.torque.1"),
        "rpm point nan": ({"torque_curve": {"rpm": [800.0, math.nan], "torque": [200.0, 100.0]}}, "torque_curve.rpm.1"),
        "torque 1e30": ({"torque_curve": {"rpm": [800.0, 6500.0], "torque": [1e30, 100.0]}}, "torque = 1e+30 is outside"),
        "all-zero torque": ({"torque_curve": {"rpm": [800.0, 6500.0], "torque": [0.0, 0.0]}}, "peak torque 0 N m"),
        "poly inf": ({"torque_curve": {"poly": [math.inf]}}, "torque_curve.poly.0"),
        "poly zero": ({"torque_curve": {"poly": [0.0]}}, "peak torque 0 N m"),
        "poly huge": ({"torque_curve": {"poly": [1e9]}}, "peak torque"),
        "tire model": ({"tire_model": "magic"}, "tire_model"),
        "unknown field": ({"wingspan": 3.0}, "wingspan: unknown key"),
    })
    return cases


VEHICLE_CASES = _vehicle_cases()


@pytest.mark.parametrize("case", sorted(VEHICLE_CASES))
def test_bad_vehicle(case):
    overrides, fragment = VEHICLE_CASES[case]
    _expect_refused(lambda: with_overrides(load_preset("midsize-sedan"), overrides, source="--set"), fragment)


def test_presets_are_inside_the_ranges():
    from vdm_traffic.vehicle.params import preset_names

    for name in preset_names():
        load_preset(name)


# -- matrix files --------------------------------------------------------------------------------
RB = SHIPPED / "roundabout" / "scenario.toml"
MATRIX_CASES = {
    "duration inf": (f'scenarios = ["{RB}"]\nduration = inf\n', "duration: must be a finite number"),
    "duration nan": (f'scenarios = ["{RB}"]\nduration = nan\n', "duration: must be a finite number"),
    "duration bool": (f'scenarios = ["{RB}"]\nduration = true\n', "duration: Input should be a valid number"),
    "duration huge": (f'scenarios = ["{RB}"]\nduration = 1e300\n', "duration: Input should be less than"),
    "timeout inf": (f'scenarios = ["{RB}"]\ntimeout = inf\n', "timeout: must be a finite number"),
    "seed huge": (f'scenarios = ["{RB}"]\nseeds = [99999999999999]\n', "seeds.0: Input should be less than"),
    "seed negative": (f'scenarios = ["{RB}"]\nseeds = [-1]\n', "seeds.0"),
    "seed bool": (f'scenarios = ["{RB}"]\nseeds = [true]\n', "seeds.0"),
    "seed dup": (f'scenarios = ["{RB}"]\nseeds = [1, 1]\n', "seeds: duplicate value 1; give each value once"),
    "override inf": (f'scenarios = ["{RB}"]\n[overrides]\nmass = [1500.0, inf]\n', "overrides.mass.1: must be a finite"),
    "override out of range": (f'scenarios = ["{RB}"]\n[overrides]\ninertia_z = [1e-12]\n', "inertia_z = 1e-12 is outside"),
    "fields extra_args output": (f'scenarios = ["{RB}"]\n[fields]\n"sumo.extra_args" = [["--tripinfo-output", "/srv/elsewhere/t"]]\n',
                                 "'--tripinfo-output' makes SUMO read or write a file"),
    "fields step length": (f'scenarios = ["{RB}"]\n[fields]\n"sumo.step_length" = [0.0004]\n', "sumo.step_length"),
    "fields duration inf": (f'scenarios = ["{RB}"]\n[fields]\n"sumo.duration" = [inf]\n', "must be a finite number"),
    "fields friction edge": (f'scenarios = ["{RB}"]\n[fields]\n"road.friction" = [{{ nowhere = 0.5 }}]\n',
                             "edge 'nowhere' is not in the network"),
    "driver inf": (f'scenarios = ["{RB}"]\n[driver]\nsteer_rate = [inf]\n', "driver.steer_rate.0: must be a finite"),
    "vehicle typo": (f'scenarios = ["{RB}"]\nvehicles = ["suvv"]\n', "unknown preset 'suvv'"),
    "override typo": (f'scenarios = ["{RB}"]\n[overrides]\nmas = [1.0]\n', "'mas' is not a vehicle parameter (did you mean 'mass'?)"),
}


@pytest.mark.parametrize("case", sorted(MATRIX_CASES))
def test_bad_matrix(tmp_path, case):
    text, fragment = MATRIX_CASES[case]
    m = tmp_path / "m.toml"
    m.write_text(text)
    msg = _expect_refused(lambda: load_matrix(m), fragment)
    assert str(m) in msg


# -- what only SUMO can judge: the pre-check ---------------------------------------------------
PRECHECK_CASES = {
    "unknown option": ('extra_args = ["--no-such-option", "1"]', "SUMO refuses the scenario: On processing option '--no-such-option'"),
    "bad option value": ('extra_args = ["--time-to-teleport", "abc"]', "SUMO refuses the scenario"),
    "option given twice": ('extra_args = ["--time-to-teleport", "3", "--time-to-teleport", "4"]', "was already set"),
    "bad enum value": ('extra_args = ["--default.carfollowmodel", "Nope"]', "Unknown model 'Nope'"),
    "bad scale": ('extra_args = ["--scale", "-1"]', "Invalid scaling factor"),
    "bad int": ('extra_args = ["--threads", "abc"]', "While processing option 'threads'"),
}


@pytest.mark.sumo
@pytest.mark.parametrize("case", sorted(PRECHECK_CASES))
def test_sumo_precheck_refuses_with_sumos_message(tmp_path, case):
    line, fragment = PRECHECK_CASES[case]
    f = tmp_path / "scenario.toml"
    f.write_text(_sumo(CONFIG_SCN, line))
    scn = load_scenario(f)  # allowed by the allow-list or unknown to it: SUMO judges
    _expect_refused(lambda: check_with_sumo(scn), fragment)


@pytest.mark.sumo
def test_precheck_accepts_the_shipped_scenarios():
    """(Its cost, 0.09-0.14 s per scenario, is measured and documented, not asserted: no timed tests.)"""
    for name in ("highway_merge", "roundabout"):
        check_with_sumo(load_scenario(SHIPPED / name / "scenario.toml"))  # raises InputError if refused


@pytest.mark.sumo
def test_batch_precheck_names_the_run(tmp_path):
    m = tmp_path / "m.toml"
    m.write_text(f'scenarios = ["{RB}"]\nseeds = [1, 2]\n[fields]\n"sumo.extra_args" = [[], ["--no-such", "1"]]\n')
    _, runs = load_matrix(m)
    _expect_refused(lambda: check_runs_with_sumo(str(m), runs), "run (scenario=")


# -- the CLI in-process: options and output paths ----------------------------------------------
def _main(capsys, *argv: str) -> str:
    rc = main(list(argv))
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _man(*extra: str, name: str = "brake", out: str = "OUT") -> list[str]:
    return ["maneuver", name, "--preset", "midsize-sedan", "--out", out, *extra]


MANEUVER_CASES = {
    "grade huge": (_man("--speed", "20", "--grade", "1e6"), "--grade must be a finite number in [-60, 60] %"),
    "grade inf": (_man("--speed", "20", "--grade", "inf"), "--grade must be a finite number"),
    "bank 90": (_man("--speed", "20", "--bank", "90"), "--bank must be a finite number in [-28, 28] degrees"),
    "bank nan": (_man("--speed", "20", "--bank", "nan"), "--bank must be a finite number"),
    "mu inf": (_man("--speed", "20", "--mu", "inf"), "--mu must be a finite number in (0, 2]"),
    "mu zero": (_man("--speed", "20", "--mu", "0"), "--mu must be"),
    "mu big": (_man("--speed", "20", "--mu", "5"), "--mu must be"),
    "speed inf": (_man("--speed", "inf"), "--speed must be a finite number"),
    "speed nan": (_man("--speed", "nan"), "--speed must be"),
    "speed negative": (_man("--speed", "-3"), "--speed must be"),
    "speed abc": (_man("--speed", "abc"), "--speed: invalid float value: 'abc'"),
    "dt zero": (_man("--speed", "20", "--dt", "0"), "--dt must be"),
    "dt huge": (_man("--speed", "20", "--dt", "5"), "--dt must be"),
    "radius not for brake": (_man("--speed", "20", "--radius", "30"), "--radius does not apply"),
    "steer not for brake": (_man("--speed", "20", "--steer", "0.1"), "--steer does not apply"),
    "to not for brake": (_man("--speed", "20", "--to", "3"), "--to does not apply"),
    "duration not for circle": (_man("--radius", "40", "--duration", "3", name="steady-circle"), "--duration does not apply"),
    "frequency not for step": (_man("--speed", "20", "--steer", "0.1", "--frequency", "1", name="step-steer"), "--frequency does not apply"),
    "radius tiny": (_man("--radius", "0.001", name="steady-circle"), "--radius must be"),
    "frequency huge": (_man("--speed", "20", "--steer", "0.1", "--frequency", "1e6", name="sine-steer"), "--frequency must be"),
    "steer out of range": (_man("--speed", "20", "--steer", "5", name="step-steer"), "--steer must be"),
    "duration inf": (_man("--duration", "inf", name="accel"), "--duration must be"),
    "missing speed": (_man(), "maneuver brake needs --speed"),
    "unknown maneuver": (_man(name="spin"), "unknown manoeuvre 'spin'; choose one of: step-steer"),
    "bad suffix": (_man("--speed", "20", out="OUT.txt"), "name must end in .csv or .parquet"),
    "set inf": (_man("--speed", "20", "--set", "mass=inf"), "--set: mass: must be a finite number"),
    "set nan": (_man("--speed", "20", "--set", "cornering_stiffness_rear=nan"), "cornering_stiffness_rear"),
    "set stiffness inf": (_man("--speed", "20", "--set", "cornering_stiffness_rear=inf"), "cornering_stiffness_rear"),
    "set no equals": (_man("--speed", "20", "--set", "mass"), "--set expects key=value"),
    "unknown preset": (["maneuver", "brake", "--preset", "batmobile", "--speed", "20", "--out", "OUT"], "unknown preset 'batmobile'"),
}


@pytest.mark.parametrize("case", sorted(MANEUVER_CASES))
def test_bad_maneuver_options(tmp_path, capsys, case):
    argv, fragment = MANEUVER_CASES[case]
    out = tmp_path / "table.csv"
    argv = [str(out) + a[3:] if a.startswith("OUT") else a for a in argv]
    line = _main(capsys, *argv)
    assert fragment in line, line
    assert list(tmp_path.iterdir()) == []


CLI_CASES = {
    "run duration inf": (["run", str(HM / "scenario.toml"), "--duration", "inf"], "--duration must be a finite number"),
    "run duration abc": (["run", str(HM / "scenario.toml"), "--duration", "abc"], "--duration: invalid float value"),
    "run mode": (["run", str(HM / "scenario.toml"), "--mode", "teleport"], "unknown mode 'teleport'; choose one of"),
    "run sumocfg": (["run", str(CFG)], "is a SUMO file, not a scenario file"),
    "run missing": (["run", "nowhere.toml"], "scenario file not found"),
    "compare duration nan": (["compare", str(HM / "scenario.toml"), "--out", "OUT", "--duration", "nan"], "--duration"),
    "run seed negative": (["run", str(HM / "scenario.toml"), "--seed", "-1"], "--seed must be an integer in [0, 2147483647]"),
    "run seed huge": (["run", str(HM / "scenario.toml"), "--seed", "2147483648"], "--seed must be an integer"),
    "run seed abc": (["run", str(HM / "scenario.toml"), "--seed", "abc"], "--seed: invalid int value"),
    "compare seed negative": (["compare", str(HM / "scenario.toml"), "--out", "OUT", "--seed", "-5"], "--seed must be"),
    "batch workers": (["batch", "m.toml", "--out", "OUT", "--workers", "0"], "--workers must be >= 1"),
    "batch executor": (["batch", "m.toml", "--out", "OUT", "--executor", "dask"], "unknown executor 'dask'"),
    "schema what": (["schema", "colours"], "unknown schema 'colours'"),
    "no command": ([], "the following arguments are required"),
    "unknown command": (["fly"], "unknown command 'fly'"),
    "report missing": (["report", "nowhere"], "no such directory"),
}


@pytest.mark.parametrize("case", sorted(CLI_CASES))
def test_bad_cli_options(tmp_path, capsys, case):
    argv, fragment = CLI_CASES[case]
    out = tmp_path / "out"
    line = _main(capsys, *[str(out) if a == "OUT" else a for a in argv])
    assert fragment in line, line
    assert not out.exists()


def _out_cases(tmp_path: Path) -> dict[str, tuple[list[str], str]]:
    afile = tmp_path / "afile"
    afile.write_text("x")
    made = []
    for name, marker in (("a_compare", "compare.json"), ("a_batch", "plan.json"), ("a_run", "summary.json"),
                         ("other", "notes.txt")):  # a directory of each kind, and someone else's
        (tmp_path / name).mkdir()
        (tmp_path / name / marker).write_text("{}")
        made.append(tmp_path / name)
    compare_dir, batch_dir, run_dir, other = made
    matrix = tmp_path / "m.toml"
    matrix.write_text(f'scenarios = ["{RB}"]\n')
    scn = str(RB)
    return {
        "run out is a file": (["run", scn, "--out", str(afile)], "exists and is not a directory"),
        "run out below a file": (["run", scn, "--out", str(afile / "sub")], "is a file, not a directory"),
        "run into a compare dir": (["run", scn, "--out", str(compare_dir)], "exists and is a compare directory"),
        "run into a batch dir": (["run", scn, "--out", str(batch_dir)], "exists and is a batch directory"),
        "run into someone's dir": (["run", scn, "--out", str(other)], "not written by vdm-traffic"),
        "compare out is a file": (["compare", scn, "--out", str(afile)], "exists and is not a directory"),
        "compare below a file": (["compare", scn, "--out", str(afile / "x" / "y")], "is a file, not a directory"),
        "compare into a run dir": (["compare", scn, "--out", str(run_dir)], "exists and is a run directory"),
        "compare into a batch dir": (["compare", scn, "--out", str(batch_dir)], "exists and is a batch directory"),
        "batch into a compare dir": (["batch", str(matrix), "--out", str(compare_dir)], "exists and is a compare directory"),
        "batch into a run dir": (["batch", str(matrix), "--out", str(run_dir)], "exists and is a run directory"),
        "batch below a file": (["batch", str(matrix), "--out", str(afile / "b")], "is a file, not a directory"),
        "batch into someone's dir": (["batch", str(matrix), "--out", str(other)], "not written by vdm-traffic"),
        "maneuver below a file": (_man("--speed", "20", out=str(afile / "t.csv")), "is a file, not a directory"),
        "maneuver into a dir": (_man("--speed", "20", out=str(tmp_path / "d.csv")), "is a directory"),
    }


_OUT_NAMES = sorted([
    "run out is a file", "run out below a file", "run into a compare dir", "run into a batch dir",
    "run into someone's dir", "compare out is a file", "compare below a file", "compare into a run dir",
    "compare into a batch dir", "batch into a compare dir", "batch into a run dir", "batch below a file",
    "batch into someone's dir", "maneuver below a file", "maneuver into a dir"])


@pytest.mark.parametrize("case", _OUT_NAMES)
def test_bad_output_paths(tmp_path, capsys, case):
    cases = _out_cases(tmp_path)
    (tmp_path / "d.csv").mkdir()
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    argv, fragment = cases[case]
    line = _main(capsys, *argv)
    assert fragment in line, line
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before  # nothing written anywhere


def test_default_run_dir_is_per_scenario_and_needs_force(tmp_path, capsys, monkeypatch):
    from vdm_traffic.cli import default_run_dir

    assert default_run_dir(SHIPPED / "roundabout" / "scenario.toml", "dynamic") == Path("runs/roundabout-dynamic")
    assert default_run_dir(tmp_path / "mine.toml", "kinematic") == Path(f"runs/{tmp_path.name}-mine-kinematic")
    monkeypatch.chdir(tmp_path)
    earlier = tmp_path / "runs" / "roundabout-dynamic"
    earlier.mkdir(parents=True)
    (earlier / "summary.json").write_text("{}")
    line = _main(capsys, "run", str(RB))
    assert "exists (an earlier run); add --force" in line
    assert sorted(p.name for p in earlier.iterdir()) == ["summary.json"]


# -- report: never out of its directory; text it did not write is escaped ----------------------
def _fake_run_dir(d: Path, failure: str = "error: boom") -> Path:
    from vdm_traffic.recording import Recorder, write_table

    d.mkdir(parents=True)
    write_table(Recorder().table(), d / "trajectory.parquet")
    (d / "summary.json").write_text(json.dumps({
        "mode": "dynamic", "failure": failure, "steps": 0, "step_length": 0.1, "events": [], "egos": {"ego": {"end_reason": failure}},
        "config": {"sumo": {"net": "/etc/passwd", "extra_args": ["`evil`"]}}, "scenario": "x`y"}))
    return d


def test_report_refuses_a_symlink_out_of_the_directory(tmp_path, capsys):
    run = _fake_run_dir(tmp_path / "run")
    outside = tmp_path / "outside"
    outside.mkdir()
    (run / "plots").symlink_to(outside)
    line = _main(capsys, "report", str(run))
    assert "is a symbolic link out of the directory" in line
    assert list(outside.iterdir()) == [] and not (run / "report.md").exists()


def test_report_escapes_text_it_did_not_write_and_reads_no_named_file(tmp_path, monkeypatch):
    import vdm_traffic.report.plots as plots
    from vdm_traffic.report import write_report

    run = _fake_run_dir(tmp_path / "run", failure="error: <img src=x onerror=alert(1)> [click](http://evil) `x`")
    read = []
    monkeypatch.setattr(plots, "plot_trajectories_on_network",
                        lambda net, runs, png, _f=plots.plot_trajectories_on_network: read.append(net) or _f(net, runs, png))
    text = write_report(run).read_text()
    assert "<img" not in text and "[click](" not in text and "&lt;img" in text
    assert "/etc/passwd" not in [str(n) for n in read]


# -- fcd.xml replays in SUMO -------------------------------------------------------------------
@pytest.mark.sumo
def test_fcd_replays_in_sumo(tmp_path):
    from vdm_traffic.recording import write_fcd
    from vdm_traffic.schema import TRAJECTORY, TrajectoryRow
    from vdm_traffic.sumo.adapter import sumo_binary
    from vdm_traffic.sumo_inputs import sumo_env

    def row(t: float, x: float) -> TrajectoryRow:
        values = {c.name: 0.0 for c in TRAJECTORY}
        values.update(t=t, ego="ego", x=x, y=-1.6, vx=20.0, lane="hw_in_0", lane_pos=x)
        return TrajectoryRow(**{c.name: values[c.name] for c in TRAJECTORY})

    fcd = write_fcd(tmp_path / "fcd.xml", [row(0.1 * i, 10.0 + 2.0 * i) for i in range(30)], {"ego": 2.0})
    args = ["-n", str(NET), "--device.fcd-replay.file", str(fcd), "--end", "3", "--step-length", "0.1"]
    replay = tmp_path / "replayed.xml"
    proc = subprocess.run([sumo_binary(), *args, "--fcd-output", str(replay), "--no-step-log", "true"],
                          capture_output=True, text=True, timeout=60, env=sumo_env())
    assert proc.returncode == 0, proc.stderr
    assert 'id="ego"' in replay.read_text()
    xvfb = shutil.which("xvfb-run")
    if xvfb is None:
        pytest.skip("sumo-gui replay needs xvfb-run")
    gui_replay = tmp_path / "gui_replayed.xml"
    proc = subprocess.run([xvfb, "-a", sumo_binary("sumo-gui"), *args, "--start", "--quit-on-end", "--fcd-output",
                           str(gui_replay)], capture_output=True, text=True, timeout=120, env=sumo_env())
    assert proc.returncode == 0, proc.stderr
    assert 'id="ego"' in gui_replay.read_text()


# -- through the CLI subprocess: a representative subset ---------------------------------------
SUBPROCESS_CASES = {
    "scenario duration inf": ("scenario", SCENARIO_CASES["duration inf"][0], "must be a finite number"),
    "scenario extra output": ("scenario", SCENARIO_CASES["tripinfo output"][0], "makes SUMO read or write a file"),
    "scenario begin abc cfg": ("cfg", '<begin value="abc"/>', "expected a time in seconds"),
    "garbage net": ("net", "<net><edge id='a'></net>", "<net> has no version"),
    "sumo unknown option": ("scenario", _sumo(CONFIG_SCN, 'extra_args = ["--no-such-option", "1"]'),
                            "SUMO refuses the scenario"),
}


@pytest.mark.sumo
@pytest.mark.parametrize("case", sorted(SUBPROCESS_CASES))
def test_cli_subprocess_exit_2_one_line_nothing_written(tmp_path, case):
    kind, text, fragment = SUBPROCESS_CASES[case]
    f = tmp_path / "scenario.toml"
    if kind == "scenario":
        f.write_text(text)
    elif kind == "cfg":
        cfg = _write_config(tmp_path, text, case)
        f.write_text(f'[sumo]\nconfig = "{cfg}"\nduration = 30.0\n[[ego]]\nid = "ego"\n')
    else:
        (tmp_path / "bad.net.xml").write_text(text)
        f.write_text(f'[sumo]\nnet = "{tmp_path / "bad.net.xml"}"\nduration = 30.0\n[[ego]]\nid = "n"\n'
                     'route = ["a"]\ndepart = 1.0\n')
    for command in (["run", str(f), "--out"], ["compare", str(f), "--out"]):
        out = tmp_path / "out"
        proc = run_cli(*command, str(out), "--quiet")
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert fragment in proc.stderr
        assert not out.exists()


@pytest.mark.sumo
def test_cli_subprocess_bad_matrix_and_maneuver(tmp_path):
    m = tmp_path / "m.toml"
    m.write_text(MATRIX_CASES["fields extra_args output"][0])
    for argv, fragment in [(["batch", str(m), "--out", str(tmp_path / "out")], "makes SUMO read or write a file"),
                           (_man("--speed", "20", "--mu", "inf", out=str(tmp_path / "out.csv")), "--mu must be")]:
        proc = run_cli(*argv)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1 and fragment in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.toml"]


def test_the_suite_has_at_least_200_cases():
    n = (len(SCENARIO_CASES) + len(NET_CASES) + 1 + len(CONFIG_CASES) + len(ADDITIONAL_CASES) + 3 + 6
         + len(VEHICLE_CASES) + len(MATRIX_CASES) + len(PRECHECK_CASES) + 1 + len(MANEUVER_CASES) + len(CLI_CASES)
         + len(_OUT_NAMES) + 3 + len(SUBPROCESS_CASES) * 2 + 2 + 3)
    assert n >= 200, n


def test_report_refuses_a_directory_of_two_kinds(tmp_path, capsys):
    from vdm_traffic.recording import write_table

    d = tmp_path / "mixed"
    d.mkdir()
    write_table({"run_id": ["a"], "status": ["ok"]}, d / "results.parquet")
    (d / "compare.json").write_text("{}")
    line = _main(capsys, "report", str(d))
    assert "has both a batch's results.parquet and a compare's compare.json" in line
    assert not (d / "report.md").exists()


def test_batch_report_run_ids_stay_inside_runs(tmp_path, monkeypatch):
    import vdm_traffic.report.batch as rb
    from vdm_traffic.recording import write_table

    d = tmp_path / "batch"
    d.mkdir()
    write_table({"run_id": ["../../secret", "ok1"], "status": ["ok", "ok"], "scenario": ["s", "s"]},
                d / "results.parquet")
    asked = []
    monkeypatch.setattr(rb, "read_status", lambda p: asked.append(Path(p)) or None)
    rb._coordinate_names(rb._read_results(d / "results.parquet"), [], d)
    assert asked and all(p.resolve().is_relative_to((d / "runs").resolve()) for p in asked)


def test_interrupted_batch_names_resume(tmp_path, capsys, monkeypatch):
    import vdm_traffic.batch as batch

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(batch, "run_batch", interrupted)
    rc = main(["batch", "m.toml", "--out", str(tmp_path / "out")])
    assert rc == 130 and "--resume" in capsys.readouterr().err


def test_config_may_carry_gui_settings_and_report_switches(tmp_path):
    cfg = tmp_path / "c.sumocfg"
    cfg.write_text(f'<configuration><input><net-file value="{NET}"/><route-files value="{ROU}"/></input>'
                   '<gui_only><gui-settings-file value="view.xml"/><start value="true"/></gui_only>'
                   '<report><no-warnings value="true"/></report></configuration>')
    f = tmp_path / "scenario.toml"
    f.write_text(f'[sumo]\nconfig = "{cfg}"\nduration = 90.0\nextra_args = ["--time-to-teleport", "4", "-v"]\n'
                 '[[ego]]\nid = "ego"\n')
    assert load_scenario(f).spec.sumo.extra_args == ["--time-to-teleport", "4", "-v"]


@pytest.mark.sumo
def test_sumo_outputs_go_through_the_scenario_into_the_run_directory(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(RB.read_text().replace('config = "roundabout.sumocfg"', f'config = "{RB.parent / "roundabout.sumocfg"}"')
                 + '\n[output]\nsumo = ["tripinfo", "summary"]\n')
    out = tmp_path / "out"
    proc = run_cli("run", str(f), "--out", str(out), "--duration", "32", "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert (out / "tripinfo.xml").is_file() and "<summary" in (out / "summary.xml").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "s.toml"]
