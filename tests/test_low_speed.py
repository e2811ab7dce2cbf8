"""Start from rest, stop, hold at standstill, restart: no roll-back, no creep; kinematic limit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vdm_traffic.maneuvers import simulate
from vdm_traffic.vehicle.dynamics import derivatives, kinematic_derivatives
from vdm_traffic.vehicle.model import step
from vdm_traffic.vehicle.state import Controls, Road, VehicleState

REST = VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0)


@pytest.mark.parametrize("dt", [0.01, 0.1, 1.0])
def test_go_stop_hold_go(sedan_mp, dt):
    """Throttle 4 s, brake to a stop, hold 5 s on the brake (and on a 10 % uphill), restart."""
    def driver(t, s):
        if t < 4.0:  # 0.6: 0.55 of full-load torque on the 10 % climb (the load signal covers the drag first)
            return Controls(0.6, 0.0, 0.05)
        if t < 12.0:
            return Controls(0.0, 0.6, 0.05)
        return Controls(0.5, 0.0, 0.05)

    tab = simulate(sedan_mp, REST, driver, 16.0, dt, road=Road(grade=math.atan(0.10)))
    t, v = tab["t"], tab["vx"]
    assert np.all(v >= 0.0)
    assert v[np.searchsorted(t, 4.0)] > 5.0
    held = (t > 9.0) & (t <= 12.0)
    assert np.all(v[held] == 0.0)
    x_held = tab["x"][held]
    assert np.ptp(x_held) == 0.0 and np.ptp(tab["y"][held]) == 0.0 and np.ptp(tab["yaw"][held]) == 0.0
    assert v[-1] > 3.0  # restarted uphill


def test_no_creep_at_rest_without_pedals(sedan_mp):
    s, _ = step(REST, Controls(0.0, 0.0, 0.5), sedan_mp, Road(), 30.0)
    assert s[:6] == REST[:6]


def test_no_roll_back_uphill_without_brake(sedan_mp):
    s = REST
    for _ in range(100):
        s, _ = step(s, Controls(0.0, 0.0, 0.0), sedan_mp, Road(grade=math.atan(0.2)), 0.1)
        assert s.vx >= 0.0 and s.x >= 0.0


def test_rolls_forward_downhill_without_brake_and_held_with_brake(sedan_mp):
    down = Road(grade=-math.atan(0.10))
    free, _ = step(REST, Controls(0.0, 0.0, 0.0), sedan_mp, down, 2.0)
    held, _ = step(REST, Controls(0.0, 0.5, 0.0), sedan_mp, down, 2.0)
    assert free.vx > 1.0
    assert held.vx == 0.0 and held.x == 0.0


def test_launch_from_rest_clutch_slip(sedan_mp):
    """From rest in first gear the engine delivers its idle torque through the slipping clutch."""
    _, f = derivatives(REST, Controls(1.0, 0.0, 0.0), sedan_mp)
    ratio = 3.5 * 3.9
    assert f.drive == pytest.approx(min(0.9 * ratio / 0.33 * 180.0, 0.9 * 1500 * 9.80665), rel=1e-9)
    assert f.engine_rpm == pytest.approx(800.0)


def test_brake_stops_without_reversing(sedan_mp):
    s = VehicleState(0.0, 0.0, 0.0, 3.0, 0.0, 0.0, 0)
    s, _ = step(s, Controls(0.0, 1.0, 0.0), sedan_mp, Road(), 1.0)
    assert s.vx == 0.0
    assert 0.0 < s.x < 3.0**2 / (2 * 8.0)


@pytest.mark.parametrize("v", [0.3, 0.8])
def test_low_speed_follows_kinematic_bicycle(sedan_mp, v):
    """Well below the blend speed the yaw rate settles at v tan(delta) / L and v_y at l_r r."""
    pedals_steer = Controls(0.0, 0.0, 0.5)
    s = VehicleState(0.0, 0.0, 0.0, v, 0.0, 0.0, 0)
    d, _ = derivatives(s, pedals_steer, sedan_mp)
    k, _ = kinematic_derivatives(s, pedals_steer, sedan_mp)
    # relax the lateral states with speed frozen
    vy, r = 0.0, 0.0
    for _ in range(200):
        st = VehicleState(0.0, 0.0, 0.0, v, vy, r, 0)
        d, _ = derivatives(st, pedals_steer, sedan_mp)
        vy, r = vy + 0.005 * d.vy, r + 0.005 * d.yaw_rate
    r_kin = v * math.tan(0.3) / 2.7
    assert r == pytest.approx(r_kin, rel=0.02)
    assert vy == pytest.approx(1.6 * r_kin, rel=0.05)
    assert k.vy != 0.0 or k.yaw_rate != 0.0


def test_kinematic_model_same_interface(sedan_mp):
    s = VehicleState(0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 2)
    c = Controls(0.2, 0.0, 0.1)
    for _ in range(300):
        s, _ = step(s, c, sedan_mp, Road(), 0.1, kinematic=True)
    assert s.yaw_rate == pytest.approx(s.vx * math.tan(0.06) / 2.7, rel=1e-3)
    assert s.vy == pytest.approx(1.6 * s.yaw_rate, rel=1e-3)


def test_longitudinal_jerk_limit_bounds_the_commanded_acceleration(sedan_mp):
    from vdm_traffic.driver.longitudinal import LongitudinalGains, longitudinal_command
    gains = LongitudinalGains(kp=0.0, ki=0.0, max_jerk=10.0, hard_brake=9.0)
    cmd = longitudinal_command(20.0, 19.0, -8.0, 3, 0.0, 0.1, sedan_mp, Road(), gains, accel_before=0.0)
    assert cmd.accel == pytest.approx(-1.0) and cmd.brake > 0.0
    # braking harder than hard_brake (3 m/s^2 by default) is asked for: the limit is tripled
    hard = longitudinal_command(20.0, 19.0, -8.0, 3, 0.0, 0.1, sedan_mp, Road(), LongitudinalGains(kp=0.0, ki=0.0, max_jerk=10.0),
                                accel_before=0.0)
    assert hard.accel == pytest.approx(-3.0)
    free = longitudinal_command(20.0, 19.0, -8.0, 3, 0.0, 0.1, sedan_mp, Road(), LongitudinalGains(kp=0.0, ki=0.0))
    assert free.accel == pytest.approx(-8.0) and free.brake > cmd.brake
