"""The vehicle-model interface: both bicycles behind one protocol, their inverses, named records, no import cycle."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from vdm_traffic.vehicle import model as vehicle_model_module
from vdm_traffic.vehicle.dynamics import Rates, StepConstants, derivatives, kinematic_derivatives, make_rates, step_constants
from vdm_traffic.vehicle.inverse import V_STEER_MIN, understeer_gradient
from vdm_traffic.vehicle.model import (CONTROLS_SPEC, DynamicBicycle, KinematicBicycle, VehicleModel, step,
                                       vehicle_model)
from vdm_traffic.vehicle.state import (Controls, KernelConstants, Road, VehicleState, stack_fields, stack_params,
                                       stack_states)
from vdm_traffic.vehicle.backend import FloatOps

VEHICLE_DIR = Path(vehicle_model_module.__file__).parent


def _imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):  # function-level imports count too
        if isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    return found


def test_no_import_cycle_in_the_vehicle_package():
    graph = {f"vdm_traffic.vehicle.{p.stem}": _imports(p) for p in VEHICLE_DIR.glob("*.py") if p.stem != "__init__"}
    graph = {m: {d for d in deps if d in graph and d != m} for m, deps in graph.items()}
    done: set[str] = set()

    def visit(m: str, path: tuple[str, ...]) -> None:
        assert m not in path, f"import cycle: {' -> '.join(path[path.index(m):] + (m,))}"
        if m not in done:
            for d in graph[m]:
                visit(d, path + (m,))
            done.add(m)

    for m in graph:
        visit(m, ())
    assert "vdm_traffic.vehicle.integrate" in graph["vdm_traffic.vehicle.codegen"]  # the kernel traces the integrator


@pytest.mark.parametrize("cls, kinematic", [(DynamicBicycle, False), (KinematicBicycle, True)])
def test_both_bicycles_implement_the_protocol_and_step_like_the_function(sedan_mp, cls, kinematic):
    m = cls(sedan_mp, max_substep=0.02)
    assert isinstance(m, VehicleModel) and vehicle_model(sedan_mp, kinematic, 0.02) == m
    assert m.controls_spec is CONTROLS_SPEC
    state, c, road = VehicleState(1.0, 2.0, 0.3, 12.0, 0.1, 0.05, 2), Controls(0.4, 0.0, 0.1), Road(0.02, 0.01)
    assert m.step(state, c, road, 0.1) == step(state, c, sedan_mp, road, 0.1, 0.02, kinematic)
    assert m.stepper(0.1)(state, c, road) == m.step(state, c, road, 0.1)
    reference = (kinematic_derivatives if kinematic else derivatives)(state, c, sedan_mp, road)
    assert m.derivatives(state, c, road) == reference


def test_model_steps_a_batch_like_single_vehicles(sedan_mp):
    states = [VehicleState(0.0, 0.0, 0.1 * i, 5.0 * i, 0.0, 0.0, i % 3) for i in range(4)]
    c, road = Controls(0.3, 0.0, 0.05), Road(0.01)
    batch = DynamicBicycle(stack_params([sedan_mp] * 4)).step(
        stack_states(states), stack_fields(Controls, [c] * 4), stack_fields(Road, [road] * 4), 0.1)
    for i, s in enumerate(states):
        single = DynamicBicycle(sedan_mp).step(s, c, road, 0.1)
        np.testing.assert_allclose([float(v[i]) for v in batch[0]], list(single[0]), rtol=1e-10, atol=1e-10)


def test_records_are_named(sedan_mp):
    assert isinstance(sedan_mp.kernel, KernelConstants) and sedan_mp.kernel.top_gear == 4
    k = step_constants(Controls(0.5, 0.2, 0.1), sedan_mp, Road(), FloatOps, False)
    assert isinstance(k, StepConstants) and k.f_brake == pytest.approx(0.2 * sedan_mp.brake_force)
    out = make_rates(sedan_mp, k, FloatOps)(20.0, 0.0, 0.0, 3)
    assert isinstance(out, Rates) and out.omega_wheel == pytest.approx(sedan_mp.ratios[3] * 20.0 / sedan_mp.wheel_radius)


@pytest.mark.parametrize("accel", [0.0, 1.5, -3.0])
def test_inverse_gives_the_wanted_acceleration(sedan_mp, accel):
    road = Road(grade=0.03)
    for m in (DynamicBicycle(sedan_mp), KinematicBicycle(sedan_mp)):
        inv = m.inverse(20.0, accel, 0.0, road, gear=2)
        assert CONTROLS_SPEC.contains(inv.controls) and (inv.brake > 0.0) == (accel < -1.0)
        forces = m.derivatives(VehicleState(0.0, 0.0, 0.0, 20.0, 0.0, 0.0, 2), inv.controls, road)[1]
        assert forces.ax == pytest.approx(accel, abs=1e-9)
        assert inv.force == pytest.approx(forces.drive - forces.brake)  # the force at the wheels


@pytest.mark.parametrize("cls", [DynamicBicycle, KinematicBicycle])
def test_inverse_steer_gives_the_wanted_steady_yaw_rate(sedan_mp, cls):
    """Steer from the inverse, speed held: the yaw rate settles at the wanted one (linear tires:
    the steady state delta = L r / v + K v r; kinematic: r = v tan(delta) / L exactly)."""
    m = cls(sedan_mp)
    v, r_wanted = 20.0, 0.1
    inv = m.inverse(v, 0.0, r_wanted)
    assert inv.wheel_angle == pytest.approx(inv.steer * sedan_mp.max_steer)
    s = VehicleState(0.0, 0.0, 0.0, v, 0.0, 0.0, 4)
    for _ in range(80):
        hold = m.inverse(s.vx, 0.0, r_wanted, gear=s.gear)  # the pedals that hold the speed, the same steer
        s, _ = m.step(s, Controls(hold.throttle, hold.brake, inv.steer), Road(), 0.1)
    assert s.vx == pytest.approx(v, rel=2e-3)
    assert s.yaw_rate == pytest.approx(r_wanted, rel=2e-3)


def test_inverse_steer_formulas_and_limits(sedan_mp):
    k = understeer_gradient(sedan_mp)
    assert math.degrees(k) * 9.80665 == pytest.approx(1.6790, abs=1e-4)  # the DESIGN.md example, deg/g
    dyn, kin = DynamicBicycle(sedan_mp).inverse(25.0, 0.0, 0.2), KinematicBicycle(sedan_mp).inverse(25.0, 0.0, 0.2)
    assert kin.wheel_angle == math.atan(sedan_mp.wheelbase * 0.2 / 25.0)
    assert dyn.wheel_angle == pytest.approx(kin.wheel_angle + k * 25.0 * 0.2)
    assert DynamicBicycle(sedan_mp).inverse(V_STEER_MIN, 0.0, 0.3).steer == 0.0  # at rest no steer is implied
    # beyond the lock and beyond full load: not clipped, the spec makes it applicable
    big = KinematicBicycle(sedan_mp).inverse(5.0, 20.0, 3.0, gear=4)
    assert big.steer > 1.0 and big.throttle > 1.0
    assert CONTROLS_SPEC.clip(big.controls) == Controls(1.0, 0.0, 1.0)


def test_inverse_default_gear_is_the_cruising_gear(sedan_mp):
    from vdm_traffic.vehicle.gearbox import gear_for_speed
    m = DynamicBicycle(sedan_mp)
    assert m.inverse(30.0, 0.5, 0.0) == m.inverse(30.0, 0.5, 0.0, gear=gear_for_speed(30.0, sedan_mp))
