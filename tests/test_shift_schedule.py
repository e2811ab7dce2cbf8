"""The automatic's load-dependent shift schedule: economy cruise, late full-load shifts, kickdown, no hunting."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vdm_traffic import maneuvers
from vdm_traffic.driver.longitudinal import LongitudinalGains, longitudinal_command
from vdm_traffic.errors import InputError
from vdm_traffic.maneuvers import _speed_holder, _start, simulate
from vdm_traffic.vehicle.backend import FloatOps
from vdm_traffic.vehicle.dynamics import make_rates, step_constants
from vdm_traffic.vehicle.gearbox import gear_for_speed, shift_thresholds
from vdm_traffic.vehicle.inverse import pedals_for_force, required_force
from vdm_traffic.vehicle.params import RPM_TO_RAD_S, load_preset, preset_names, with_overrides
from vdm_traffic.vehicle.state import Controls, Road, VehicleState, compile_params

GEARED = [n for n in preset_names() if len(load_preset(n).gear_ratios) > 1]
RPM = 1.0 / RPM_TO_RAD_S


def _changes(gears: np.ndarray) -> int:
    return int(np.count_nonzero(np.diff(gears)))


def _hold(mp, speed: float, duration: float, road: Road = Road(), state: VehicleState | None = None):
    pedals = _speed_holder(speed, mp, road, 0.1)
    return simulate(mp, state or _start(speed, mp), lambda t, s: Controls(*pedals(s), 0.0), duration, 0.1, road)


def _torque_share(p, throttle):
    """The share of full-load torque a throttle asks for, (u - r) / (1 - r), with r the throttle that
    cancels the engine drag at the economy-upshift rpm (both tables read by hand)."""
    rpm = p.shift_schedule().upshift_rpm_light
    full = np.interp(rpm, p.torque_curve.rpm, p.torque_curve.torque)
    drag = np.interp(rpm, p.engine_drag.rpm, p.engine_drag.torque)
    r = drag / (full + drag)
    return (throttle - r) / (1.0 - r)


def test_thresholds_follow_the_formula(sedan, sedan_mp):
    s = sedan.shift_schedule()
    for u in (0.0, 0.2, 0.5, 0.7, 0.9, 0.95, 1.0):
        up, down = shift_thresholds(u, sedan_mp, FloatOps)
        share = _torque_share(sedan, u)
        load = min(max(share / s.shift_load_throttle, 0.0), 1.0)
        kick = min(max((share - s.kickdown_throttle) / (1.0 - s.kickdown_throttle), 0.0), 1.0)
        economy = s.upshift_rpm_light + (s.upshift_rpm - s.upshift_rpm_light) * load * load
        assert up * RPM == pytest.approx(economy if share > 0.0 else s.upshift_rpm)  # the overrun holds the gear
        assert down * RPM == pytest.approx(s.downshift_rpm_light + (s.downshift_rpm - s.downshift_rpm_light) * kick)


def test_cruise_at_120_kmh_in_top_gear_below_3500_rpm(sedan_mp):
    """The issue's known answer: road-load throttle at 120 km/h, top or next-to-top gear, <= 3,500 rpm;
    also when the car got there by accelerating (gently or hard) from 15 m/s."""
    v = 120.0 / 3.6
    for accel in (None, 0.5, 2.5):
        if accel is None:
            tab = _hold(sedan_mp, v, 30.0)
        else:
            gains, mem = LongitudinalGains(), {"i": 0.0}

            def driver(t, s):
                target = min(v, 15.0 + accel * t)
                cmd = longitudinal_command(s.vx, target, accel if target < v else 0.0, s.gear, mem["i"], 0.1,
                                           sedan_mp, Road(), gains)
                mem["i"] = cmd.integral
                return Controls(cmd.throttle, cmd.brake, 0.0)

            tab = simulate(sedan_mp, _start(15.0, sedan_mp), driver, 70.0, 0.1)
        end = tab["t"] > tab["t"][-1] - 10.0
        assert np.all(np.abs(tab["vx"][end] - v) < 0.3)
        assert set(tab["gear"][end]) <= {sedan_mp.top_gear + 1, sedan_mp.top_gear}  # 1-based in tables
        assert np.all(tab["rpm"][end] <= 3500.0)
        assert np.all(_torque_share(load_preset("midsize-sedan"), tab["throttle"][end]) < 0.35)  # light load


@pytest.mark.parametrize("speed", [25.5, 28.0, 31.0, 34.0, 38.0])
def test_cruising_rpm_above_25_mps_at_most_3500(sedan_mp, speed):
    """Above 38.8 m/s even the top gear turns faster than 3,500 rpm (0.8 x 3.9 ratio)."""
    tab = _hold(sedan_mp, speed, 30.0)
    assert tab["rpm"][-1] <= 3500.0 and tab["gear"][-1] >= sedan_mp.top_gear


@pytest.mark.parametrize("preset", GEARED)
def test_full_throttle_still_shifts_at_the_full_load_rpm(preset):
    p = load_preset(preset)
    res = maneuvers.accel(compile_params(p), duration=40.0)
    shifts = res.summary["shifts"]
    assert [s["to_gear"] for s in shifts] == list(range(2, len(shifts) + 2)) and len(shifts) >= 3
    for s in shifts:
        assert s["rpm_before"] == pytest.approx(p.shift_schedule().upshift_rpm, rel=0.01)


def test_light_throttle_shifts_early(sedan, sedan_mp):
    """Constant throttle 0.3 from rest (a fifth of full-load torque): each upshift at the schedule's
    rpm for that load (economy)."""
    s = sedan.shift_schedule()
    share = _torque_share(sedan, 0.3)
    assert 0.18 < share < 0.22
    expected = s.upshift_rpm_light + (s.upshift_rpm - s.upshift_rpm_light) * (share / s.shift_load_throttle) ** 2
    tab = simulate(sedan_mp, VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0), lambda t, st: Controls(0.3, 0.0, 0.0),
                   60.0, 0.01)
    ups = np.flatnonzero(np.diff(tab["gear"]) > 0)
    assert len(ups) >= 3 and np.all(np.diff(tab["gear"]) >= 0)
    for i in ups:
        assert tab["rpm"][i] == pytest.approx(expected, rel=0.01)
    assert expected < 0.5 * s.upshift_rpm


def test_kickdown_on_a_climb_and_no_hunting_after_it(sedan_mp):
    """Full throttle in top gear at 25 m/s up 18 %: the car loses speed, so the gearbox kicks down
    (below 3,200 rpm, one gear per substep) until it climbs again, then holds the gear."""
    road = Road(grade=math.atan(0.18))
    s0 = VehicleState(0.0, 0.0, 0.0, 25.0, 0.0, 0.0, sedan_mp.top_gear)
    tab = simulate(sedan_mp, s0, lambda t, s: Controls(1.0, 0.0, 0.0), 20.0, 0.01, road)
    gears = tab["gear"]
    assert gears[0] == 5 and gears.min() <= 3
    assert np.all(np.diff(gears) <= 0)  # down only: no kickdown-upshift cycle
    assert tab["rpm"][-1] > 3200.0 and tab["ax"][-1] > -0.05  # in a gear that holds the climb


def test_no_kickdown_while_full_throttle_still_accelerates(sedan_mp):
    """Flooring it in top gear at 20 m/s on the flat (1,806 rpm, still accelerating): no kickdown."""
    s0 = VehicleState(0.0, 0.0, 0.0, 20.0, 0.0, 0.0, sedan_mp.top_gear)
    tab = simulate(sedan_mp, s0, lambda t, s: Controls(1.0, 0.0, 0.0), 5.0, 0.01)
    assert np.all(tab["gear"] == 5) and tab["vx"][-1] > 22.0


@pytest.mark.parametrize("preset", GEARED)
def test_no_hunting_at_constant_throttle(preset):
    """Steady cruise 5-40 m/s with the road-load throttle held: at most one gear change after settling."""
    mp = compile_params(load_preset(preset))
    for v in np.arange(5.0, 40.1, 2.5):
        gear = gear_for_speed(v, mp)
        throttle = min(pedals_for_force(required_force(v, 0.0, mp, Road()), v, gear, mp)[0], 1.0)
        tab = simulate(mp, _start(v, mp), lambda t, s: Controls(throttle, 0.0, 0.0), 90.0, 0.1)
        assert _changes(tab["gear"][tab["t"] > 30.0]) <= 1, (v, throttle)
        assert _changes(tab["gear"]) <= 3, (v, throttle)


@pytest.mark.parametrize("preset", GEARED)
def test_no_hunting_while_holding_speed(preset):
    """The speed controller holding 5-40 m/s on flat road and on 4 % / 8 % climbs: the throttle moves
    with the gear (more in a higher one), still at most one gear change after settling."""
    mp = compile_params(load_preset(preset))
    for grade in (0.0, 0.04, 0.08):
        road = Road(grade=math.atan(grade))
        for v in np.arange(5.0, 40.1, 5.0):
            tab = _hold(mp, v, 60.0, road)
            assert _changes(tab["gear"][tab["t"] > 20.0]) <= 1, (grade, v)
            # held, or the engine gives all it has (the city car cannot climb 4 % at 40 m/s)
            assert abs(tab["vx"][-1] - v) < 0.05 * v or tab["throttle"][-1] > 0.99, (grade, v)


@pytest.mark.parametrize("preset", GEARED)
def test_no_hunting_under_a_pumping_throttle(preset):
    """A driver stabbing the throttle 0 -> 1 -> 0 (as the co-simulation's speed controller does behind a
    wavering leader): full throttle that still accelerates does not kick down, a lift can only shift up,
    so the gears never go 5-3-5 (no shift delay is modelled)."""
    mp = compile_params(load_preset(preset))
    for v in (12.0, 20.0, 28.0):
        tab = simulate(mp, _start(v, mp), lambda t, s: Controls(1.0 if (t % 0.8) < 0.4 else 0.05, 0.0, 0.0),
                       30.0, 0.1)
        assert np.all(np.diff(tab["gear"]) >= 0), v  # speed rises: upshifts only, no 5-3-5


@pytest.mark.parametrize("preset", GEARED)
def test_gear_for_speed_agrees_with_the_schedule(preset):
    """Cruising in gear_for_speed(v, u) at throttle u below the kickdown band: no shift wanted."""
    mp = compile_params(load_preset(preset))
    for u in (0.0, 0.1, 0.3, 0.6, mp.kickdown_throttle):
        for v in np.arange(2.0, 45.0, 0.5):
            gear = gear_for_speed(float(v), mp, u)
            k = step_constants(Controls(u, 0.0, 0.0), mp, Road(), FloatOps, False)
            assert make_rates(mp, k, FloatOps)(float(v), 0.0, 0.0, gear).next_gear == gear, (u, v)
    assert gear_for_speed(120 / 3.6, mp) >= mp.top_gear - 1  # light load at 120 km/h: top or next-to-top


def test_old_files_load_with_a_sensible_default_schedule():
    p = load_preset("midsize-sedan")
    old = {k: v for k, v in p.model_dump(exclude_none=True).items()
           if k not in ("upshift_rpm_light", "upshift_rpm", "downshift_rpm_light", "downshift_rpm",
                        "shift_load_throttle", "kickdown_throttle")}
    q = type(p).model_validate(old)
    s = q.shift_schedule()
    assert s.upshift_rpm == pytest.approx(0.92 * 6500) and s.upshift_rpm_light == pytest.approx(800 + 0.25 * 5700)
    assert s.downshift_rpm_light * q.ratio_step() < s.upshift_rpm_light < s.upshift_rpm
    assert q.resolved()["downshift_rpm_light"] == s.downshift_rpm_light
    tab = _hold(compile_params(q), 120 / 3.6, 20.0)
    assert tab["rpm"][-1] <= 3500.0
    # an old file that set its (then load-independent) thresholds keeps them at full load
    r = with_overrides(q, {"upshift_rpm": 4500.0, "downshift_rpm": 2000.0}).shift_schedule()
    assert (r.upshift_rpm, r.downshift_rpm) == (4500.0, 2000.0) and r.downshift_rpm_light <= 2000.0


@pytest.mark.parametrize("overrides, message", [
    ({"downshift_rpm_light": 1500.0}, "downshift_rpm_light .* hunts"),
    ({"upshift_rpm_light": 6200.0}, "upshift_rpm_light"),
    ({"downshift_rpm_light": 3100.0}, "downshift_rpm_light"),
    ({"downshift_rpm_light": 500.0}, "idle_rpm"),
    ({"kickdown_throttle": 0.4}, "kickdown_throttle"),
    ({"shift_load_throttle": 0.0}, "shift_load_throttle"),
    ({"kickdown_throttle": 1.0}, "kickdown_throttle"),
])
def test_schedule_validation(overrides, message):
    with pytest.raises(InputError, match=message):
        with_overrides(load_preset("midsize-sedan"), overrides)


def test_lifting_off_holds_the_gear_for_engine_braking(sedan_mp):
    """Coasting from 15 m/s in 3rd (2,370 rpm, above the economy upshift): the gear is held (engine
    braking), while the same speed at light throttle shifts up to 4th; without engine drag the old
    schedule (economy upshift on lift-off) is kept."""
    state = VehicleState(0.0, 0.0, 0.0, 15.0, 0.0, 0.0, 2)
    coast = simulate(sedan_mp, state, lambda t, s: Controls(0.0, 0.0, 0.0), 3.0, 0.1)
    assert set(coast["gear"]) == {3}  # 1-based
    light = simulate(sedan_mp, state, lambda t, s: Controls(0.18, 0.0, 0.0), 3.0, 0.1)  # 7 % of full load
    assert light["gear"][-1] == 4
    no_drag = compile_params(with_overrides(load_preset("midsize-sedan"), {"engine_drag": None}))
    plain = simulate(no_drag, state, lambda t, s: Controls(0.0, 0.0, 0.0), 3.0, 0.1)
    assert plain["gear"][-1] == 4
