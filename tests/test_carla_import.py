"""`vdm-traffic import-carla`: CARLA physics dumps (both schemas) to vehicle files.

Known answers come from the fixtures' own numbers (tests/carla_dumps.py: CARLA's documented
defaults on a stated geometry), worked by hand here, never from an earlier import's output.
"""

from __future__ import annotations

import copy
import json
import math
import random

import pytest

import carla_dumps as cd
from vdm_traffic.carla_dump import inverse_rotate, read_dump
from vdm_traffic.carla_import import geometry, physx_lateral_stiffness
from vdm_traffic.cli import main
from vdm_traffic.vehicle.params import load_params, load_preset
from vdm_traffic.vehicle.state import GRAVITY

WHEELBASE = cd.FRONT_X - cd.REAR_X  # 2.85 m
LF, LR = cd.FRONT_X - cd.BOX_CENTER[0], cd.BOX_CENTER[0] - cd.REAR_X  # CoG at the box centre (offset 0)
REF = load_preset("midsize-sedan")
DYN_INDEX = REF.inertia_z / (REF.mass * REF.lf * REF.lr)  # 2500 / (1500 x 1.1 x 1.6)


def _import(tmp_path, capsys, dump, supplement: str | None = None):
    src = cd.write(tmp_path, dump)
    out = tmp_path / "car.toml"
    argv = ["import-carla", str(src), "--out", str(out)]
    if supplement is not None:
        (tmp_path / "supp.toml").write_text(supplement)
        argv += ["--with", str(tmp_path / "supp.toml")]
    rc = main(argv)
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    return load_params(out), out.read_text(), cap


def _estimated_in(text: str) -> set[str]:
    line = next(ln for ln in text.splitlines() if ln.startswith("# Estimated fields: "))
    return set(line.removeprefix("# Estimated fields: ").split(", "))


def _stderr_fields(err: str) -> set[str]:
    return {ln.split()[1] for ln in err.splitlines() if ln.startswith("import-carla: ") and " = " in ln
            and not ln.startswith("import-carla: note:")}


def test_09_defaults_map_to_the_known_figures(tmp_path, capsys):
    p, text, cap = _import(tmp_path, capsys, cd.defaults_09())
    assert p.lf == pytest.approx(LF, abs=1e-6) and p.lr == pytest.approx(LR, abs=1e-6)
    assert p.lf + p.lr == pytest.approx(WHEELBASE, abs=1e-6)  # wheelbase from the world positions (cm)
    assert p.brake_torque == 4 * 1500.0  # summed over the wheels
    assert p.wheel_radius == pytest.approx(0.30)  # 30 cm
    assert (p.length, p.width, p.height) == pytest.approx(tuple(2 * e for e in cd.BOX_EXTENT))
    assert p.front_overhang == pytest.approx(cd.BOX_EXTENT[0] - cd.FRONT_X)
    assert p.max_steer_angle == 1.2  # 70 deg = 1.222 rad, clipped to the file's limit, said so
    assert "Note: max_steer_angle: CARLA's 70.0 deg" in text
    assert p.mass == 1000.0 and p.drag_coefficient == 0.3 and p.final_drive == 4.0 and p.max_rpm == 5000.0
    assert p.gear_ratios == [4.0, 2.0, 1.5, 1.1, 1.0]
    assert p.torque_curve.rpm == [0.0, 5000.0] and p.torque_curve.torque == [500.0, 500.0]
    assert p.upshift_rpm == pytest.approx(0.65 * 5000)  # up_ratio x max_rpm
    # down_ratio 0.5 x 5000 = 2500 rpm x ratio step 2 >= 3250: the gearbox would hunt -> 0.8 x 3250 / 2
    assert p.downshift_rpm == pytest.approx(0.8 * 3250 / 2) and "Note: downshift_rpm" in text
    # PhysX lateral stiffness at rest load: F_z x 17 x f(3 / 2), f(1.5) = 1.5 - 0.75 + 0.125 = 0.875
    fz_front, fz_rear = 1000 * GRAVITY * LR / WHEELBASE / 2, 1000 * GRAVITY * LF / WHEELBASE / 2
    assert p.cornering_stiffness_front == pytest.approx(fz_front * 17 * 0.875, rel=1e-6)
    assert p.cornering_stiffness_rear == pytest.approx(fz_rear * 17 * 0.875, rel=1e-6)
    assert p.inertia_z == pytest.approx(DYN_INDEX * 1000 * LF * LR, rel=1e-6)
    assert p.frontal_area == pytest.approx(0.8 * 2.0 * 1.5) and p.idle_rpm == 0.0
    estimated = {"inertia_z", "friction_coefficient", "rolling_resistance", "drivetrain_efficiency", "frontal_area",
                 "idle_rpm"}
    assert _estimated_in(text) == estimated
    assert estimated <= _stderr_fields(cap.err)  # each listed on stderr with its source
    assert {"cornering_stiffness_front", "cornering_stiffness_rear"} <= _stderr_fields(cap.err)
    assert "wrote " in cap.out and cap.err.count("\n") >= len(estimated)


def test_010_defaults_map_to_the_known_figures(tmp_path, capsys):
    p, text, cap = _import(tmp_path, capsys, cd.defaults_010())
    assert p.lf + p.lr == pytest.approx(WHEELBASE, abs=1e-6) and p.lf == pytest.approx(LF, abs=1e-6)
    assert p.torque_curve.torque == [300.0, 300.0]  # max_torque x curve / its peak (500 / 500)
    assert p.gear_ratios == [2.85, 2.02, 1.35, 1.0]  # the shipped list repeats: the decreasing run
    assert "kept the first 4 of 8" in text
    assert (p.upshift_rpm, p.downshift_rpm) == (4500.0, 2000.0)  # 2000 x 2.85/2.02 = 2822 < 4500: as given
    assert p.idle_rpm == 1.0 and p.drivetrain_efficiency == 0.9
    assert p.frontal_area == pytest.approx(1.80 * 1.40)  # drag_area 0: chassis 180 x 140 cm
    assert p.wheel_radius == pytest.approx(0.30) and p.brake_torque == 6000.0
    fz_front = 1000 * GRAVITY * LR / WHEELBASE / 2
    ref_front = REF.cornering_stiffness_front / (REF.mass * GRAVITY * REF.lr / (REF.lf + REF.lr) / 2)
    assert p.cornering_stiffness_front == pytest.approx(ref_front * fz_front, rel=1e-6)
    estimated = {"inertia_z", "friction_coefficient", "rolling_resistance", "cornering_stiffness_front",
                 "cornering_stiffness_rear"}
    assert _estimated_in(text) == estimated and estimated <= _stderr_fields(cap.err)


@pytest.mark.parametrize("drag_area, area", [(0.0, 1.80 * 1.40), (25200.0, 2.52), (2.2, 2.2)],
                         ids=["unset", "cm2 as Chaos computes it", "m2"])
def test_010_frontal_area(tmp_path, capsys, drag_area, area):
    dump = cd.defaults_010()
    dump["physics_control"]["drag_area"] = drag_area
    p, _, _ = _import(tmp_path, capsys, dump)
    assert p.frontal_area == pytest.approx(area)


def test_tutorial_wheels_of_different_radius(tmp_path, capsys):
    p, _, _ = _import(tmp_path, capsys, cd.tutorial_09())
    assert p.wheel_radius == pytest.approx((30 + 25 + 15 + 20) / 4 / 100)
    assert p.mass == 10000.0 and p.torque_curve.torque == [400.0, 600.0] and p.max_rpm == 10000.0
    assert p.lf + p.lr == pytest.approx(WHEELBASE, abs=1e-6)


def test_the_supplement_replaces_estimates_and_feeds_the_others(tmp_path, capsys):
    supp = 'name = "mkz-test"\ninertia_z = 1800.0\nfriction_coefficient = 1.0\ncornering_stiffness_front = 50000.0\n'
    p, text, cap = _import(tmp_path, capsys, cd.defaults_09(), supp)
    assert (p.name, p.inertia_z, p.friction_coefficient, p.cornering_stiffness_front) == ("mkz-test", 1800.0, 1.0,
                                                                                          50000.0)
    assert "inertia_z = 1800.0  # supplement" in text
    assert "inertia_z" not in _estimated_in(text) and "friction_coefficient" not in _stderr_fields(cap.err)
    p2, _, _ = _import(tmp_path, capsys, cd.defaults_09(), "mass = 1500.0\n")  # the estimate follows the mass
    assert p2.mass == 1500.0 and p2.inertia_z == pytest.approx(DYN_INDEX * 1500 * LF * LR, rel=1e-6)


def test_engine_drag_only_from_the_supplement(tmp_path, capsys):
    """CARLA has no closed-throttle torque curve: none is written unless the supplement gives one."""
    p, text, _ = _import(tmp_path, capsys, cd.defaults_09())
    assert p.engine_drag is None and "engine_drag" not in text
    p, text, _ = _import(tmp_path, capsys, cd.defaults_09(), "engine_drag = { rpm = [800, 4000], torque = [25.0, 45.0] }\n")
    assert (p.engine_drag.rpm, p.engine_drag.torque) == ([800.0, 4000.0], [25.0, 45.0])
    assert "# supplement" in next(ln for ln in text.splitlines() if ln.startswith("engine_drag"))


@pytest.mark.parametrize("dump", [cd.defaults_09, cd.defaults_010], ids=["0.9", "0.10"])
def test_the_imported_file_drives_a_manoeuvre(tmp_path, capsys, dump):
    _import(tmp_path, capsys, dump())
    rc = main(["maneuver", "accel", "--params", str(tmp_path / "car.toml"), "--out", str(tmp_path / "a.csv"),
               "--duration", "8"])
    out = capsys.readouterr().out
    assert rc == 0 and "time_0_100_kmh_s" in out


def test_rotation_into_the_actor_frame():
    def rotate(v, pitch, yaw, roll):  # LibCarla geom/Rotation.h RotateVector, transcribed
        cy, sy = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        cp, sp = math.cos(math.radians(pitch)), math.sin(math.radians(pitch))
        cr, sr = math.cos(math.radians(roll)), math.sin(math.radians(roll))
        x, y, z = v
        return (x * cp * cy + y * (cy * sp * sr - sy * cr) + z * (-cy * sp * cr - sy * sr),
                x * cp * sy + y * (sy * sp * sr + cy * cr) + z * (-sy * sp * cr + cy * sr),
                x * sp + y * (-cp * sr) + z * cp * cr)
    rng = random.Random(7)
    for _ in range(50):
        v, angles = [rng.uniform(-3, 3) for _ in range(3)], [rng.uniform(-180, 180) for _ in range(3)]
        assert inverse_rotate(rotate(v, *angles), *angles) == pytest.approx(v, abs=1e-9)
    # yaw 90 deg: the world +y axis is the actor's forward (x) axis
    assert inverse_rotate((0.0, 1.0, 0.0), 0.0, 90.0, 0.0) == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)


def test_physx_lateral_stiffness_closed_form():
    assert physx_lateral_stiffness(4000.0, 17.0, 2.0) == pytest.approx(4000 * 17 * 0.875)
    assert physx_lateral_stiffness(4000.0, 17.0, 1.0) == pytest.approx(4000 * 17)  # K = 3: the curve's top
    assert physx_lateral_stiffness(4000.0, 17.0, 0.5) == pytest.approx(4000 * 17)  # flat above K = 3


def test_cog_height_from_the_centre_of_mass_and_box(tmp_path):
    dump = cd.defaults_09()
    assert geometry(read_dump(cd.write(tmp_path, dump)), "d").cog_height == pytest.approx(0.75)  # box centre z
    dump["physics_control"]["center_of_mass"]["z"] = -0.2  # CARLA's offset below the body's centre
    assert geometry(read_dump(cd.write(tmp_path, dump)), "d").cog_height == pytest.approx(0.55)
    main(["import-carla", str(cd.write(tmp_path, dump)), "--out", str(tmp_path / "c.toml")])
    assert load_params(tmp_path / "c.toml").cog_height == pytest.approx(0.55)


# -- bad dumps: one line naming the file and the field, exit 2, nothing written -------------------
def _pc(dump):
    return dump["physics_control"]


def _set(path, value):
    def edit(dump):
        *parents, last = path
        node = dump
        for key in parents:
            node = node[key]
        if value is _DELETE:
            del node[last]
        else:
            node[last] = value(node[last]) if callable(value) else value
    return edit


_DELETE = object()


def _scale_positions(key, factor):
    def edit(dump):
        for w in _pc(dump)["wheels"]:
            w[key] = {c: v * factor for c, v in w[key].items()}
    return edit


BAD = {
    "missing mass": (cd.defaults_09, _set(("physics_control", "mass"), _DELETE), "physics_control.mass: missing field"),
    "radius in m": (cd.defaults_09, _set(("physics_control", "wheels", 0, "radius"), 0.30),
                    "physics_control.wheels[0].radius: 0.3 cm"),
    "positions in m": (cd.defaults_09, _scale_positions("position", 0.01),
                       "physics_control.wheels[].position: the wheels span 0.029 m"),
    "0.10 locations in cm": (cd.defaults_010, _scale_positions("location", 100.0),
                             "physics_control.wheels[0].location"),
    "lf <= 0": (cd.defaults_09, _set(("physics_control", "center_of_mass", "x"), 1.6), "lf = -0.150 m <= 0"),
    "lr <= 0": (cd.defaults_09, _set(("physics_control", "center_of_mass", "x"), -1.5), "lr = -0.100 m <= 0"),
    "unknown schema": (cd.defaults_09, lambda d: [_pc(d).pop(k) for k in ("forward_gears", "moi")],
                       "unknown CARLA schema"),
    "both schemas": (cd.defaults_09, _set(("physics_control", "max_torque"), 300.0), "unknown CARLA schema"),
    "schema mismatch": (cd.defaults_010, _set(("schema",), "0.9"), "schema: says 0.9"),
    "steer in rad": (cd.defaults_09, _set(("physics_control", "wheels", 1, "max_steer_angle"), 1.2),
                     "physics_control.wheels[1].max_steer_angle: 1.2 deg"),
    "rpm not increasing": (cd.defaults_09, _set(("physics_control", "torque_curve", 1, "x"), 0.0),
                           "physics_control.torque_curve[1].x"),
    "wheels not simulated": (cd.defaults_010, _scale_positions("location", 0.0), "tick the world"),
    "extent in cm": (cd.defaults_09, _set(("bounding_box", "extent", "x"), 245.0), "bounding_box.extent"),
    "a string for a number": (cd.defaults_09, _set(("physics_control", "mass"), "heavy"),
                              "physics_control.mass: expected a number"),
    "negative mass": (cd.defaults_09, _set(("physics_control", "mass"), -5.0), "physics_control.mass: must be > 0 kg"),
    "implausible value": (cd.defaults_09, _set(("physics_control", "drag_coefficient"), 30.0),
                          "(imported): drag_coefficient = 30 is outside the physical range"),
    "centre of mass in cm": (cd.defaults_09, _set(("physics_control", "center_of_mass", "x"), 14.5),
                             "physics_control.center_of_mass: (14.5, 0.0, 0.0) is more than 10 m"),
    "0.10 chassis in m": (cd.defaults_010, _set(("physics_control", "chassis_width"), 1.8),
                          "physics_control.chassis_width: chassis 1.8 x 140 cm"),
    "drag area unitless": (cd.defaults_010, _set(("physics_control", "drag_area"), 400.0),
                           "physics_control.drag_area: 400 is neither"),
    "no transform": (cd.defaults_09, _set(("transform",), _DELETE), "transform: missing field"),
    "no wheels": (cd.defaults_010, _set(("physics_control", "wheels"), []), "physics_control.wheels: expected a "),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_dump(tmp_path, capsys, case):
    make, edit, fragment = BAD[case]
    dump = copy.deepcopy(make())
    edit(dump)
    _expect_refused(tmp_path, capsys, ["import-carla", str(cd.write(tmp_path, dump))], "dump.json", fragment)


@pytest.mark.parametrize("case", ["invalid json", "a list", "not found", "unknown supplement key",
                                  "bad supplement value", "supplement breaks a model check", "out not toml"])
def test_bad_files(tmp_path, capsys, case):
    good = str(cd.write(tmp_path, cd.defaults_09()))
    bad = tmp_path / "bad.json"
    argv, name, fragment = {
        "invalid json": (["import-carla", str(bad)], "bad.json", "not valid JSON"),
        "a list": (["import-carla", str(bad)], "bad.json", "expected a JSON object"),
        "not found": (["import-carla", str(tmp_path / "none.json")], "none.json", "CARLA dump not found"),
        "unknown supplement key": (["import-carla", good, "--with", str(tmp_path / "s.toml")], "s.toml",
                                   "inertia: unknown key (did you mean 'inertia_z'?)"),
        "bad supplement value": (["import-carla", good, "--with", str(tmp_path / "s2.toml")], "s2.toml",
                                 "inertia_z:"),
        "supplement breaks a model check": (["import-carla", good, "--with", str(tmp_path / "s3.toml")], "s3.toml",
                                            "lf + lr + front_overhang"),
        "out not toml": (["import-carla", good], "car.txt", "ending in .toml"),
    }[case]
    bad.write_text("{not json" if case == "invalid json" else "[1, 2]")
    (tmp_path / "s.toml").write_text("inertia = 2000.0\n")
    (tmp_path / "s2.toml").write_text("inertia_z = -1.0\n")
    (tmp_path / "s3.toml").write_text("front_overhang = 3.0\n")  # 1.45 + 1.40 + 3.0 m > 4.9 m
    out = tmp_path / ("car.txt" if case == "out not toml" else "car.toml")
    _expect_refused(tmp_path, capsys, argv, name, fragment, out)


def _expect_refused(tmp_path, capsys, argv, name, fragment, out=None):
    out = out or tmp_path / "car.toml"
    out.write_text("old = 1\n")  # an earlier file stays as it was
    before = sorted(p.name for p in tmp_path.iterdir())
    rc = main(argv + ["--out", str(out)] if "--out" not in argv else argv)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert name in lines[0] and fragment in lines[0], lines[0]
    assert out.read_text() == "old = 1\n" and sorted(p.name for p in tmp_path.iterdir()) == before


# -- tools/carla_dump_physics.py: what it writes is what the importer reads ------------------------
def _carla_like(value):
    """The fixture's JSON as objects with attributes, the way the carla package hands them out."""
    from types import SimpleNamespace

    if isinstance(value, dict):
        return SimpleNamespace(**{k: _carla_like(v) for k, v in value.items()})
    if isinstance(value, list):
        return [_carla_like(v) for v in value]
    return value


@pytest.mark.parametrize("dump", [cd.defaults_09, cd.defaults_010], ids=["0.9", "0.10"])
def test_the_dump_tool_writes_what_the_importer_reads(tmp_path, capsys, dump):
    import importlib.util
    from types import SimpleNamespace

    from cosim_helpers import ROOT

    spec = importlib.util.spec_from_file_location("carla_dump_physics", ROOT / "tools" / "carla_dump_physics.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    d = dump()
    tf = _carla_like(d["transform"])
    vehicle = SimpleNamespace(get_physics_control=lambda: _carla_like(d["physics_control"]),
                              get_transform=lambda: tf, bounding_box=_carla_like(d["bounding_box"]))
    assert tool._wheels_placed(vehicle.get_physics_control())
    written = tmp_path / "tool.json"
    tool.write_atomic(str(written), {"blueprint": d["blueprint"], **tool.snapshot(vehicle)})
    assert json.loads(written.read_text())["schema"] == d["schema"]
    main(["import-carla", str(written), "--out", str(tmp_path / "tool.toml")])
    expected, _, _ = _import(tmp_path, capsys, d)
    assert load_params(tmp_path / "tool.toml") == expected
