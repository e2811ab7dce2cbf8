"""Engine torque curve forms, clamping, fuel cut, automatic gearbox."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vdm_traffic import maneuvers
from vdm_traffic.vehicle.backend import ArrayOps, FloatOps
from vdm_traffic.vehicle.dynamics import full_load_torque, max_drive_force
from vdm_traffic.vehicle.params import TorqueCurve, load_preset, with_overrides
from vdm_traffic.vehicle.state import compile_params

RPM = 2 * math.pi / 60


def test_table_curve_interpolates_and_clamps(sedan_mp):
    for rpm, torque in ((800, 180), (2000, 250), (3000, 255), (4000, 260), (6500, 200), (400, 180)):
        assert full_load_torque(rpm * RPM, sedan_mp, FloatOps) == pytest.approx(torque)
    assert full_load_torque(7000 * RPM, sedan_mp, FloatOps) == 0.0  # fuel cut above max rpm
    ws = np.linspace(0, 7000 * RPM, 50)
    np.testing.assert_allclose(full_load_torque(ws, sedan_mp, ArrayOps),
                               [full_load_torque(float(w), sedan_mp, FloatOps) for w in ws])


def test_poly_curve_matches_formula():
    p = with_overrides(load_preset("midsize-sedan"), {"torque_curve": {"poly": [120.0, 0.6, -0.0008]}})
    mp = compile_params(p)
    for w in np.linspace(800 * RPM, 6400 * RPM, 37):
        assert full_load_torque(float(w), mp, FloatOps) == pytest.approx(120 + 0.6 * w - 0.0008 * w * w, rel=1e-5)
    assert full_load_torque(100.0 * RPM, mp, FloatOps) == pytest.approx(TorqueCurve(poly=[120, 0.6, -0.0008]).at_rad_s(800 * RPM))


def test_drive_force_formula(sedan_mp):
    v, gear = 20.0, 2
    ratio = 1.4 * 3.9
    omega = ratio * v / 0.33
    expected = 0.9 * ratio / 0.33 * np.interp(omega / RPM, [800, 2000, 4000, 6500], [180, 250, 260, 200])
    assert max_drive_force(v, gear, sedan_mp, FloatOps) == pytest.approx(expected)


def test_gearbox_upshifts_in_order_near_the_threshold(sedan_mp):
    res = maneuvers.accel(sedan_mp, duration=40.0)
    shifts = res.summary["shifts"]
    assert [s["to_gear"] for s in shifts] == [2, 3, 4, 5]
    for s in shifts:
        assert s["rpm_before"] == pytest.approx(0.92 * 6500, rel=0.01)
    assert res.summary["time_0_100_kmh_s"] == pytest.approx(6.9, abs=1.5)  # a 136 kW mid-size sedan


def test_downshifts_when_braking_to_rest(sedan_mp):
    res = maneuvers.brake(sedan_mp, 30.0)
    gears = res.table["gear"]
    assert gears[0] == 5 and gears[-1] == 1  # cruising at 30 m/s in top gear (light-load schedule)
    assert np.all(np.diff(gears) <= 0)


def test_electric_single_ratio_full_torque_from_rest():
    mp = compile_params(load_preset("electric-sedan"))
    assert max_drive_force(0.0, 0, mp, FloatOps) == pytest.approx(0.9 * 9.0 / 0.34 * 375.0)
    res = maneuvers.accel(mp, duration=10.0)
    assert res.summary["shifts"] == []
    assert 4.0 < res.summary["time_0_100_kmh_s"] < 7.5  # published 5.8-6.1 s


def test_shift_hysteresis_rejected_when_gearbox_would_hunt(tmp_path):
    from vdm_traffic.errors import InputError
    with pytest.raises(InputError, match="hunts"):
        with_overrides(load_preset("midsize-sedan"), {"downshift_rpm": 4000.0})


def test_grade_slows_an_underpowered_car_per_power_balance():
    """City car at full throttle on 8 %: speed settles where drive force = aero + rolling + grade."""
    from vdm_traffic.vehicle.state import GRAVITY, Road
    p = load_preset("city-car")
    mp = compile_params(p)
    alpha = math.atan(0.08)
    res = maneuvers.accel(mp, duration=200.0, dt=0.05, road=Road(grade=alpha))
    v_end = res.table["vx"][-1]
    gear = res.table["gear"][-1] - 1
    load = (0.5 * p.air_density * p.area * p.drag_coefficient * v_end**2
            + p.mass * GRAVITY * (p.rolling_resistance * math.cos(alpha) + math.sin(alpha)))
    assert max_drive_force(v_end, gear, mp, FloatOps) == pytest.approx(load, rel=0.005)
    flat = maneuvers.accel(mp, duration=200.0, dt=0.05)
    assert v_end < 0.9 * flat.table["vx"][-1]
