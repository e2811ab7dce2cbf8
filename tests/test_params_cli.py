"""Parameter files, presets and the CLI: public formats, one-line errors with exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pyarrow.parquet as pq
import pytest

from vdm_traffic.cli import main
from vdm_traffic.maneuvers import COLUMNS
from vdm_traffic.vehicle.params import load_preset, preset_names

GOOD = textwrap.dedent('''
    name = "test-car"
    mass = 1500.0
    inertia_z = 2500.0
    lf = 1.1
    lr = 1.6
    length = 4.7
    width = 1.85
    height = 1.45
    front_overhang = 0.9
    wheel_radius = 0.33
    max_steer_angle = 0.6
    brake_torque = 6000.0
    drag_coefficient = 0.29
    frontal_area = 2.2
    cornering_stiffness_front = 55000.0
    cornering_stiffness_rear = 60000.0
    friction_coefficient = 0.9
    rolling_resistance = 0.012
    drivetrain_efficiency = 0.9
    gear_ratios = [3.5, 2.1, 1.4, 1.0, 0.8]
    final_drive = 3.9
    idle_rpm = 800.0
    max_rpm = 6500.0
    torque_curve = { rpm = [800, 2000, 4000, 6500], torque = [180, 250, 260, 200] }
''')


def _write(tmp_path, text):
    f = tmp_path / "car.toml"
    f.write_text(text)
    return f


def test_at_least_three_presets_with_sources():
    names = preset_names()
    assert len(names) >= 3 and "midsize-sedan" in names
    for name in names:
        p = load_preset(name)
        assert p.name == name
        assert p.rolling_resistance < 0.02  # f_r, not mu
    from importlib import resources
    for name in names:
        text = (resources.files("vdm_traffic.vehicle") / "presets" / f"{name}.toml").read_text()
        commented = [line for line in text.splitlines() if "=" in line and not line.startswith("#")]
        assert sum("#" in line for line in commented) >= len(commented) // 2, f"{name}: values need sources"


def test_presets_list_and_show_json(capsys):
    assert main(["presets"]) == 0
    out = capsys.readouterr().out
    for name in preset_names():
        assert name in out
    assert main(["presets", "show", "city-car", "--format", "json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["frontal_area"] == pytest.approx(0.8 * 1.64 * 1.55)  # default filled in
    assert data["tire_model"] == "linear" and "upshift_rpm" in data and data["air_density"] == 1.225


# the preset's shift schedule (GOOD itself is a file from before the schedule fields)
SEDAN_SCHEDULE = textwrap.dedent('''
    engine_drag = { rpm = [800, 2000, 4000, 6500], torque = [27.4, 32.9, 47.3, 74.1] }
    upshift_rpm_light = 2200.0
    upshift_rpm = 5980.0
    downshift_rpm_light = 1150.0
    downshift_rpm = 3200.0
    shift_load_throttle = 0.5
    kickdown_throttle = 0.9
''')


def test_params_file_equals_preset(tmp_path, capsys):
    f = _write(tmp_path, GOOD + SEDAN_SCHEDULE)
    out = tmp_path / "a.csv"
    assert main(["maneuver", "brake", "--params", str(f), "--speed", "20", "--out", str(out)]) == 0
    out2 = tmp_path / "b.csv"
    assert main(["maneuver", "brake", "--preset", "midsize-sedan", "--speed", "20", "--out", str(out2)]) == 0
    assert out.read_text() == out2.read_text()


def test_poly_torque_curve_accepted(tmp_path, capsys):
    text = GOOD.replace('torque_curve = { rpm = [800, 2000, 4000, 6500], torque = [180, 250, 260, 200] }',
                        'torque_curve = { poly = [150.0, 0.5, -0.0007] }')
    out = tmp_path / "a.csv"
    assert main(["maneuver", "accel", "--params", str(_write(tmp_path, text)), "--duration", "5",
                 "--out", str(out)]) == 0


BAD = {
    "missing field": (GOOD.replace("mass = 1500.0\n", ""), "mass: missing field"),
    "unknown key": (GOOD + "spoiler = true\n", "spoiler: unknown key"),
    "negative mass": (GOOD.replace("mass = 1500.0", "mass = -1.0"), "mass:"),
    "lf + lr > length": (GOOD.replace("length = 4.7", "length = 2.5"), "exceeds length"),
    "empty torque curve": (GOOD.replace("rpm = [800, 2000, 4000, 6500], torque = [180, 250, 260, 200]",
                                        "rpm = [], torque = []"), "torque_curve"),
    "non-monotonic rpm": (GOOD.replace("rpm = [800, 2000, 4000, 6500]", "rpm = [800, 4000, 2000, 6500]"),
                          "strictly increasing"),
    "torque length mismatch": (GOOD.replace("torque = [180, 250, 260, 200]", "torque = [180, 250]"), "torque_curve"),
    "both curve forms": (GOOD.replace("torque = [180, 250, 260, 200]", "torque = [180, 250, 260, 200], poly = [1.0]"),
                         "either"),
    "gears not decreasing": (GOOD.replace("[3.5, 2.1, 1.4, 1.0, 0.8]", "[3.5, 1.4, 2.1]"), "gear_ratios"),
    "idle above max": (GOOD.replace("idle_rpm = 800.0", "idle_rpm = 7000.0"), "idle_rpm"),
    "wrong type": (GOOD.replace("mass = 1500.0", 'mass = "heavy"'), "mass:"),
    "not toml": ("mass = = 3", "not valid TOML"),
    "rolling resistance given as mu": (GOOD.replace("rolling_resistance = 0.012", "rolling_resistance = 0.9"),
                                       "rolling_resistance"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_parameter_file_one_line_exit_2(tmp_path, capsys, case):
    text, expected = BAD[case]
    out = tmp_path / "out.csv"
    rc = main(["maneuver", "brake", "--params", str(_write(tmp_path, text)), "--speed", "20", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1, err
    assert expected in err and "car.toml" in err
    assert not out.exists()


def test_missing_params_file_and_bad_preset(tmp_path, capsys):
    assert main(["maneuver", "brake", "--params", str(tmp_path / "nope.toml"), "--speed", "20",
                 "--out", str(tmp_path / "o.csv")]) == 2
    assert "file not found" in capsys.readouterr().err
    assert main(["presets", "show", "no-such-car"]) == 2
    assert "unknown preset" in capsys.readouterr().err


def test_cli_process_no_traceback_exit_2(tmp_path):
    f = _write(tmp_path, GOOD.replace("mass = 1500.0", "mass = -5.0"))
    proc = subprocess.run([sys.executable, "-m", "vdm_traffic.cli", "maneuver", "brake", "--params", str(f),
                           "--speed", "20", "--out", str(tmp_path / "o.csv")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o.csv").exists()


def test_set_overrides_and_their_validation(tmp_path, capsys):
    out = tmp_path / "o.csv"
    assert main(["maneuver", "brake", "--preset", "suv", "--set", "mass=-3", "--speed", "20", "--out", str(out)]) == 2
    assert "mass" in capsys.readouterr().err and not out.exists()
    assert main(["maneuver", "brake", "--preset", "suv", "--set", "tire_model=saturating", "--speed", "20",
                 "--out", str(out)]) == 0


@pytest.mark.parametrize("args", [
    ["step-steer", "--speed", "20", "--steer", "0.02"],
    ["steady-circle", "--radius", "60"],
    ["sine-steer", "--speed", "20", "--steer", "0.02", "--frequency", "1.0"],
    ["accel", "--duration", "15"],
    ["brake", "--speed", "25"],
    ["coastdown", "--speed", "25", "--to", "20"],
])
@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_every_maneuver_writes_the_table(tmp_path, capsys, args, fmt):
    out = tmp_path / f"m.{fmt}"
    assert main(["maneuver", args[0], "--preset", "compact-hatchback", *args[1:], "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"{args[0]}:" in printed
    if fmt == "parquet":
        cols = pq.read_table(out).column_names
    else:
        cols = out.read_text().splitlines()[0].replace('"', "").split(",")
    for col in ("t", "x", "y", "yaw", "vx", "vy", "yaw_rate", "ax", "ay", "throttle", "brake", "steer", "delta",
                "gear", "rpm"):
        assert col in cols
    assert list(cols) == list(COLUMNS)


def test_maneuver_input_errors(tmp_path, capsys):
    out = tmp_path / "o.csv"
    assert main(["maneuver", "step-steer", "--preset", "suv", "--speed", "20", "--out", str(out)]) == 2
    assert "--steer" in capsys.readouterr().err
    assert main(["maneuver", "brake", "--preset", "suv", "--speed", "-3", "--out", str(out)]) == 2
    assert main(["maneuver", "brake", "--preset", "suv", "--speed", "3", "--out", str(tmp_path / "o.txt")]) == 2
    assert main(["maneuver", "brake", "--speed", "3", "--out", str(out)]) == 2  # no vehicle
    assert not out.exists()
