"""SUMO's wanted speed read as the speed to reach one step from now (docs/cosim.md, "SUMO's wanted
speed"): its bounds as rates, the leader asked for the present state, the landing on the allowed
speed, and the intention without Krauss' dawdle noise. Pure functions: speeds in m/s, accelerations
in m/s^2, dt in s."""

from __future__ import annotations

import math

from vdm_traffic.driver.driver import DriverConfig, DriverMemory

FILTER_MIN_SPEED = 5.0  # m/s: below it SUMO's wish is followed unfiltered behind a leader closer than FILTER_GAP
FILTER_GAP = 20.0  # m
FILTER_STOP_SPEED = 1.0  # m/s: below it (stopping, moving off) SUMO's wish is followed unfiltered


BOUND_BAND = 1e-3  # m/s: a wish this close to a bound is at it


def wish_bound(v_wanted: float, v_then: float, accel: float, decel: float, dt: float) -> int:
    """Where SUMO's wish `v_wanted` (computed from speed `v_then`) sits in Krauss' band
    [v_then - decel dt, v_then + accel dt]: +1 at the acceleration bound, -1 at (or below) the
    deceleration bound, 0 inside (an absolute target)."""
    if v_wanted >= v_then + accel * dt - BOUND_BAND:
        return 1
    if v_wanted <= v_then - decel * dt + BOUND_BAND:
        return -1
    return 0


def next_target_speed(v_wanted: float, v_then: float, v_now: float, accel: float, decel: float, dt: float,
                      mean_accel: float | None = None) -> float:
    """The speed to reach one step from now, from SUMO's wanted speed.

    SUMO computed `v_wanted` (getSpeedWithoutTraCI) during the last step from the state it had
    then (speed `v_then`): Krauss-style, v_wanted = clip(v_free, v_then - decel dt, v_then + accel dt).
    Where it is inside that band it is an absolute target (speed limit, safe speed behind a
    leader) and is followed as such; where it sits at a bound SUMO is accelerating or braking
    as hard as it allows, and that rate is applied from the present speed. (Taking the value
    as the next target everywhere halves every braking; taking its rate everywhere
    oscillates at speed limits.) `accel` is the bound as the wish reaches it (with Krauss'
    dawdling, (1 - sigma) times the vType's); with `mean_accel` (the dawdled mean, (1 - sigma/2)
    times it) SUMO accelerating is followed at that mean, not at each step's random draw.
    """
    return sumo_target(v_wanted, v_then, v_now, accel, decel, dt, mean_accel)[0]


def sumo_target(v_wanted: float, v_then: float, v_now: float, accel: float, decel: float, dt: float,
                mean_accel: float | None = None) -> tuple[float, bool]:
    """(next_target_speed(...), wish_bound(...) != 0): the speed to reach one step from now and whether
    SUMO's wish sits at a bound (a rate, not a target), in one call with one bound test (the planner's,
    every step; the same comparisons and numbers)."""
    if v_wanted >= v_then + accel * dt - BOUND_BAND:
        return v_now + (v_wanted - v_then if mean_accel is None else mean_accel * dt), True
    if v_wanted <= v_then - decel * dt + BOUND_BAND:
        v = v_now + (v_wanted - v_then)
        return (v if v > 0.0 else 0.0), True
    return v_wanted, False


def follow_target(v_wanted: float, v_then: float, v_now: float, follow_then: float, follow_now: float,
                  accel: float, decel: float, dt: float,
                  mean_accel: float | None = None) -> tuple[float, bool] | None:
    """The speed to reach one step from now behind the leader, from SUMO's car-following model asked
    for the present state (`follow_now`: followSpeed at the ego's speed now, the gap now and the
    leader's speed now), and whether that is at SUMO's acceleration or deceleration bound (a rate
    from the present speed); None where the leader did not bind SUMO's last wish.

    Why: SUMO's wish `v_wanted` is one step old (computed from speed `v_then`, the gap then). A
    vehicle following it one step late brakes one step longer than SUMO's own vehicle would, lands
    below SUMO's plan, is asked to accelerate, closes in, is asked to brake: stop-and-go at SUMO's
    bounds, a pedal switch each time. Asking the same model for the present state takes the step
    of delay out of that loop. The leader bound the wish if it lies between followSpeed then
    (`follow_then`, at most v_then + a dt) and that less Krauss' dawdle (up to sigma a dt; `accel`
    and `mean_accel` give sigma a = 2 (mean_accel - accel)). Other limits (lights, junctions, speed
    limits) keep the one-step-old reading (next_target_speed). At SUMO's acceleration bound the rate
    is its dawdled mean. Inside the bounds the safe speed carries the leader's own speed jitter (its
    dawdling), which the planner's intention filter takes out as it does from SUMO's wish."""
    if not (math.isfinite(follow_then) and math.isfinite(follow_now)):
        return None
    dawdle = 2.0 * (mean_accel - accel) * dt if mean_accel is not None else 0.0
    tol = BOUND_BAND
    floor = v_then - decel * dt  # SUMO never asks for a negative speed: max(., 0.0) inline
    floor = 0.0 if 0.0 > floor else floor
    if not (follow_then - dawdle - tol <= v_wanted <= follow_then + tol or
            (follow_then < floor and v_wanted <= floor + tol)):
        return None
    # wish_bound(follow_now, v_now, accel, decel, dt) inline
    if follow_now >= v_now + accel * dt - BOUND_BAND:
        # (never beyond the safe speed asked now: the rate over it rang, 2.3 / 1.3 m/s^2 by turns)
        v_rate = v_now + (mean_accel if mean_accel is not None else accel) * dt
        return (v_rate if v_rate < follow_now else follow_now), True
    if follow_now <= v_now - decel * dt + BOUND_BAND:
        return (follow_now if follow_now > 0.0 else 0.0), True
    return follow_now, False


def land_on(v_target: float, v_top: float, v: float, accel: float, lag: float, jerk: float, dt: float) -> float:
    """The target one step ahead [m/s], accelerating at `accel` [m/s^2] towards the speed limit
    `v_top`, so that the acceleration ends at the limit with at most `jerk` [m/s^3] through a
    first-order lag `lag` [s] (the demand low-pass): a <= sqrt(2 jerk (v_top - v - accel lag)).

    Why: SUMO accelerates up to the limit and stops there within a step; a vehicle whose
    acceleration falls at a limited jerk, behind a lag, overshoots the limit by a^2 / (2 jerk) +
    a lag (0.3 m/s from 2.5 m/s^2 at 10 m/s^3) and then brakes (a brake pulse after each
    acceleration in Hamburg, the roundabout, Ingolstadt). A rate (SUMO at its bound, followed without
    the low-pass) lands through no lag but its own steps: a descent of the acceleration in steps of
    jerk dt overshoots by a^2 / (2 jerk) + a dt / 2, so its `lag` is dt / 2 (the demand low-pass's
    time constant there made the bound bite and let go by turns: 1.6 / 0.6 m/s^2 on Monaco)."""
    if not v_target > v or not v_top > v:
        return v_target
    room = v_top - v - (accel * lag if accel > 0.0 else 0.0)
    v_land = v + math.sqrt(2.0 * jerk * room) * dt if room > 0.0 else v
    return v_land if v_land < v_target else v_target


def intention(v_sumo: float, memory: DriverMemory, cfg: DriverConfig, dt: float,
              at_bound: bool = False, gap: float = math.nan, decay_band: tuple[float, float] | None = None) -> float:
    """SUMO's intention without its noise. Krauss' dawdling only ever lowers the wish, by a
    random amount up to sigma accel dt in each step: the intention holds the recent top of the
    wish (it rises with SUMO's wish at once and sinks at no more than intent_decay) but stays
    within intent_band above it, so a real drop (braking for a leader, a light) passes with at
    most the band's lag. SUMO's wish is taken as it is where SUMO accelerates or brakes at its bound
    (its wish is then a rate from the present speed), below FILTER_STOP_SPEED (stopping, moving off),
    and below FILTER_MIN_SPEED behind a leader closer than FILTER_GAP m (`gap`, nan: none; creeping up
    a queue, where the wish's steps are the leader's). Without a leader close the jitter is filtered
    down to FILTER_STOP_SPEED: in a junction turn at 3 m/s SUMO's wish alternates 3.12 / 3.19 m/s,
    and taken as it is, a one-step demand of 1 m/s^2 each time, it had the car braking and
    accelerating by turns (Monaco's hairpin, 4 pedal switches in 4 s). `decay_band`: (cfg.intent_decay,
    cfg.intent_band) read once by a caller that plans every step (`planner.PlanSettings`)."""
    f = memory.v_intent
    slow = v_sumo < FILTER_MIN_SPEED and (v_sumo < FILTER_STOP_SPEED or gap < FILTER_GAP)
    if not math.isfinite(f) or slow or at_bound:
        return v_sumo
    decay, band = (cfg.intent_decay, cfg.intent_band) if decay_band is None else decay_band
    f = f - decay * dt  # min(max(v_sumo, f - decay dt), v_sumo + band) inline (the same picks, NaN and ties alike)
    f = f if f > v_sumo else v_sumo
    top = v_sumo + band
    return top if top < f else f  # (the planner keeps it in memory.v_intent)


LAND_AHEAD = 2.0  # s: an acceleration lands on the lowest allowed speed of the lanes within this much driving


def allowed_speed(cache: dict[str, float], net, lane: str, speed_factor: float, max_speed: float) -> float:
    """The speed [m/s] SUMO lets the vehicle drive on `lane`: its limit x the vehicle's speed factor, at most
    the vType's maxSpeed (inf off the network); `cache` holds it per lane (static)."""
    if not lane:
        return math.inf
    v = cache.get(lane)
    if v is None:
        v = cache[lane] = min(net.lane_max_speed(lane) * speed_factor, max_speed)
    return v
