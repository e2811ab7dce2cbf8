"""The C control period (`driver/cdrive.py`) equals `driver.drive` bit for bit; what it hands back to the Python.

Bit for bit as in tests/test_ckernel.py: every field of the Actuation (controls, memory, offset) has
the same type and, for floats, the same float.hex; an input on which the Python raises raises the
same exception type through the C (which hands it to the Python). The whole-run identity is in
tests/test_ckernel.py (`test_cosimulation_rows_are_identical_with_either_kernel`, both kernels).
"""

from __future__ import annotations

import math
import random
import warnings
from collections import deque

import pytest

from test_ckernel import fresh, needs_cc  # noqa: F401 (a fixture)
from vdm_traffic.driver import cdrive
from vdm_traffic.driver.driver import DriverConfig, DriverMemory, LaneChange, drive, drive_settings
from vdm_traffic.driver.path import LanePath
from vdm_traffic.driver.reference import drive_path
from vdm_traffic.errors import InputError
from vdm_traffic.vehicle import kernels
from vdm_traffic.vehicle.inverse import understeer_gradient
from vdm_traffic.vehicle.params import load_preset
from vdm_traffic.vehicle.state import Road, VehicleState, compile_params

PRESETS = ("midsize-sedan", "suv", "city-car", "electric-sedan")
MP = {name: compile_params(load_preset(name)) for name in PRESETS}
CONFIGS = (DriverConfig(), DriverConfig(reaction_delay=0.0, accel_filter_time=0.0),
           DriverConfig(longitudinal={"max_jerk": None, "pedal_band": 0.0, "coast_band": 0.0}))
SETTINGS = {(n, i): drive_settings(cfg, mp, understeer_gradient(mp)) for n, mp in MP.items()
            for i, cfg in enumerate(CONFIGS)}


def _polyline(rng: random.Random) -> list[tuple[float, float]]:
    """A lane drawn as a user's net might: straight legs, kinks of up to 20 degrees, an arc, odd spacing."""
    x, y, heading = rng.uniform(-500, 500), rng.uniform(-500, 500), rng.uniform(-math.pi, math.pi)
    pts = [(x, y)]
    for _ in range(rng.randint(3, 12)):
        heading += math.radians(rng.choice([0.0, rng.uniform(-20, 20), rng.uniform(-3, 3)]))
        leg = rng.choice([2.0, 25.0, rng.uniform(5.0, 80.0)])
        x, y = x + leg * math.cos(heading), y + leg * math.sin(heading)
        pts.append((x, y))
    return pts


def _path(rng: random.Random):
    raw = LanePath(["l"], _polyline(rng), [0.0])
    return raw, drive_path(raw, [0.6], longest=rng.choice([30.0, 80.0, 133.0]))


def _case(rng: random.Random, path) -> tuple:
    """drive()'s 15 arguments as the co-simulation passes them, around a point of `path`."""
    name = rng.choice(PRESETS)
    mp, settings = MP[name], SETTINGS[(name, rng.randrange(len(CONFIGS)))]
    s = rng.uniform(path.s[0] - 5.0, path.s[-1] + 5.0)
    x, y = path.point(min(max(s, path.s[0]), path.s[-1]))
    heading = path.heading(s)
    vx = rng.choice([0.0, 0.05, 0.5, 1.0, 4.9, 5.0, rng.uniform(0.0, 40.0), rng.uniform(0.0, 40.0)])
    state = VehicleState(x + rng.uniform(-1.5, 1.5), y + rng.uniform(-1.5, 1.5),
                         heading + rng.choice([0.0, rng.uniform(-0.3, 0.3), 2 * math.pi]), vx,
                         rng.uniform(-0.3, 0.3), rng.choice([0.0, rng.uniform(-0.5, 0.5)]),
                         rng.randint(0, len(mp.ratios) - 1))
    memory = DriverMemory(
        lon_integral=rng.choice([0.0, rng.uniform(-3, 3)]), lat_integral=rng.choice([0.0, rng.uniform(-2, 2)]),
        throttle=rng.choice([0.0, rng.random()]), brake=rng.choice([0.0, 0.0, rng.random()]),
        steer=rng.uniform(-1, 1) * rng.choice([0.01, 1.0]), hint=rng.randint(-3, len(path.xs) + 3),
        s=s - rng.uniform(0.0, 4.0), accel=rng.uniform(-6, 3), v_intent=rng.uniform(0, 30),
        braking=rng.random() < 0.4, accel_ff=rng.choice([0.0, rng.uniform(-4, 3)]),
        curve_limited=rng.random() < 0.3, wish=rng.choice([0, 1, -1]), lc_from=rng.choice(["", "a_0"]))
    dt = rng.choice([0.1, 0.05, 0.02])
    v_target = rng.choice([vx, vx + rng.uniform(-1, 1), vx + rng.uniform(-8, 4), 0.0, 0.05])
    road = Road(rng.choice([0.0, rng.uniform(-0.1, 0.1)]), rng.choice([0.0, 0.05]), 0.0)
    return (rng.uniform(0, 300), state, v_target, rng.choice([dt, 0.5, 0.0]), path, memory, mp, road, None,
            understeer_gradient(mp), dt, None, rng.random() < 0.2, settings, rng.random() < 0.2)


def bits(result):
    """(type, value) of every field (floats by their hex, -0.0 told from 0.0), nested tuples flattened."""
    if isinstance(result, tuple):
        return (type(result), *(bits(v) for v in result))
    return (type(result), float.hex(result) if isinstance(result, float) else result)


def outcome(call, *args, **kwargs):
    try:
        return bits(call(*args, **kwargs))
    except Exception as err:  # the same exception type through the C as from the Python
        return type(err)


@pytest.fixture(scope="module")
def c_drive():
    return cdrive.c_drive()


@needs_cc
def test_c_drive_is_bit_identical_to_drive(c_drive):
    rng = random.Random(8)
    raised = 0
    for _ in range(60):
        _, path = _path(rng)
        for _ in range(50):
            args = _case(rng, path)
            expected = outcome(drive, *args)
            raised += isinstance(expected, type)
            assert outcome(c_drive, *args) == expected, args[1:8]
    assert raised < 30  # the inputs are the co-simulation's, not mostly errors


@needs_cc
def test_inputs_python_rejects_raise_alike(c_drive):
    rng = random.Random(3)
    _, path = _path(rng)
    args = list(_case(rng, path))
    args[1], args[2] = args[1]._replace(vx=12.0), 12.0  # moving: not the standstill hold, which reads no more
    nan_s = [*args[:5], args[5]._replace(s=math.nan), *args[6:]]  # int(nan) in node_hint
    inf_yaw = [args[0], args[1]._replace(yaw=math.inf), *args[2:]]  # math.cos(inf)
    no_gear = [args[0], args[1]._replace(gear=40), *args[2:]]  # ratios[40]
    on_grade = [*args[:7], Road(math.inf, 0.0, 0.0), *args[8:]]  # math.cos(inf)
    for case, error in ((nan_s, ValueError), (inf_yaw, ValueError), (no_gear, IndexError), (on_grade, ValueError)):
        assert outcome(drive, *case) is error
        assert outcome(c_drive, *case) is error


@needs_cc
def test_cases_the_c_does_not_take_are_the_pythons(c_drive, monkeypatch):
    """A lane change, a reaction delay, no hint, a centreline path, no settings, keywords: the Python drive()."""
    rng = random.Random(5)
    raw, path = _path(rng)
    args = _case(rng, path)
    change = LaneChange(start_s=args[5].s - 3.0, length=40.0, initial_offset=-3.2)
    cases = [
        (args[:5] + (args[5]._replace(lane_change=change),) + args[6:], {}),
        (args[:11] + (deque([], maxlen=3),) + args[12:], {}),
        (args[:5] + (args[5]._replace(hint=None),) + args[6:], {}),
        (args[:4] + (raw,) + args[5:], {}),
        (args[:13] + (None,) + args[14:], {}),
        (args[:11], {"follow_rate": args[12], "settings": args[13], "coast": args[14]}),
    ]
    handed = []
    monkeypatch.setattr(cdrive, "drive", lambda *a, **k: handed.append(1) or drive(*a, **k))
    counted = cdrive.c_drive()  # bound to the counting drive
    try:
        for case, kwargs in cases:
            expected = outcome(drive, *[deque(a) if isinstance(a, deque) else a for a in case], **kwargs)
            assert outcome(counted, *case, **kwargs) == expected
        assert len(handed) == len(cases)
        assert outcome(counted, *args) == outcome(drive, *args) and len(handed) == len(cases)  # the common case: C
    finally:
        monkeypatch.undo()
        cdrive.c_drive()  # bound to drive again


@needs_cc
def test_auto_picks_the_c_drive_and_python_never_compiles(fresh, monkeypatch):
    assert cdrive.control_function() is not drive
    monkeypatch.setenv("VDM_TRAFFIC_KERNEL", "python")
    monkeypatch.setenv("CC", "false")
    assert cdrive.control_function() is drive


def test_a_failing_compiler_falls_back_to_drive_with_one_warning(fresh, monkeypatch):
    monkeypatch.setenv("CC", "false")
    monkeypatch.setattr(cdrive, "load_extension", lambda source: (_ for _ in ()).throw(
        kernels.BuildError("the C compiler 'false' failed (exit 1): no output")))
    with pytest.warns(RuntimeWarning, match=r"C driver kernel is unavailable \(the C compiler 'false' failed"):
        assert cdrive.control_function() is drive
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # one warning per process
        assert cdrive.control_function() is drive
    monkeypatch.setenv("VDM_TRAFFIC_KERNEL", "c")
    with pytest.raises(InputError, match="VDM_TRAFFIC_KERNEL=c: the C driver kernel cannot be built: the C compiler"):
        cdrive.control_function()
