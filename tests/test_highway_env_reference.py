"""Independent implementation: highway-env's BicycleVehicle.derivative_func (Rajamani ch. 2)."""

from __future__ import annotations

import numpy as np
import pytest

from vdm_traffic import maneuvers
from vdm_traffic.vehicle.dynamics import derivatives
from vdm_traffic.vehicle.state import Controls, VehicleState

highway_env = pytest.importorskip("highway_env")


def _highway_env_car(p, speed, delta):
    from highway_env.road.lane import StraightLane
    from highway_env.road.road import Road, RoadNetwork
    from highway_env.vehicle.dynamics import BicycleVehicle

    class Car(BicycleVehicle):  # its class constants are the parameters; per-tire stiffness
        MASS = p.mass
        LENGTH_A = p.lf
        LENGTH_B = p.lr
        INERTIA_Z = p.inertia_z
        FRICTION_FRONT = p.cornering_stiffness_front
        FRICTION_REAR = p.cornering_stiffness_rear

    net = RoadNetwork()
    net.add_lane("a", "b", StraightLane([0, 0], [10000, 0]))
    car = Car(Road(net), [0.0, 0.0], 0.0, speed)
    car.action = {"steering": delta, "acceleration": 0.0}
    return car


def _rk4(f, y, h):
    k1 = f(y)
    k2 = f(y + 0.5 * h * k1)
    k3 = f(y + 0.5 * h * k2)
    k4 = f(y + h * k3)
    return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_step_steer_agrees_with_highway_env(sedan, sedan_mp):
    speed, delta, h, duration = 20.0, 0.02, 0.001, 5.0
    car = _highway_env_car(sedan, speed, delta)

    def theirs(y):  # state [x, y, heading, speed, v_y, r]; speed held constant
        d = car.derivative_func(None, y.reshape(6, 1)).ravel().copy()
        d[3] = 0.0
        return d

    def ours(y):
        s = VehicleState(*y, gear=3)
        d, _ = derivatives(s, Controls(0.0, 0.0, delta / sedan_mp.max_steer), sedan_mp)
        return np.array([d.x, d.y, d.yaw, 0.0, d.vy, d.yaw_rate])

    y_t = y_o = np.array([0.0, 0.0, 0.0, speed, 0.0, 0.0])
    hist_t, hist_o = [], []
    for _ in range(int(duration / h)):
        y_t, y_o = _rk4(theirs, y_t, h), _rk4(ours, y_o, h)
        hist_t.append(y_t)
        hist_o.append(y_o)
    hist_t, hist_o = np.array(hist_t), np.array(hist_o)
    for col in (4, 5):  # v_y, yaw rate
        scale = np.max(np.abs(hist_t[:, col]))
        assert scale > 0
        assert np.max(np.abs(hist_o[:, col] - hist_t[:, col])) < 0.005 * scale

    # our production integrator (implicit lateral, 10 ms substeps, speed controller) agrees too
    res = maneuvers.step_steer(sedan_mp, speed, delta / sedan_mp.max_steer, duration=duration, t_step=-1e-9,
                               ramp_time=1e-9, dt=0.01)
    t_ref = np.arange(1, len(hist_t) + 1) * h
    for name, col in (("vy", 4), ("yaw_rate", 5)):
        ref = np.interp(res.table["t"][1:], t_ref, hist_t[:, col])
        scale = np.max(np.abs(ref))
        assert np.max(np.abs(res.table[name][1:] - ref)) < 0.005 * scale
