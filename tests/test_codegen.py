"""The generated Python float kernel equals the generic physics it is traced from, bit for bit
(the C kernel emitted from the same trace equals the Python one: tests/test_ckernel.py)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings, strategies as st

from vdm_traffic.vehicle import kernels
from vdm_traffic.vehicle.backend import FloatOps
from vdm_traffic.vehicle.codegen import Sym, TraceOps, compile_kernel
from vdm_traffic.vehicle.kernels import float_kernel
from vdm_traffic.vehicle.integrate import step_generic, substeps
from vdm_traffic.vehicle.model import step, stepper
from vdm_traffic.vehicle.params import RPM_TO_RAD_S, load_preset, preset_names, with_overrides
from vdm_traffic.vehicle.state import Controls, Road, VehicleState, compile_params

PACEJKA_SET = load_preset("midsize-sedan-pacejka").pacejka.model_dump()
VEHICLES = {
    (name, tires): compile_params(with_overrides(load_preset(name), {"tire_model": tires, "pacejka": PACEJKA_SET}))
    for name in preset_names() for tires in ("linear", "saturating", "fiala", "pacejka")
}
# Ackermann steering, a high centre of gravity (large load transfer)
VEHICLES[("sedan-ackermann", "fiala")] = compile_params(with_overrides(load_preset("midsize-sedan"), {
    "tire_model": "fiala", "steering": "ackermann", "cog_height": 0.9}))
VEHICLES[("pacejka-ackermann", "pacejka")] = compile_params(with_overrides(load_preset("midsize-sedan-pacejka"), {
    "steering": "ackermann", "track_width": 1.6}))
# a quadratic torque curve (tabulated at 257 points) exercises a long table lookup
VEHICLES[("poly", "linear")] = compile_params(
    with_overrides(load_preset("midsize-sedan"), {"torque_curve": {"poly": [120.0, 0.9, -0.0012]}}))

# shift schedules other than the presets': eager economy shifts and an early kickdown band; no kickdown
VEHICLES[("sedan-eager-schedule", "linear")] = compile_params(with_overrides(load_preset("midsize-sedan"), {
    "upshift_rpm_light": 1800.0, "downshift_rpm_light": 1000.0, "shift_load_throttle": 0.3, "kickdown_throttle": 0.6}))
VEHICLES[("suv-no-kickdown", "saturating")] = compile_params(with_overrides(load_preset("suv"), {
    "tire_model": "saturating", "downshift_rpm": 1000.0, "downshift_rpm_light": 1000.0}))

speeds = st.one_of(st.just(0.0), st.floats(0.0, 0.5), st.floats(0.0, 50.0))
# throttle levels of the schedule: closed, light, the load knee, the kickdown band, full
throttles = st.one_of(st.sampled_from([0.0, 0.15, 0.3, 0.5, 0.8, 0.9, 0.95, 1.0]), st.floats(0.0, 1.0))
_PYTHON_KERNELS: dict = {}


def python_kernel(vehicle, kinematic, packed=False):
    """The Python kernel itself (`float_kernel` may select the C one)."""
    key = (vehicle, kinematic, packed)
    if key not in _PYTHON_KERNELS:
        _PYTHON_KERNELS[key] = compile_kernel(VEHICLES[vehicle], kinematic, packed)
    return _PYTHON_KERNELS[key]


@settings(max_examples=400, deadline=None)
@given(
    vehicle=st.sampled_from(sorted(VEHICLES)),
    kinematic=st.booleans(),
    pose=st.tuples(st.floats(-1e5, 1e5), st.floats(-1e5, 1e5), st.floats(-7.0, 7.0)),
    vx=speeds,
    lateral=st.tuples(st.floats(-3.0, 3.0), st.floats(-1.5, 1.5)),
    gear=st.integers(0, 9),
    controls=st.tuples(throttles, st.one_of(st.just(0.0), st.floats(0.0, 1.0)), st.floats(-1.0, 1.0)),
    road=st.tuples(st.floats(-0.15, 0.15), st.floats(-0.1, 0.1), st.sampled_from([0.0, 0.3, 1.0])),
    dt=st.sampled_from([0.01, 0.02, 0.1, 0.25, 1.0]),
)
def test_kernel_is_bit_identical_to_generic_floats(vehicle, kinematic, pose, vx, lateral, gear, controls, road, dt):
    mp = VEHICLES[vehicle]
    state = VehicleState(*pose, vx, *lateral, min(gear, mp.top_gear))
    c, r = Controls(*controls), Road(*road)
    n = substeps(dt)
    fast = step(state, c, mp, r, dt, kinematic=kinematic)
    reference = step_generic(state, c, mp, r, n, dt / n, kinematic, FloatOps)
    assert type(fast[0]) is VehicleState and type(fast[1]) is type(reference[1])
    assert tuple(fast[0]) == tuple(reference[0])  # exact: the same operations in the same order
    assert tuple(fast[1]) == tuple(reference[1])
    packed = stepper(mp, dt, kinematic=kinematic)(state, c, r)  # the kernel taking the tuples as they are
    assert type(packed[0]) is VehicleState and tuple(packed[0]) == tuple(reference[0])
    assert tuple(packed[1]) == tuple(reference[1])
    for python in (python_kernel(vehicle, kinematic)(*state, *c, *r, n, dt / n),
                   python_kernel(vehicle, kinematic, packed=True)(n, dt / n, state, c, r)):
        assert type(python[0]) is VehicleState and tuple(python[0]) == tuple(reference[0])
        assert tuple(python[1]) == tuple(reference[1])


@settings(max_examples=400, deadline=None)
@given(
    vehicle=st.sampled_from(sorted(VEHICLES)),
    kinematic=st.booleans(),
    gear=st.integers(0, 9),
    rpm=st.floats(500.0, 7000.0),  # engine speed in that gear: around every shift threshold of the presets
    throttle=throttles,
    brake=st.one_of(st.just(0.0), st.floats(0.0, 1.0)),
    grade=st.floats(-0.1, 0.1),
    dt=st.sampled_from([0.01, 0.1, 0.5]),
)
def test_kernel_is_bit_identical_through_the_shift_schedule(vehicle, kinematic, gear, rpm, throttle, brake, grade, dt):
    mp = VEHICLES[vehicle]
    gear = min(gear, mp.top_gear)
    state = VehicleState(0.0, 0.0, 0.0, rpm * RPM_TO_RAD_S * mp.wheel_radius / mp.ratios[gear], 0.0, 0.0, gear)
    c, r = Controls(throttle, brake, 0.05), Road(grade)
    n = substeps(dt)
    fast = step(state, c, mp, r, dt, kinematic=kinematic)
    reference = step_generic(state, c, mp, r, n, dt / n, kinematic, FloatOps)
    assert tuple(fast[0]) == tuple(reference[0]) and tuple(fast[1]) == tuple(reference[1])
    python = python_kernel(vehicle, kinematic)(*state, *c, *r, n, dt / n)
    assert tuple(python[0]) == tuple(reference[0]) and tuple(python[1]) == tuple(reference[1])
    assert abs(fast[0].gear - gear) <= n  # one gear change per substep at most


def test_single_substep_runs_the_peeled_step_only(sedan_mp):
    state = VehicleState(1.0, 2.0, 0.3, 12.0, 0.1, 0.05, 2)
    c, r = Controls(0.4, 0.0, 0.1), Road(0.02, 0.01)
    assert tuple(step(state, c, sedan_mp, r, 0.005)[0]) == tuple(step_generic(state, c, sedan_mp, r, 1, 0.005,
                                                                                False, FloatOps)[0])


def test_parameters_fold_into_constants(sedan_mp):
    source = compile_kernel(sedan_mp).source
    assert "for _ in range(n - 1):" in source
    # m g appears as one folded number (1500 kg * 9.80665), not as a product computed per call
    assert repr(1500.0 * 9.80665) in source
    assert "mass" not in source and "params" not in source


def test_kernels_are_cached_per_vehicle_and_mode(sedan_mp):
    assert float_kernel(sedan_mp) is float_kernel(sedan_mp)
    assert float_kernel(sedan_mp, kinematic=True) is not float_kernel(sedan_mp)
    other = sedan_mp._replace(mass=1600.0)
    assert float_kernel(other) is not float_kernel(sedan_mp)
    # an equal vehicle compiled again (a new run of the same preset) shares the kernel
    same = compile_params(load_preset("midsize-sedan"))
    assert same is not sedan_mp and float_kernel(same) is float_kernel(sedan_mp)


def test_caches_are_bounded(monkeypatch, sedan_mp):
    monkeypatch.setattr(kernels, "CACHE_SIZE", 3)
    monkeypatch.setattr(kernels, "_BY_ID", ({}, {}))
    monkeypatch.setattr(kernels, "_BY_VALUE", {})
    monkeypatch.setenv("VDM_TRAFFIC_KERNEL", "python")  # (five compiles otherwise)
    variants = [sedan_mp._replace(mass=1000.0 + i) for i in range(5)]
    built = [float_kernel(mp) for mp in variants]
    assert len(kernels._BY_ID[0]) == 3 and len(kernels._BY_VALUE) == 3
    assert float_kernel(variants[-1]) is built[-1]


def test_tracing_refuses_python_branches_on_traced_values():
    x = Sym("input", name="x", varying=True)
    with pytest.raises(TypeError, match="branches on a traced value"):
        if x > 0.0:
            pass
    with pytest.raises(TypeError):
        _ = x == 1.0


def test_trace_ops_fold_constants_and_record_symbols():
    assert TraceOps.tanh(0.5) == math.tanh(0.5)
    assert TraceOps.minimum(2.0, 3.0) == 2.0
    x = Sym("input", name="x")
    assert isinstance(TraceOps.minimum(x, 3.0), Sym)
    assert isinstance(2.0 * x + 1.0, Sym)


def test_kinematic_kernel_matches_kinematic_generic(sedan_mp):
    state = VehicleState(0.0, 0.0, 0.0, 8.0, 0.0, 0.0, 1)
    c = Controls(0.2, 0.0, 0.3)
    fast = compile_kernel(sedan_mp, kinematic=True)(*state, *c, *Road(), 10, 0.01)
    reference = step_generic(state, c, sedan_mp, Road(), 10, 0.01, True, FloatOps)
    assert tuple(fast[0]) == tuple(reference[0])
    # kinematic bicycle at 8 m/s: the yaw rate relaxes towards v tan(delta) / L
    assert fast[0].yaw_rate > 0.0


def test_stepper_equals_step(sedan_mp):
    state, c, r = VehicleState(0.0, 0.0, 0.1, 15.0, 0.0, 0.0, 2), Controls(0.5, 0.0, -0.2), Road(0.03, 0.0)
    step_one = stepper(sedan_mp, 0.1, 0.02)
    a = b = state
    for _ in range(20):
        a, fa = step(a, c, sedan_mp, r, 0.1, 0.02)
        b, fb = step_one(b, c, r)
    assert tuple(a) == tuple(b) and tuple(fa) == tuple(fb)
