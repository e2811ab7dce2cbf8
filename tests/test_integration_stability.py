"""Stability and step-size independence of the integrator; property tests over parameter ranges."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import vehicle
from vdm_traffic.vehicle.model import step
from vdm_traffic.vehicle.params import load_preset, with_overrides
from vdm_traffic.vehicle.state import Controls, Road, VehicleState, compile_params, without_engine_drag


PACEJKA_SET = load_preset("midsize-sedan-pacejka").pacejka.model_dump()


def _run(mp, v0, controls, dt, duration, road=Road()):
    s = VehicleState(0.0, 0.0, 0.0, v0, 0.0, 0.0, 0)
    for _ in range(int(round(duration / dt))):
        s, f = step(s, controls, mp, road, dt)
    return s, f


def _assert_sane(s, v0):
    """Finite, never backwards, no faster than the start or any car's top speed, no spin-up."""
    assert all(math.isfinite(v) for v in s[:6]), s
    assert 0.0 <= s.vx <= max(v0, 75.0) + 1.0
    assert abs(s.yaw_rate) < 10.0 and abs(s.vy) < 50.0


@pytest.mark.parametrize("dt", [0.01, 0.1, 0.5, 1.0])
@pytest.mark.parametrize("v0", [0.0, 0.5, 2.0, 5.0, 10.0, 20.0, 40.0])
@pytest.mark.parametrize("steer", [-1.0, 1.0])
def test_finite_and_bounded_full_steer(sedan_mp, dt, v0, steer):
    for controls in (Controls(0.0, 0.0, steer), Controls(1.0, 0.0, steer), Controls(0.0, 1.0, steer)):
        s, _ = _run(sedan_mp, v0, controls, dt, 10.0)
        _assert_sane(s, v0)


def test_outer_step_does_not_change_the_physics(sedan_mp):
    """Same controls, outer steps 0.01-1 s: identical substeps, identical state (to rounding)."""
    controls = Controls(0.6, 0.0, 0.1)
    ref, _ = _run(sedan_mp, 5.0, controls, 0.01, 4.0)
    for dt in (0.1, 0.5, 1.0):
        s, _ = _run(sedan_mp, 5.0, controls, dt, 4.0)
        np.testing.assert_allclose(s[:6], ref[:6], rtol=1e-9, atol=1e-9)


def test_substep_size_converges(sedan_mp):
    """A different substep size (7.5 ms vs 10 ms) changes the state only by integration error."""
    controls = Controls(0.6, 0.0, 0.1)
    a, _ = _run(sedan_mp, 5.0, controls, 0.015, 3.0)  # 2 substeps of 7.5 ms
    b, _ = _run(sedan_mp, 5.0, controls, 0.01, 3.0)
    assert math.hypot(a.x - b.x, a.y - b.y) < 0.01 * math.hypot(b.x, b.y)
    assert a.yaw_rate == pytest.approx(b.yaw_rate, rel=0.01)


@pytest.mark.filterwarnings("ignore:.*saturation slip angle")  # random stiffness and load: the check warns
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    mass=st.floats(700.0, 3500.0),
    lf=st.floats(0.8, 1.7),
    lr=st.floats(0.8, 1.9),
    inertia_factor=st.floats(0.7, 1.3),
    cf=st.floats(15000.0, 150000.0),
    cr=st.floats(15000.0, 150000.0),
    v0=st.floats(0.0, 40.0),
    steer=st.floats(-1.0, 1.0),
    throttle=st.floats(0.0, 1.0),
    dt=st.sampled_from([0.01, 0.1, 0.5, 1.0]),
    tires=st.sampled_from(["linear", "saturating", "fiala", "pacejka"]),
)
def test_property_finite_bounded_over_parameter_ranges(mass, lf, lr, inertia_factor, cf, cr, v0, steer, throttle,
                                                        dt, tires):
    p = with_overrides(load_preset("midsize-sedan"), dict(pacejka=PACEJKA_SET,
        mass=mass, lf=lf, lr=lr, inertia_z=mass * lf * lr * inertia_factor, cornering_stiffness_front=cf,
        cornering_stiffness_rear=cr, length=lf + lr + 1.8, tire_model=tires))
    s, f = _run(compile_params(p), v0, Controls(throttle, 0.0, steer), dt, 6.0)
    _assert_sane(s, v0)
    assert all(math.isfinite(v) for v in f)


def test_saturating_tires_cap_lateral_acceleration():
    """Friction-limited tires: lateral acceleration never exceeds mu g; the linear model exceeds it."""
    from vdm_traffic.maneuvers import _speed_holder, _start, simulate
    for tires, bound in (("saturating", True), ("linear", False)):
        mp = vehicle(tire_model=tires, friction_coefficient=0.4)
        pedals = _speed_holder(20.0, mp, Road(), 0.01)
        tab = simulate(mp, _start(20.0, mp), lambda t, s: Controls(*pedals(s), 0.15), 5.0, 0.01)
        peak = float(np.max(np.abs(tab["ay"])))
        if bound:
            assert peak <= 0.4 * 9.80665 * 1.01
            assert np.all(np.abs(tab["f_yf"]) <= 0.4 * 1500 * 9.80665 * 1.6 / 2.7 + 1e-6)
        else:
            assert peak > 0.4 * 9.80665 * 1.5


@pytest.fixture(scope="module", params=["fiala", "pacejka"])
def nonlinear_mp(request):
    return compile_params(with_overrides(load_preset("midsize-sedan-pacejka"), {"tire_model": request.param}))


@pytest.mark.parametrize("dt", [0.01, 0.1, 1.0])
@pytest.mark.parametrize("v0", [0.0, 0.5, 2.0, 10.0, 40.0])
def test_nonlinear_tires_finite_and_bounded_full_steer(nonlinear_mp, dt, v0):
    """Full steer (far beyond the peak slip: the axles slide) with coast, full throttle, full brake."""
    for steer in (-1.0, 1.0):
        for controls in (Controls(0.0, 0.0, steer), Controls(1.0, 0.0, steer), Controls(0.0, 1.0, steer)):
            s, f = _run(nonlinear_mp, v0, controls, dt, 10.0)
            _assert_sane(s, v0)
            assert all(math.isfinite(v) for v in f)


def test_nonlinear_tires_outer_step_and_substep_independent(nonlinear_mp):
    # in neutral: at this point (a_y ~10 m/s^2, past the peak) the pacejka hold's lag amplifies the
    # drive force's share of the combined slip; the tolerance below is for the tire integration alone
    nonlinear_mp = without_engine_drag(nonlinear_mp)
    controls = Controls(0.6, 0.0, 0.3)
    ref, _ = _run(nonlinear_mp, 5.0, controls, 0.01, 4.0)
    if nonlinear_mp.tire_code == 3.0:  # pacejka holds its slow part over 0.1 s blocks (integrate.HOLD_TIME):
        fine = ref  # multiples of 0.1 s agree exactly, 0.01 s steps (refreshed every substep) to its lag
        ref, _ = _run(nonlinear_mp, 5.0, controls, 0.1, 4.0)
        assert math.hypot(fine.x - ref.x, fine.y - ref.y) < 0.002 * math.hypot(ref.x, ref.y)
        assert fine.yaw_rate == pytest.approx(ref.yaw_rate, rel=0.002)
    for dt in (0.1, 1.0):
        s, _ = _run(nonlinear_mp, 5.0, controls, dt, 4.0)
        np.testing.assert_allclose(s[:6], ref[:6], rtol=1e-9, atol=1e-9)
    a, _ = _run(nonlinear_mp, 5.0, controls, 0.015, 3.0)  # 7.5 ms substeps
    b, _ = _run(nonlinear_mp, 5.0, controls, 0.01, 3.0)
    assert math.hypot(a.x - b.x, a.y - b.y) < 0.01 * math.hypot(b.x, b.y)
    assert a.yaw_rate == pytest.approx(b.yaw_rate, rel=0.01)


def test_local_slope_jacobian_matches_finite_differences(nonlinear_mp):
    """The implicit step's J = d(v_y', r')/d(v_y, r) uses the tires' local slopes (floored at 0):
    in the rising part of the curves it equals the finite-difference Jacobian of the rates."""
    from vdm_traffic.vehicle.dynamics import derivatives, lateral_jacobian
    c = Controls(0.2, 0.0, 0.08)  # moderate slip, below the peak
    s = VehicleState(0.0, 0.0, 0.0, 15.0, 0.2, 0.15, 2)
    j = lateral_jacobian(s, c, nonlinear_mp)
    h = 1e-6
    num = []
    for dv, dr in ((h, 0.0), (0.0, h)):
        plus = derivatives(s._replace(vy=s.vy + dv, yaw_rate=s.yaw_rate + dr), c, nonlinear_mp)[0]
        minus = derivatives(s._replace(vy=s.vy - dv, yaw_rate=s.yaw_rate - dr), c, nonlinear_mp)[0]
        num.append(((plus.vy - minus.vy) / (2 * h), (plus.yaw_rate - minus.yaw_rate) / (2 * h)))
    (j11, j21), (j12, j22) = num
    # pacejka: the slope neglects d G_yk / d alpha (kappa ~ 0 here, so G_yk ~ 1)
    np.testing.assert_allclose(j, (j11, j12, j21, j22), rtol=0.02)


def test_linear_jacobian_would_be_wrong_beyond_the_peak(nonlinear_mp):
    """Sliding front axle: the local slope is ~0, the linear one is C_f; the scheme uses the former."""
    from vdm_traffic.vehicle.dynamics import lateral_jacobian
    s = VehicleState(0.0, 0.0, 0.0, 15.0, 0.0, 0.0, 2)
    j11_slide = lateral_jacobian(s, Controls(0.0, 0.0, 1.0), nonlinear_mp)[0]
    j11_straight = lateral_jacobian(s, Controls(0.0, 0.0, 0.0), nonlinear_mp)[0]
    linear = -(nonlinear_mp.c_front + nonlinear_mp.c_rear) / (nonlinear_mp.mass * 15.0)
    assert j11_straight == pytest.approx(linear, rel=0.03)
    assert abs(j11_slide) < 0.6 * abs(linear)
