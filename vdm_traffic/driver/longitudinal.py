"""Longitudinal control: inverse-vehicle-model feedforward plus PI feedback on speed.

The pedals for the wanted acceleration come from the vehicle layer's inverse model
(`vehicle/inverse.py`: the model's own force terms, mapped to throttle through the full-load
wheel force of the current gear, or to brake through the brake force).
"""

from __future__ import annotations

from typing import NamedTuple

from pydantic import BaseModel, ConfigDict, Field

from vdm_traffic.vehicle.backend import FloatOps
from vdm_traffic.vehicle.dynamics import engine_drag_force
from vdm_traffic.vehicle.inverse import PedalMap, pedal_forces, pedals_for_force, required_force
from vdm_traffic.vehicle.state import ModelParams, Road


LOW_SPEED_PEDAL_BAND = 0.5  # m/s^2 added to pedal_band at standstill, fading out at COAST_MIN_SPEED
COAST_MIN_SPEED = 5.0  # m/s: slower, the brake does the stopping precisely
SHAPE_MIN_SPEED = 1.0  # m/s: slower (stopping, moving off), small speed errors are closed in one step (driver.drive)
STEADY_DEMAND = 0.5  # m/s^2: a demand below this holds a speed (the integral learns its error there)
SWITCH_FIRM = 1.0  # m/s^2 beyond coasting: a demand this firm moves the foot to the other pedal at once


class LongitudinalGains(BaseModel):
    """Speed-tracking gains (the defaults track SUMO's wanted speed well for passenger cars)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    kp: float = Field(1.5, ge=0, description="proportional gain on speed error, 1/s")
    ki: float = Field(0.3, ge=0, description="integral gain, 1/s^2")
    integral_limit: float = Field(2.0, gt=0, description="anti-windup bound on the integral term, m/s^2")
    hold_speed: float = Field(0.1, gt=0, description="below this with a ~zero target the brake holds the car, m/s")
    hold_brake: float = Field(0.4, ge=0, le=1, description="brake used to hold the car at standstill")
    max_jerk: float | None = Field(None, gt=0, description="limit on the change of the commanded acceleration, "
                                   "m/s^3 (none for manoeuvres; the co-simulation uses 10, a comfortable driver's "
                                   "jerk, tripled when the target asks for braking harder than hard_brake)")
    hard_brake: float = Field(3.0, gt=0, description="braking demand [m/s^2] from which the jerk limit is relaxed (safety first)")
    coast_band: float = Field(0.0, ge=0, description="deceleration demands up to this much beyond coasting are "
                              "left to coasting (no brake), m/s^2; with it the brake is released only once drive is asked for")
    pedal_band: float = Field(0.0, ge=0, description="hysteresis between the pedals, m/s^2: after the brake, drive "
                              "force only beyond m * pedal_band (below it neither pedal)")
    switch_speed_error: float = Field(0.0, ge=0, description="a demand for the other pedal than the one in use, "
                                      "lighter than SWITCH_FIRM beyond coasting, waits (coasting) until the speed is off "
                                      "the target by more than this, m/s (no pedal chatter around a target)")


class GainValues(NamedTuple):
    """`LongitudinalGains` as plain floats, in its field order, read once per driver (`gain_values`):
    a pydantic field read costs ~440 instructions (CPython 3.11), the per-step loop reads ten."""

    kp: float
    ki: float
    integral_limit: float
    hold_speed: float
    hold_brake: float
    max_jerk: float | None
    hard_brake: float
    coast_band: float
    pedal_band: float
    switch_speed_error: float


def gain_values(gains: LongitudinalGains | GainValues) -> GainValues:
    if isinstance(gains, GainValues):
        return gains
    return GainValues(gains.kp, gains.ki, gains.integral_limit, gains.hold_speed, gains.hold_brake, gains.max_jerk,
                      gains.hard_brake, gains.coast_band, gains.pedal_band, gains.switch_speed_error)


if GainValues._fields != tuple(LongitudinalGains.model_fields):
    raise ImportError("longitudinal.GainValues: LongitudinalGains changed its fields; update GainValues")


def shaped_demand(accel: float, reach: float, time_constant: float, band: float) -> float:
    """The acceleration demand [m/s^2] for closing a small speed error over `time_constant` s, not in
    one step: `accel` = (v_target - v) / reach is scaled by k = reach / time_constant within +-band,
    blended linearly from k band at band to 2 band at twice the band, and passed unchanged beyond
    (continuous: a jump at the band's edge was itself a jerk source; SUMO at its bounds, 2.6 and
    4.5 m/s^2, is followed as it asks).

    Why: with the vehicle an integrator (v' = a), a gain 1/T behind the demand low-pass tau is the
    loop tau s^2 + s + 1/T, damping zeta = 1 / (2 sqrt(tau / T)). With T = reach = 0.1 s and tau =
    0.4 s that is zeta 0.25 (44 % overshoot): the demand rang at ~0.8 Hz around coasting behind a
    leader, one brake pulse per cycle; T = 0.3 s with tau = 0.25 s gives zeta 0.55 (13 % overshoot)
    and passes SUMO's wish jitter (+-0.1 m/s per step) at a third."""
    if not reach < time_constant:
        return accel
    size = accel if accel >= 0.0 else -accel
    if size >= 2.0 * band:
        return accel
    k = reach / time_constant
    shaped = size * k if size <= band else band * k + (size - band) * (2.0 - k)
    return shaped if accel >= 0.0 else -shaped


class LongitudinalCommand(NamedTuple):
    throttle: float
    brake: float
    integral: float  # controller state: integral of the speed error, m/s * s, carried to the next call
    accel: float  # m/s^2, the acceleration commanded (for the jerk limit of the next call)
    braking: bool = False  # the brake is the pedal in use


def longitudinal_command(
    v: float,
    v_target: float,
    accel_target: float,
    gear: int,
    integral: float,
    dt: float,
    mp: ModelParams,
    road: Road,
    gains: LongitudinalGains | GainValues,
    accel_before: float = 0.0,
    braking: bool = False,
    no_drive: bool = False,
    pedals: PedalMap | None = None,
    turn_drag: float = 0.0,
) -> LongitudinalCommand:
    """Throttle and brake in [0, 1] to follow v_target [m/s] with feedforward accel_target [m/s^2];
    the commanded acceleration moves from `accel_before` by at most max_jerk * dt.

    Coast band: a wheel force between -F_drag - m coast_band and -F_drag (a deceleration a little
    beyond what the closed throttle gives: engine drag, rolling, air and grade) uses neither pedal
    above COAST_MIN_SPEED (below it the brake
    stops the car precisely: coasting there crept into a queue); the integral does not wind up
    over it. Hysteresis: the brake, once applied, stays the pedal in use until less than engine
    braking is asked for, and the throttle follows only for a drive force beyond m pedal_band (neither
    pedal in between: the car coasts on the engine's drag). Pedal switch: a demand for the other pedal
    lighter than SWITCH_FIRM beyond coasting is left to coasting while the speed is within
    switch_speed_error of v_target (a driver moves the foot for a speed that is off, not for every
    wobble of the demand). no_drive: a drive force is not applied (coasting instead), a braking
    demand is. pedals: `inverse.pedal_map(mp)` of a caller that drives the same car every period (the
    same numbers through one float-only call, `inverse.pedal_forces`). turn_drag: the tires' cornering drag
    [N] the wheel force need not give (`inverse.cornering_drag`; the wanted acceleration includes it)."""
    kp, ki, integral_limit, hold_speed, hold_brake, max_jerk, hard_brake, coast_band, pedal_band, switch_error = (
        gains if type(gains) is GainValues else gain_values(gains))
    if v_target <= hold_speed and v <= hold_speed:
        return LongitudinalCommand(0.0, hold_brake, 0.0, 0.0, True)  # stand still: hold, no creep
    error = v_target - v
    ki_term = ki * integral
    accel = accel_target + kp * error + ki_term
    if max_jerk is not None:
        step = max_jerk * (3.0 if accel_target < -hard_brake else 1.0) * dt
        change = accel - accel_before  # rate_limit(accel_before, accel, step) inline
        accel = accel_before + (-step if change < -step else step if change > step else change)
    if pedals is None:
        force = required_force(v, accel, mp, road)
        drag = engine_drag_force(v, gear, mp, FloatOps)  # N: what the closed throttle gives (0 without engine drag)
        full = None
        mass = mp.mass
    else:  # the same three forces, floats only
        force, drag, full = pedal_forces(v, accel, gear, road.grade, pedals)
        mass = pedals.mass
    if turn_drag:
        force += turn_drag
    coasting = False
    # wider at low speed (creeping up a queue: SUMO's wish steps by a few tenths; a driver rolls on the brake)
    slow = 1.0 - v / COAST_MIN_SPEED if v < COAST_MIN_SPEED and pedal_band > 0.0 else 0.0  # (none for manoeuvres)
    band = mass * (pedal_band + LOW_SPEED_PEDAL_BAND * slow)
    if no_drive and force >= -drag:
        coasting = True
    elif braking:
        coasting = -drag <= force < band  # released the brake; the throttle only for a real drive demand
    elif force < -drag:
        coasting = v > COAST_MIN_SPEED and force > -drag - mass * coast_band
    throttle, brake = (0.0, 0.0) if coasting else pedals_for_force(force, v, gear, mp, drag, full)
    # the other pedal for a light demand only once the speed is off the target by more than switch_error
    if brake > 0.0 and not braking:
        if force > -drag - mass * SWITCH_FIRM and v - v_target < switch_error:
            throttle, brake, coasting = 0.0, 0.0, True
    elif throttle > 0.0 and braking:
        if force < mass * SWITCH_FIRM - drag and v_target - v < switch_error:
            throttle, brake, coasting = 0.0, 0.0, True
    saturated = throttle > 1.0 or brake > 1.0
    # the integral learns a steady speed error (an inverse-model or grade mismatch at a held target); on a
    # target that moves (a braking or accelerating ramp) v_target - v is the ramp's lead of a dt, not an
    # error: integrated, each ramp wound it up by -a dt per second (Monaco: -3 m/s s after 14 stops, 0.9 m/s^2
    # less of every acceleration SUMO asked for)
    if (not saturated and not coasting and -STEADY_DEMAND < accel_target < STEADY_DEMAND
            and abs(ki_term + ki * error * dt) <= integral_limit):
        integral += error * dt  # anti-windup: integrate only while the actuators can respond
    # the brake stays the pedal in use while the car coasts after it (the hysteresis holds until the throttle)
    return LongitudinalCommand(throttle if throttle < 1.0 else 1.0, brake if brake < 1.0 else 1.0, integral, accel,
                               brake > 0.0 or (braking and coasting))
