"""Longitudinal comfort of the driver (no SUMO): coast band, hysteresis between the pedals, jerk limit.

Known answers from the road load written out here independently of the inverse model:
coasting in gear on a flat road decelerates at (0.5 rho A C_d v^2 + f_r m g + F_drag) / m, with the
engine's drag F_drag = G T_drag(G v / r_w) / (eta r_w) read from the preset's table by hand."""

from __future__ import annotations

import math

import pytest

from test_engine_drag import drag_by_hand
from vdm_traffic.driver.driver import COSIM_LONGITUDINAL, DriverConfig
from vdm_traffic.driver.longitudinal import SWITCH_FIRM, LongitudinalGains, longitudinal_command, shaped_demand
from vdm_traffic.vehicle.params import load_preset
from vdm_traffic.vehicle.state import GRAVITY, Road

# the co-simulation's pedal logic without the PI part: the demand is the feedforward alone (and the
# bands alone: the speed tolerance of a pedal switch is tested on its own below)
GAINS = LongitudinalGains(**{**COSIM_LONGITUDINAL, "kp": 0.0, "ki": 0.0, "max_jerk": None, "switch_speed_error": 0.0})
SWITCH = LongitudinalGains(**{**COSIM_LONGITUDINAL, "kp": 0.0, "ki": 0.0, "max_jerk": None})


SEDAN = load_preset("midsize-sedan")


def _coast_decel(mp, v, gear=3):
    return (mp.aero * v * v + mp.rolling * mp.mass * GRAVITY + drag_by_hand(SEDAN, v, gear)) / mp.mass


def _cmd(mp, v, accel, braking=False, gains=GAINS, gear=3, v_target=None):
    return longitudinal_command(v, v if v_target is None else v_target, accel, gear, 0.0, 0.1, mp, Road(), gains,
                                accel_before=accel, braking=braking)


@pytest.mark.parametrize("v", [3.0, 15.0])
def test_a_light_demand_moves_the_foot_only_for_a_speed_that_is_off(sedan_mp, v):
    """The other pedal than the one in use, for a demand lighter than SWITCH_FIRM beyond coasting,
    only once the speed is off the target by more than switch_speed_error (0.2 m/s); a firm demand at once."""
    a0 = _coast_decel(sedan_mp, v)
    tol = COSIM_LONGITUDINAL["switch_speed_error"]
    light_brake, light_drive = -a0 - 0.6, 0.3  # m/s^2: beyond the coast and pedal bands, lighter than firm
    # throttle in use: a light braking demand with the speed within the tolerance coasts ...
    for excess in (0.0, 0.1, tol - 0.01):
        assert _cmd(sedan_mp, v, light_brake, gains=SWITCH, v_target=v - excess)[:2] == (0.0, 0.0)
    # ... beyond it the brake gives the whole demand, as without the rule
    off = _cmd(sedan_mp, v, light_brake, gains=SWITCH, v_target=v - tol - 0.01)
    assert off.brake == pytest.approx(_cmd(sedan_mp, v, light_brake, v_target=v - tol - 0.01).brake) and off.brake > 0
    # a firm demand brakes at once, whatever the speed error
    firm = -a0 - SWITCH_FIRM - 0.05
    assert _cmd(sedan_mp, v, firm, gains=SWITCH).brake == pytest.approx(sedan_mp.mass * (SWITCH_FIRM + 0.05)
                                                                         / sedan_mp.brake_force, rel=1e-6)
    # brake in use: the same for the throttle (the car coasts, the brake stays the pedal in use)
    held = _cmd(sedan_mp, v, light_drive, braking=True, gains=SWITCH, v_target=v + tol - 0.01)
    assert (held.throttle, held.brake, held.braking) == (0.0, 0.0, True)
    assert _cmd(sedan_mp, v, light_drive, braking=True, gains=SWITCH, v_target=v + tol + 0.01).throttle > 0.0
    assert _cmd(sedan_mp, v, SWITCH_FIRM + 0.05, braking=True, gains=SWITCH).throttle > 0.0
    # the pedal in use is not held back: light demands for it act as before
    assert _cmd(sedan_mp, v, light_brake, braking=True, gains=SWITCH).brake > 0.0
    assert _cmd(sedan_mp, v, light_drive, gains=SWITCH).throttle > 0.0


def test_pedal_chatter_around_a_target_is_gone(sedan_mp):
    """A demand alternating around zero each step at 3 m/s in first gear (no engine braking there: the
    freewheel; below 5 m/s no coast band): without the switch tolerance every step moves the foot."""
    def switches(gains):
        braking, n, last = False, 0, 0
        for k in range(50):
            cmd = longitudinal_command(3.0, 3.0 + (0.05 if k % 2 else -0.05), (0.8 if k % 2 else -0.8), 0, 0.0, 0.1,
                                       sedan_mp, Road(), gains, accel_before=0.0, braking=braking)
            braking = cmd.braking
            pedal = 1 if cmd.throttle > 0.02 else (-1 if cmd.brake > 0.02 else 0)
            if pedal and last and pedal != last:
                n += 1
            last = pedal or last
        return n
    assert switches(GAINS) >= 40
    assert switches(SWITCH) == 0


def test_coast_band_leaves_small_decelerations_to_road_load(sedan_mp):
    v = 15.0
    a0 = _coast_decel(sedan_mp, v)
    band = COSIM_LONGITUDINAL["coast_band"]
    assert 0.1 < a0 - drag_by_hand(SEDAN, v, 3) / sedan_mp.mass < 0.3  # a midsize sedan at 54 km/h: ~0.15 m/s^2 of rolling and air
    assert 0.35 < a0 < 0.5  # and ~0.28 m/s^2 of engine braking in 4th at 1,700 rpm
    for a in (-a0 - 0.01, -a0 - 0.5 * band, -a0 - band + 0.01):
        cmd = _cmd(sedan_mp, v, a)
        assert (cmd.throttle, cmd.brake, cmd.braking) == (0.0, 0.0, False)
    beyond = _cmd(sedan_mp, v, -a0 - band - 0.05)
    # beyond the band the brake gives the whole demand: m (a + a0) = -brake F_brake
    assert beyond.brake == pytest.approx(sedan_mp.mass * (band + 0.05) / sedan_mp.brake_force, rel=1e-6)
    assert beyond.braking


def test_after_the_brake_the_throttle_waits_for_a_real_drive_demand(sedan_mp):
    v = 15.0
    a0 = _coast_decel(sedan_mp, v)
    band = COSIM_LONGITUDINAL["pedal_band"]
    # braking, a demand just above coasting: the brake is released, the throttle stays off, and the
    # brake stays the pedal in use while the car coasts (the hysteresis holds until the throttle)
    for a in (-a0 + 0.01, -a0 + band - 0.01):
        cmd = _cmd(sedan_mp, v, a, braking=True)
        assert (cmd.throttle, cmd.brake, cmd.braking) == (0.0, 0.0, True)
    # a small deceleration demand still brakes while the brake is the pedal in use (no coast band then)
    assert _cmd(sedan_mp, v, -a0 - 0.05, braking=True).brake == pytest.approx(
        sedan_mp.mass * 0.05 / sedan_mp.brake_force, rel=1e-6)
    # less deceleration than the closed throttle gives, but no drive force: the car coasts on the drag
    assert _cmd(sedan_mp, v, -a0 + band + 0.05, braking=True)[:2] == (0.0, 0.0)
    # the throttle comes back for a drive force beyond m pedal_band (air and rolling overcome)
    a_road = a0 - drag_by_hand(SEDAN, v, 3) / sedan_mp.mass
    assert _cmd(sedan_mp, v, -a_road + band - 0.01, braking=True)[:2] == (0.0, 0.0)
    assert _cmd(sedan_mp, v, -a_road + band + 0.01, braking=True).throttle > 0.0
    # without the brake in use a small demand above coasting opens the throttle at once
    assert _cmd(sedan_mp, v, -a0 + 0.05).throttle > 0.0


def test_no_drive_coasts_instead_of_the_throttle_and_still_brakes(sedan_mp):
    """Behind a braking leader (planner: Plan.coast) no drive force is applied; more deceleration
    than coasting gives is still braked."""
    v = 15.0
    a0 = _coast_decel(sedan_mp, v)
    for a in (-a0 + 0.05, 0.0, 1.0):
        cmd = longitudinal_command(v, v, a, 3, 0.0, 0.1, sedan_mp, Road(), GAINS, accel_before=a, no_drive=True)
        assert (cmd.throttle, cmd.brake) == (0.0, 0.0)
    cmd = longitudinal_command(v, v, -a0 - 0.5, 3, 0.0, 0.1, sedan_mp, Road(), GAINS, accel_before=-a0 - 0.5,
                               no_drive=True)
    assert cmd.brake == pytest.approx(sedan_mp.mass * 0.5 / sedan_mp.brake_force, rel=1e-6)


def test_low_speed_stops_with_the_brake_but_keeps_the_hysteresis(sedan_mp):
    v = 3.0  # below the coasting speed: no coast band (coasting there crept into a queue)
    a0 = _coast_decel(sedan_mp, v)
    band = COSIM_LONGITUDINAL["pedal_band"]
    stop = _cmd(sedan_mp, v, -a0 - 0.05)
    assert stop.brake == pytest.approx(sedan_mp.mass * 0.05 / sedan_mp.brake_force, rel=1e-6)
    assert _cmd(sedan_mp, v, -a0 + band - 0.02, braking=True)[:2] == (0.0, 0.0)
    # the manoeuvres' gains (no bands) keep the exact inverse
    plain = _cmd(sedan_mp, v, -a0 + 0.02, braking=True, gains=LongitudinalGains(kp=0.0, ki=0.0))
    assert plain.throttle > 0.0 and plain.brake == 0.0


def test_hard_braking_sets_in_fast_and_is_left_at_the_comfortable_rate(sedan_mp):
    gains = LongitudinalGains(kp=0.0, ki=0.0, max_jerk=10.0)  # hard_brake 3 m/s^2
    onset = longitudinal_command(10.0, 10.0, -4.5, 2, 0.0, 0.1, sedan_mp, Road(), gains, accel_before=0.0)
    assert onset.accel == pytest.approx(-30.0 * 0.1)
    release = longitudinal_command(10.0, 10.0, 0.0, 2, 0.0, 0.1, sedan_mp, Road(), gains, accel_before=-4.5)
    assert release.accel == pytest.approx(-4.5 + 10.0 * 0.1)


def _overshoot(filter_time, time_constant, dt=0.1, step=0.1):
    """Speed overshoot of an ideal integrator (v' = a) towards a step in v_target, the demand shaped
    (shaped_demand) and low-passed as drive() does for small demands."""
    v = a = top = 0.0
    for _ in range(300):
        shaped = shaped_demand((step - v) / dt, dt, time_constant, 1.5)
        a += (shaped - a) * min(dt / filter_time, 1.0)
        v += a * dt
        top = max(top, v)
    return (top - step) / step


def _second_order_overshoot(filter_time, time_constant):
    """tau s^2 + s + 1/T: zeta = 1 / (2 sqrt(tau / T)), overshoot exp(-pi zeta / sqrt(1 - zeta^2))."""
    zeta = 1.0 / (2.0 * math.sqrt(filter_time / time_constant))
    return math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta))


def test_small_demands_close_the_speed_error_well_damped():
    cfg = DriverConfig()
    old = _overshoot(0.4, 0.1)  # one-step gain behind a 0.4 s low-pass (before): zeta 0.25
    new = _overshoot(cfg.accel_filter_time, cfg.speed_time_constant)
    assert old == pytest.approx(_second_order_overshoot(0.4, 0.1), abs=0.05) and old > 0.4
    assert new == pytest.approx(_second_order_overshoot(cfg.accel_filter_time, cfg.speed_time_constant), abs=0.05)
    assert new < 0.15


def test_demand_shaping_is_continuous_and_leaves_large_demands_alone():
    k = 0.1 / 0.3
    assert shaped_demand(0.9, 0.1, 0.3, 1.5) == pytest.approx(0.9 * k)
    assert shaped_demand(-0.9, 0.1, 0.3, 1.5) == pytest.approx(-0.9 * k)
    for edge in (1.5, 3.0):  # both ends of the blend: no jump
        assert shaped_demand(edge - 1e-9, 0.1, 0.3, 1.5) == pytest.approx(shaped_demand(edge + 1e-9, 0.1, 0.3, 1.5))
    assert shaped_demand(3.0, 0.1, 0.3, 1.5) == pytest.approx(3.0)
    assert shaped_demand(-4.5, 0.1, 0.3, 1.5) == -4.5  # SUMO braking at its bound: as asked
    assert shaped_demand(1.0, 0.5, 0.3, 1.5) == 1.0  # already closed over more than the time constant


def test_creeping_up_a_queue_stays_on_the_brake(sedan_mp):
    """After braking, a small drive demand re-engages the throttle at speed but not at a crawl:
    the pedal band widens by LOW_SPEED_PEDAL_BAND towards standstill (SUMO's wish steps by a few
    tenths when it creeps a car up a queue); pulling away at SUMO's acceleration still drives."""
    from vdm_traffic.driver.longitudinal import LOW_SPEED_PEDAL_BAND
    wish = GAINS.pedal_band + 0.3 * LOW_SPEED_PEDAL_BAND  # a demand between the two bands, beyond road load
    wish += _coast_decel(sedan_mp, 10.0)
    assert _cmd(sedan_mp, 10.0, wish, braking=True, gear=3).throttle > 0.0
    assert _cmd(sedan_mp, 1.0, wish - _coast_decel(sedan_mp, 10.0) + _coast_decel(sedan_mp, 1.0), braking=True,
                gear=0).throttle == 0.0
    assert _cmd(sedan_mp, 1.0, 2.6, braking=True, gear=0).throttle > 0.0


@pytest.mark.parametrize("v, shaped", [(3.0, True), (12.0, True), (0.8, False)])
def test_small_speed_errors_are_closed_over_the_time_constant_from_walking_pace(sedan_mp, v, shaped):
    """drive(): a small demand (a 0.1 m/s over-speed, 1 m/s^2 as a one-step demand) is closed over
    speed_time_constant (shaped_demand) from 1 m/s up, then low-passed; below 1 m/s (stopping, moving off)
    it is followed as SUMO asks. Shaping began at 5 m/s before: at 3 m/s in a junction turn, with the
    body-frame speed creeping up ~0.15 m/s while coasting in first gear, the one-step demand was a firm
    brake pulse (Monaco: 6 of its 51 switches)."""
    from vdm_traffic.driver.driver import DriverMemory, drive
    from vdm_traffic.driver.path import LanePath
    from vdm_traffic.vehicle.inverse import understeer_gradient
    from vdm_traffic.vehicle.state import VehicleState
    cfg = DriverConfig()
    path = LanePath(["l"], [(float(x), 0.0) for x in range(0, 201, 10)], [0.0])
    state = VehicleState(50.0, 0.0, 0.0, v, 0.0, 0.0, 1)
    act = drive(0.0, state, v - 0.1, 0.1, path, DriverMemory(), sedan_mp, Road(), cfg, understeer_gradient(sedan_mp), 0.1)
    one_step = -0.1 / 0.1
    demand = shaped_demand(one_step, 0.1, cfg.speed_time_constant, cfg.accel_filter_band) if shaped else one_step
    # the low-pass from a zero demand before: one step of dt / accel_filter_time
    assert act.memory.accel_ff == pytest.approx(demand * 0.1 / cfg.accel_filter_time, rel=1e-9)


def test_the_cornering_drag_is_not_braked_for_again(sedan_mp):
    """turn_drag [N], the tires' cornering drag, is force the pedals need not give: braking for -3 m/s^2 with
    300 N of it is the brake for -3 + 300 / m without it (the vehicle model's x balance has both)."""
    gains = LongitudinalGains(**COSIM_LONGITUDINAL)
    with_drag = longitudinal_command(15.0, 14.7, -3.0, 3, 0.0, 0.1, sedan_mp, Road(), gains, -3.0, True,
                                     turn_drag=300.0)
    shifted = longitudinal_command(15.0, 14.7, -3.0 + 300.0 / sedan_mp.mass, 3, 0.0, 0.1, sedan_mp, Road(), gains,
                                   -3.0 + 300.0 / sedan_mp.mass, True)
    plain = longitudinal_command(15.0, 14.7, -3.0, 3, 0.0, 0.1, sedan_mp, Road(), gains, -3.0, True)
    assert with_drag.brake == pytest.approx(shifted.brake, rel=1e-9) and with_drag.brake < plain.brake


def test_a_braking_ramp_leaves_no_integral_behind_and_a_held_speed_still_learns_its_error(sedan_mp):
    """On a ramp (braking at 2.2 m/s^2: the target is the speed to reach by the end of each step) the
    speed error v_target - v is the ramp's lead of a dt, not an error: integrated, it wound up by
    -a dt per second and took ki times that off every acceleration SUMO asked for afterwards (Monaco:
    -3 m/s s after 14 stops, 0.9 of SUMO's 1.95 m/s^2). At a held target the integral still removes a
    steady error (an ideal car v' = a - 0.3 m/s^2)."""
    gains = LongitudinalGains(**COSIM_LONGITUDINAL)
    dt, v, integral, accel, braking = 0.1, 20.0, 0.0, 0.0, False
    for _ in range(50):
        cmd = longitudinal_command(v, v - 2.2 * dt, -2.2, 4, integral, dt, sedan_mp, Road(), gains, accel, braking)
        v, integral, accel, braking = v + cmd.accel * dt, cmd.integral, cmd.accel, cmd.braking
    assert v < 20.0 - 2.2 * 4.0 and integral == 0.0  # braked down the ramp; nothing learnt from its lead
    rate = longitudinal_command(v, v, 1.95, 3, integral, dt, sedan_mp, Road(), gains, 1.95)
    assert rate.accel == pytest.approx(1.95, abs=1e-12)  # SUMO's dawdled mean, as asked
    v, integral, accel, braking = 20.0, 0.0, 0.0, False
    for _ in range(600):
        cmd = longitudinal_command(v, 20.0, (20.0 - v) / dt, 4, integral, dt, sedan_mp, Road(), gains, accel, braking)
        v, integral, accel, braking = v + (cmd.accel - 0.3) * dt, cmd.integral, cmd.accel, cmd.braking
    # without the integral the bias would leave 0.3 / (1 / dt + kp) = 0.026 m/s: learnt, under half of that
    assert abs(20.0 - v) < 0.5 * 0.3 / (1.0 / dt + gains.kp) and gains.ki * integral > 0.2
