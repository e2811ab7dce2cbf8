"""Engine braking: the closed-throttle drag torque, part load between the two curves, the inverse
model through it, and coasting in gear against closed forms and an independent integration.

Known answers written out here from the parameters (not from the model's tables):
F_drag = G T_drag(G v / r_w) / (eta r_w) (power flows wheel -> engine: the driveline's losses add);
at throttle u, F = u eta G T_full / r_w - (1 - u) G T_drag / (eta r_w)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vdm_traffic import maneuvers
from vdm_traffic.cli import main
from vdm_traffic.vehicle.backend import FloatOps
from vdm_traffic.vehicle.dynamics import derivatives, engine_drag_force, max_drive_force
from vdm_traffic.vehicle.inverse import pedals_for_force, required_force
from vdm_traffic.vehicle.params import load_params, load_preset, with_overrides
from vdm_traffic.errors import InputError
from vdm_traffic.vehicle.state import GRAVITY, Controls, Road, VehicleState, compile_params

RPM = 2 * math.pi / 60
REL = 2e-4  # the known-answer tolerance of test_known_answers (0.02 %)
SEDAN = load_preset("midsize-sedan")


def drag_by_hand(p, v, gear):
    """F_drag [N] of preset p in `gear` (index) at v [m/s], the table read by hand (also test_driver_pedals)."""
    ratio = p.gear_ratios[gear] * p.final_drive
    rpm = ratio * v / p.wheel_radius / RPM
    full = 1.5 * p.idle_rpm  # coupled from 1.5 x idle, faded in linearly from idle
    torque = float(np.interp(max(rpm, full), p.engine_drag.rpm, p.engine_drag.torque))
    torque *= min(max((rpm - p.idle_rpm) / (full - p.idle_rpm), 0.0), 1.0)
    freewheel = gear == 0 and len(p.gear_ratios) > 1  # an automatic's first gear on the overrun
    return 0.0 if freewheel else ratio * torque / (p.drivetrain_efficiency * p.wheel_radius)


def _single_gear(torque, **more):
    """The sedan with one fixed ratio (no shifts) and a given drag table."""
    return with_overrides(SEDAN, {"gear_ratios": [1.0], "final_drive": 3.9, "engine_drag": torque, **more})


@pytest.mark.parametrize("v, gear", [(15.0, 3), (30.0, 4), (9.0, 1), (3.3, 0), (2.0, 0), (1.0, 0), (40.0, 2)])
def test_drag_force_follows_the_table_with_the_fade_from_idle(sedan_mp, v, gear):
    assert engine_drag_force(v, gear, sedan_mp, FloatOps) == pytest.approx(drag_by_hand(SEDAN, v, gear), rel=1e-12,
                                                                          abs=1e-9)
    if v * 3.5 * 3.9 / 0.33 / RPM < SEDAN.idle_rpm:  # below idle the converter slips: no engine braking
        assert engine_drag_force(v, gear, sedan_mp, FloatOps) == 0.0


def test_sedan_lift_off_deceleration_is_plausible(sedan_mp):
    """Lifting off at 120 km/h in 5th: ~0.25 m/s^2 of engine braking on top of ~0.4 of air and rolling
    (a 2.0 l petrol in top gear; published in-gear coast-downs of such cars: 0.6-0.8 m/s^2 at 120 km/h)."""
    v = 120 / 3.6
    engine = engine_drag_force(v, 4, sedan_mp, FloatOps) / sedan_mp.mass
    road = (sedan_mp.aero * v * v + sedan_mp.rolling * sedan_mp.mass * GRAVITY) / sedan_mp.mass
    assert 0.2 < engine < 0.35 and 0.55 < engine + road < 0.8


@pytest.mark.parametrize("throttle", [0.0, 0.05, 0.3, 1.0])
def test_part_load_is_affine_between_full_load_and_drag(sedan_mp, throttle):
    v, gear = 20.0, 2
    ratio = 1.4 * 3.9
    rpm = ratio * v / 0.33 / RPM
    full = 0.9 * ratio / 0.33 * np.interp(rpm, [800, 2000, 4000, 6500], [180, 250, 260, 200])
    expected = throttle * full - (1 - throttle) * drag_by_hand(SEDAN, v, gear)
    _, forces = derivatives(VehicleState(0, 0, 0, v, 0, 0, gear), Controls(throttle, 0.0, 0.0), sedan_mp)
    assert forces.drive == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("accel", [-4.0, -0.6, -0.45, -0.3, -0.1, 0.0, 0.5, 2.0])
def test_inverse_pedals_give_the_wanted_force_through_the_drag(sedan_mp, accel):
    v, gear, road = 15.0, 2, Road(grade=0.03)
    force = required_force(v, accel, sedan_mp, road)
    throttle, brake = pedals_for_force(force, v, gear, sedan_mp)
    assert throttle >= 0.0 and brake >= 0.0 and throttle * brake == 0.0
    d, forces = derivatives(VehicleState(0, 0, 0, v, 0, 0, gear), Controls(throttle, brake, 0.0), sedan_mp, road)
    assert d.vx == pytest.approx(accel, abs=1e-9)
    drag = drag_by_hand(SEDAN, v, gear)
    assert (brake > 0.0) == (force < -drag)  # the brake only for more than engine braking gives


def test_no_drag_keeps_the_old_pedal_map(sedan_mp):
    mp = compile_params(with_overrides(SEDAN, {"engine_drag": None}))
    assert engine_drag_force(15.0, 2, mp, FloatOps) == 0.0
    assert pedals_for_force(-300.0, 15.0, 2, mp) == (0.0, 300.0 / mp.brake_force)
    assert pedals_for_force(500.0, 15.0, 2, mp) == (500.0 / max_drive_force(15.0, 2, mp, FloatOps), 0.0)


def test_coastdown_in_gear_with_constant_drag_matches_closed_form():
    """One ratio, T_drag constant 40 N m above 1.5 x idle: v' = -(a + b v^2) with
    a = f_r g + G T / (eta r_w m), b = 0.5 rho A C_d / m; from 30 to 15 m/s (above the fade)."""
    p = _single_gear({"rpm": [800, 6500], "torque": [40.0, 40.0]})
    v0, v1 = 30.0, 15.0
    assert v1 * 3.9 / p.wheel_radius / RPM > 1.5 * p.idle_rpm
    a = p.rolling_resistance * GRAVITY + 3.9 * 40.0 / (p.drivetrain_efficiency * p.wheel_radius * p.mass)
    b = 0.5 * p.air_density * p.area * p.drag_coefficient / p.mass
    q = math.sqrt(a * b)
    t_ref = (math.atan(v0 * math.sqrt(b / a)) - math.atan(v1 * math.sqrt(b / a))) / q
    s_ref = math.log((a + b * v0**2) / (a + b * v1**2)) / (2 * b)
    res = maneuvers.coastdown(compile_params(p), v0, to_speed=v1, in_gear=True)
    assert res.summary["time_s"] == pytest.approx(t_ref, rel=REL)
    assert res.summary["distance_m"] == pytest.approx(s_ref, rel=REL)
    neutral = maneuvers.coastdown(compile_params(p), v0, to_speed=v1)  # the default: in neutral, road load only
    assert neutral.summary["time_s"] > 1.5 * res.summary["time_s"]


def test_coastdown_in_gear_with_rising_drag_matches_an_independent_integration():
    """The sedan's drag table (rising with rpm) in one ratio through the fade: scipy RK45 on
    m v' = -(0.5 rho A C_d v^2 + f_r m g + F_drag(v)), F_drag written out by hand."""
    p = _single_gear(SEDAN.engine_drag.model_dump(exclude_none=True))
    v0, v1 = 30.0, 6.0  # 6 m/s: 677 rpm, below idle: through the fade and out of it

    def rhs(_t, y):
        v = y[0]
        rpm = 3.9 * v / p.wheel_radius / RPM
        torque = float(np.interp(max(rpm, 1200.0), p.engine_drag.rpm, p.engine_drag.torque))
        torque *= min(max((rpm - 800.0) / 400.0, 0.0), 1.0)
        drag = 3.9 * torque / (p.drivetrain_efficiency * p.wheel_radius)
        road = 0.5 * p.air_density * p.area * p.drag_coefficient * v * v + p.rolling_resistance * p.mass * GRAVITY
        return [-(road + drag) / p.mass, v]

    hit = lambda _t, y: y[0] - v1  # noqa: E731
    hit.terminal = True
    ref = solve_ivp(rhs, (0.0, 300.0), [v0, 0.0], events=hit, rtol=1e-10, atol=1e-10, max_step=0.05)
    res = maneuvers.coastdown(compile_params(p), v0, to_speed=v1, in_gear=True)
    assert res.summary["time_s"] == pytest.approx(ref.t_events[0][0], rel=5e-4)
    assert res.summary["distance_m"] == pytest.approx(ref.y_events[0][0][1], rel=5e-4)


def test_old_files_load_without_engine_braking(tmp_path):
    text = (tmp_path / "old.toml")
    data = SEDAN.model_dump(exclude_none=True)
    data.pop("engine_drag")
    lines = [f"{k} = {v!r}" if not isinstance(v, dict) else f"{k} = {{ rpm = {v['rpm']}, torque = {v['torque']} }}"
             for k, v in data.items()]
    text.write_text("\n".join(line.replace("'", '"') for line in lines) + "\n")
    p = load_params(text)
    assert p.engine_drag is None
    assert engine_drag_force(20.0, 2, compile_params(p), FloatOps) == 0.0


@pytest.mark.parametrize("bad, names", [
    ({"rpm": [800, 700], "torque": [20, 30]}, "increasing"),
    ({"rpm": [800, 2000], "torque": [20, -5]}, ">= 0"),
    ({"rpm": [800, 2000]}, "torque"),
])
def test_bad_drag_tables_are_refused_by_name(bad, names):
    with pytest.raises(InputError, match="engine_drag") as err:
        with_overrides(SEDAN, {"engine_drag": bad}, "car.toml")
    assert names in str(err.value) and "\n" not in str(err.value)


def test_cli_coastdown_in_gear_and_the_flag_elsewhere(tmp_path, capsys):
    out = tmp_path / "c.csv"
    assert main(["maneuver", "coastdown", "--preset", "midsize-sedan", "--speed", "30", "--to", "20", "--in-gear",
                 "--out", str(out)]) == 0
    in_gear = capsys.readouterr().out
    assert main(["maneuver", "coastdown", "--preset", "midsize-sedan", "--speed", "30", "--to", "20",
                 "--out", str(out)]) == 0
    neutral = capsys.readouterr().out
    time = lambda text: float(text.split("time_s:")[1].split()[0])  # noqa: E731
    assert time(in_gear) < time(neutral)
    assert main(["maneuver", "brake", "--preset", "midsize-sedan", "--speed", "20", "--in-gear",
                 "--out", str(out)]) == 2
    assert "--in-gear does not apply" in capsys.readouterr().err


def _toml_value(value):
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


@pytest.mark.sumo
def test_engine_braking_takes_brake_work_off_hilly_rural(tmp_path):
    """End to end on real SUMO, the shipped hilly road: the same drive with the sedan's engine drag
    needs much less work from the brakes (descents and slowing for bends are done on the overrun)
    than with the driveline disengaged on lift-off, and drives the same route in about the same time."""
    from cosim_helpers import SHIPPED, run_scenario
    data = SEDAN.model_dump(exclude_none=True)
    data.pop("engine_drag")
    (tmp_path / "sedan_no_drag.toml").write_text("".join(f"{k} = {_toml_value(v)}\n" for k, v in data.items()))
    folder = SHIPPED / "hilly_rural"
    base = (folder / "scenario.toml").read_text().replace('config = "hilly_rural.sumocfg"',
                                                          f'config = "{(folder / "hilly_rural.sumocfg").as_posix()}"')
    runs = {}
    for name, vehicle in (("drag", 'preset = "midsize-sedan"'), ("no_drag", 'params = "sedan_no_drag.toml"')):
        scenario = tmp_path / f"{name}.toml"
        scenario.write_text(base.replace('preset = "midsize-sedan"', vehicle))
        runs[name] = run_scenario(scenario, tmp_path / name)["egos"]["ego"]
    for ego in runs.values():
        assert ego["collisions"] == 0 and ego["end_reason"] == "arrived"
    assert runs["drag"]["energy_brake_j"] < 0.6 * runs["no_drag"]["energy_brake_j"]
    assert runs["drag"]["travel_time_s"] == pytest.approx(runs["no_drag"]["travel_time_s"], rel=0.02)
