"""Known-answer validation of the vehicle model (DESIGN.md section 2 formulas), within 0.5 %."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import linear_reference, vehicle
from vdm_traffic import maneuvers
from vdm_traffic.vehicle.dynamics import derivatives, lateral_jacobian
from vdm_traffic.vehicle.model import step
from vdm_traffic.vehicle.state import GRAVITY, Controls, Road, VehicleState

REL = 0.005


def test_design_note_example_figures(sedan):
    ref = linear_reference(sedan)
    assert math.degrees(ref["K"]) * GRAVITY == pytest.approx(1.680, abs=0.002)
    assert math.sqrt(ref["L"] / ref["K"]) == pytest.approx(30.06, abs=0.01)
    assert ref["yaw_gain"](20.0) == pytest.approx(5.1344, abs=1e-4)
    wn, zeta = ref["wn_zeta"](20.0)
    assert wn == pytest.approx(9.620, abs=1e-3) and zeta == pytest.approx(0.856, abs=1e-3)


@pytest.mark.parametrize("speed", [8.0, 15.0, 25.0, 35.0])
def test_step_steer_steady_yaw_rate_and_sideslip_gains(sedan, sedan_mp, speed):
    ref = linear_reference(sedan)
    res = maneuvers.step_steer(sedan_mp, speed, 0.02, duration=6.0)
    assert res.summary["yaw_rate_gain_per_s"] == pytest.approx(ref["yaw_gain"](speed), rel=REL)
    assert res.summary["sideslip_gain"] == pytest.approx(ref["sideslip_gain"](speed), rel=REL, abs=1e-4)


def test_understeer_gradient_from_steady_circle(sedan, sedan_mp):
    ref = linear_reference(sedan)
    res = maneuvers.steady_circle(sedan_mp, 100.0)
    k_ref = math.degrees(ref["K"]) * GRAVITY
    assert res.summary["understeer_gradient_deg_per_g"] == pytest.approx(k_ref, rel=REL)
    assert res.summary["understeer_gradient_constant_radius_deg_per_g"] == pytest.approx(k_ref, rel=REL)
    assert res.summary["max_lateral_acceleration_mps2"] > 0.4 * GRAVITY
    assert res.summary["radius_error_rms_m"] < 0.1


def test_oversteer_vehicle_has_negative_gradient():
    mp = vehicle(cornering_stiffness_front=70000.0, cornering_stiffness_rear=40000.0)
    res = maneuvers.steady_circle(mp, 100.0, max_lateral_g=0.3)
    p = dict(mass=1500.0, lf=1.1, lr=1.6, cf=140000.0, cr=80000.0)
    k_ref = p["mass"] / 2.7 * (p["lr"] / p["cf"] - p["lf"] / p["cr"])
    assert k_ref < 0
    assert res.summary["understeer_gradient_deg_per_g"] == pytest.approx(math.degrees(k_ref) * GRAVITY, rel=REL)


def _finite_difference_jacobian(mp, u, steer=0.0):
    """d(vy', r')/d(vy, r) of `derivatives` by central differences (independent of the analytic one)."""
    def lat(vy, r):
        d, _ = derivatives(VehicleState(0.0, 0.0, 0.0, u, vy, r, 3), Controls(0.0, 0.0, steer), mp)
        return np.array([d.vy, d.yaw_rate])
    eps = 1e-6
    cols = [(lat(eps, 0.0) - lat(-eps, 0.0)) / (2 * eps), (lat(0.0, eps) - lat(0.0, -eps)) / (2 * eps)]
    return np.column_stack(cols)


@pytest.mark.parametrize("speed", [10.0, 20.0, 30.0])
def test_lateral_natural_frequency_and_damping(sedan, sedan_mp, speed):
    ref = linear_reference(sedan)
    wn_ref, zeta_ref = ref["wn_zeta"](speed)
    jac = _finite_difference_jacobian(sedan_mp, speed)
    eig = np.linalg.eigvals(jac)
    wn = math.sqrt(abs(np.prod(eig)))
    zeta = -float(np.sum(eig).real) / (2 * wn)
    assert wn == pytest.approx(wn_ref, rel=REL)
    assert zeta == pytest.approx(zeta_ref, rel=REL)
    # the integrator's analytic Jacobian is the same matrix
    analytic = np.array(lateral_jacobian(VehicleState(0.0, 0.0, 0.0, speed, 0.0, 0.0, 3), Controls(0, 0, 0),
                                         sedan_mp)).reshape(2, 2)
    np.testing.assert_allclose(analytic, jac, rtol=1e-5)


def test_step_response_matches_exact_linear_solution(sedan, sedan_mp):
    """Integrated yaw-rate and v_y step response vs the matrix-exponential solution of the linear model."""
    ref = linear_reference(sedan)
    u, delta = 20.0, 0.012
    m, iz, lf, lr, cf, cr = sedan.mass, sedan.inertia_z, sedan.lf, sedan.lr, ref["cf"], ref["cr"]
    a = np.array([[-(cf + cr) / (m * u), (cr * lr - cf * lf) / (m * u) - u],
                  [(cr * lr - cf * lf) / (iz * u), -(cf * lf**2 + cr * lr**2) / (iz * u)]])
    b = np.array([cf / m, lf * cf / iz]) * delta
    w, v = np.linalg.eig(a)
    vinv = np.linalg.inv(v)
    res = maneuvers.step_steer(sedan_mp, u, delta / sedan_mp.max_steer, duration=4.0, t_step=-1e-9, ramp_time=1e-9)
    t = res.table["t"][1:]
    exact = np.array([(v @ np.diag((np.exp(w * ti) - 1) / w) @ vinv @ b).real for ti in t])
    r_ss = np.linalg.solve(a, -b)[1]
    assert np.max(np.abs(res.table["yaw_rate"][1:] - exact[:, 1])) < 0.005 * abs(r_ss)
    vy_scale = np.max(np.abs(exact[:, 0]))
    assert np.max(np.abs(res.table["vy"][1:] - exact[:, 0])) < 0.005 * vy_scale


@pytest.mark.parametrize("speed", [15.0, 25.0])
def test_bank_angle_steady_yaw_rate(sedan, sedan_mp, speed):
    ref = linear_reference(sedan)
    phi = math.radians(3.0)
    road = Road(bank=phi)
    # delta = 0, speed held: integrate to steady state
    from vdm_traffic.maneuvers import _speed_holder, simulate, _start
    pedals = _speed_holder(speed, sedan_mp, road, 0.01)
    tab = simulate(sedan_mp, _start(speed, sedan_mp), lambda t, s: Controls(*pedals(s), 0.0), 8.0, 0.01, road)
    r_ss = float(np.mean(tab["yaw_rate"][-100:]))
    assert r_ss == pytest.approx(ref["bank_yaw_rate"](speed, phi), rel=REL)


@pytest.mark.parametrize("preset", ["midsize-sedan", "suv"])
def test_coastdown_time_and_distance(preset):
    from vdm_traffic.vehicle.params import load_preset
    from vdm_traffic.vehicle.state import compile_params
    p = load_preset(preset)
    v0 = 30.0
    a = p.rolling_resistance * GRAVITY
    b = 0.5 * p.air_density * p.area * p.drag_coefficient / p.mass
    t_ref = math.atan(v0 * math.sqrt(b / a)) / math.sqrt(a * b)
    s_ref = math.log(1 + b * v0**2 / a) / (2 * b)
    res = maneuvers.coastdown(compile_params(p), v0)
    assert res.summary["time_s"] == pytest.approx(t_ref, rel=REL)
    assert res.summary["distance_m"] == pytest.approx(s_ref, rel=REL)


def test_coastdown_to_speed(sedan, sedan_mp):
    v0, v1 = 30.0, 20.0
    a = sedan.rolling_resistance * GRAVITY
    b = 0.5 * sedan.air_density * sedan.area * sedan.drag_coefficient / sedan.mass
    q = math.sqrt(a * b)
    t_ref = (math.atan(v0 * math.sqrt(b / a)) - math.atan(v1 * math.sqrt(b / a))) / q
    s_ref = math.log((a + b * v0**2) / (a + b * v1**2)) / (2 * b)
    res = maneuvers.coastdown(sedan_mp, v0, to_speed=v1)
    assert res.summary["time_s"] == pytest.approx(t_ref, rel=REL)
    assert res.summary["distance_m"] == pytest.approx(s_ref, rel=REL)


def test_stopping_distance_constant_brake_torque_no_resistance():
    """No aero, no rolling, no engine drag: decel = T_b / (m r_w), distance v0^2 / (2 decel)."""
    mp = vehicle(drag_coefficient=0.0, rolling_resistance=0.0, brake_torque=3000.0, engine_drag=None)
    decel = 3000.0 / (1500.0 * 0.33)
    assert decel < 0.9 * GRAVITY
    res = maneuvers.brake(mp, 25.0)
    assert res.summary["distance_m"] == pytest.approx(25.0**2 / (2 * decel), rel=REL)
    assert res.summary["time_s"] == pytest.approx(25.0 / decel, rel=REL)


def test_stopping_distance_friction_capped_with_resistances(sedan, sedan_mp):
    """Brake potential 12.1 m/s^2 capped at mu g; aero and rolling add: coast-down formula with a = mu g + f_r g."""
    v0 = 30.0
    decel_brake = min(sedan.brake_torque / (sedan.mass * sedan.wheel_radius), sedan.friction_coefficient * GRAVITY)
    a = decel_brake + sedan.rolling_resistance * GRAVITY
    b = 0.5 * sedan.air_density * sedan.area * sedan.drag_coefficient / sedan.mass
    res = maneuvers.brake(sedan_mp, v0)
    assert res.summary["distance_m"] == pytest.approx(math.log(1 + b * v0**2 / a) / (2 * b), rel=REL)
    assert res.summary["time_s"] == pytest.approx(math.atan(v0 * math.sqrt(b / a)) / math.sqrt(a * b), rel=REL)


def _top_speed_reference(p):
    """Independent power balance: per gear, the speed where full-load wheel force = load, capped at max rpm."""
    rpm_tab = np.array(p.torque_curve.rpm)
    tq_tab = np.array(p.torque_curve.torque)
    best = 0.0
    for g in p.gear_ratios:
        ratio = g * p.final_drive
        v_cap = p.max_rpm * 2 * math.pi / 60 * p.wheel_radius / ratio
        vs = np.linspace(0.5, v_cap, 20001)
        rpm = np.maximum(ratio * vs / p.wheel_radius * 60 / (2 * math.pi), p.idle_rpm)
        drive = p.drivetrain_efficiency * ratio / p.wheel_radius * np.interp(rpm, rpm_tab, tq_tab)
        drive = np.minimum(drive, p.friction_coefficient * p.mass * GRAVITY)
        load = 0.5 * p.air_density * p.area * p.drag_coefficient * vs**2 + p.rolling_resistance * p.mass * GRAVITY
        surplus = drive - load
        if surplus[0] <= 0:
            continue
        idx = np.flatnonzero(surplus <= 0)
        v_top = v_cap if idx.size == 0 else float(np.interp(0.0, [surplus[idx[0]], surplus[idx[0] - 1]],
                                                             [vs[idx[0]], vs[idx[0] - 1]]))
        best = max(best, v_top)
    return best


@pytest.mark.parametrize("preset", ["midsize-sedan", "city-car", "electric-sedan"])
def test_top_speed_from_power_balance(preset):
    from vdm_traffic.vehicle.params import load_preset
    from vdm_traffic.vehicle.state import compile_params
    p = load_preset(preset)
    res = maneuvers.accel(compile_params(p), duration=400.0, dt=0.05)
    assert res.summary["top_speed_reached_mps"] == pytest.approx(_top_speed_reference(p), rel=REL)


def test_rev_limited_top_speed():
    """A tall-power, short-geared car stops at the fuel cut: v = omega_max r_w / G."""
    mp = vehicle(gear_ratios=[3.5, 2.1, 1.4], final_drive=4.5, drag_coefficient=0.2)
    res = maneuvers.accel(mp, duration=120.0, dt=0.05)
    v_cap = 6500 * 2 * math.pi / 60 * 0.33 / (1.4 * 4.5)
    assert res.summary["top_speed_reached_mps"] == pytest.approx(v_cap, rel=REL)


@pytest.mark.parametrize("vx, vy, r, steer", [(20.0, 0.1, 0.2, 0.05), (8.0, 0.3, 0.5, 0.3), (5.0, 0.5, 0.9, 0.6),
                                              (15.0, -0.2, -0.3, -0.1), (10.0, 0.0, 0.0, 0.2)])
def test_the_tires_only_take_energy(sedan_mp, vx, vy, r, steer):
    """Kinetic energy E = m (v_x^2 + v_y^2) / 2 + I_z r^2 / 2 changes by the longitudinal force's power v_x F_x
    and the tires' v_x (F_yf (theta_f - sin delta) + F_yr theta_r) = -v_x (C_f (delta - theta_f)(sin delta -
    theta_f) + C_r theta_r^2) <= 0 (linear tires; the x balance keeps the cornering drag -F_yf sin delta).
    Without it the front tire drove the car whenever 0 < theta_f < delta."""
    mp = sedan_mp
    d, f = derivatives(VehicleState(0.0, 0.0, 0.0, vx, vy, r, 3), Controls(0.0, 0.0, steer), mp)
    e_rate = mp.mass * (vx * d.vx + vy * d.vy) + mp.inertia_z * r * d.yaw_rate
    f_x = f.drive - f.brake - f.aero - f.roll - f.grade
    delta = mp.max_steer * steer
    theta_f, theta_r = (vy + mp.lf * r) / vx, (vy - mp.lr * r) / vx
    tire_power = -vx * (mp.c_front * (delta - theta_f) * (math.sin(delta) - theta_f) + mp.c_rear * theta_r ** 2)
    assert e_rate - vx * f_x == pytest.approx(tire_power, rel=1e-6, abs=1e-6)
    assert tire_power <= 0.0


def test_coasting_through_a_tight_turn_never_gains_speed(sedan_mp):
    """A junction turn at 3.5 m/s, pedals off, steer held: the speed over ground only falls (engine drag, rolling,
    air and the tires' cornering drag). The x balance without -F_yf sin(delta) gained ~0.2 m/s^2 here."""
    s = VehicleState(0.0, 0.0, 0.0, 3.5, 0.0, 0.0, 0)
    speeds = [3.5]
    for _ in range(30):
        s, _ = step(s, Controls(0.0, 0.0, 0.4), sedan_mp, Road(), 0.1)
        speeds.append(math.hypot(s.vx, s.vy))
    assert np.all(np.diff(speeds) <= 0.0) and s.yaw_rate > 0.25  # turning all along (R < 12 m)
