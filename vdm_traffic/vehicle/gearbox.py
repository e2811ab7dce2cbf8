"""The automatic gearbox's shift schedule: load-dependent shift speeds with hysteresis.

With u the share of full-load torque the throttle asks for, u = (u_t - r) / (1 - r) (u_t the
throttle, the engine's load signal; r = `ModelParams.drag_share`, the throttle that cancels the
engine's drag at the economy-upshift rpm, 0 without engine drag), held over an outer step, so the
thresholds are constants of the step:
    upshift above    w_up(u)   = w_up,light + (w_up,full - w_up,light) * min(u / u_load, 1)^2   (u > 0)
                 w_up,full on the overrun (u <= 0, with engine braking: the gear is held)
    downshift below  w_down,light, or while the car loses speed (v_x' < 0)
                     w_down(u) = w_down,light + (w_down,full - w_down,light) * clip((u - u_kd) / (1 - u_kd), 0, 1)
(engine speeds G v_x / r_w in rad/s; u_load = shift_load_throttle, u_kd = kickdown_throttle >= u_load).
Light throttle shifts up early (economy), full load late (near the rev limit); the downshift
speed stays at the lugging limit unless full throttle cannot hold the speed (kickdown on a
climb). One gear per substep at most. `params.VehicleParams` validates w_down * (largest ratio step) < w_up at both
ends (after a shift at a held throttle the other threshold is out of reach: no hunting).
Written on the backend interface (`xp`), so the same code runs traced, on floats and on arrays.
"""

from __future__ import annotations

from typing import Any

from vdm_traffic.vehicle.backend import FloatOps
from vdm_traffic.vehicle.state import ModelParams


def _torque_share(throttle: Any, mp: ModelParams) -> Any:
    """The share of full-load torque the throttle asks for, (u_t - r) / (1 - r): the schedule's load axis."""
    return (throttle - mp.drag_share) / (1.0 - mp.drag_share)


def _economy_upshift(share: Any, mp: ModelParams, xp: Any) -> Any:
    """w_up(u) [rad/s]: from the economy rpm at light load to the full-load rpm from u_load on."""
    load = xp.clip(share / mp.shift_load_throttle, 0.0, 1.0)
    return mp.omega_up_light + (mp.omega_up - mp.omega_up_light) * (load * load)


def shift_thresholds(throttle: Any, mp: ModelParams, xp: Any) -> tuple[Any, Any]:
    """(upshift, kickdown) engine speeds [rad/s] of the schedule at this throttle (the kickdown
    speed applies while the car loses speed, see `next_gear`). On the overrun (no drive asked for,
    u <= 0) a car with engine braking holds its gear up to the full-load upshift rpm: no upshift
    when the driver lifts before a bend or coasts down a hill (adaptive automatics' lift-off gear
    hold), so the engine keeps braking."""
    share = _torque_share(throttle, mp)
    up = _economy_upshift(share, mp, xp)
    up = xp.where((share > 0.0) | (mp.drag_share <= 0.0), up, mp.omega_up)
    kick = xp.clip((share - mp.kickdown_throttle) / (1.0 - mp.kickdown_throttle), 0.0, 1.0)
    return up, mp.omega_down_light + (mp.omega_down - mp.omega_down_light) * kick


def next_gear(gear: Any, omega: Any, dvx: Any, omega_up: Any, omega_kickdown: Any, mp: Any, xp: Any,
              kickdown: bool) -> Any:
    """The gear after the shift decision at engine speed omega [rad/s] and acceleration dvx [m/s^2]
    (one gear at most; mp: the `state.KernelConstants`). The kickdown speed replaces the lugging
    limit only while the car loses speed (dvx < 0): a gear that cannot hold the speed at full
    throttle (a climb). Full-throttle pulses that still accelerate do not kick down, so a driver
    lifting right after them cannot make the gearbox hunt (no shift delay is modelled)."""
    down = xp.where(dvx < 0.0, omega_kickdown, mp.omega_down_light) if kickdown else mp.omega_down_light
    return xp.where(omega > omega_up, xp.take(mp.gear_up, gear),
                    xp.where(omega < down, xp.take(mp.gear_down, gear), gear))


def gear_for_speed(v: float, mp: ModelParams, throttle: float = 0.0) -> int:
    """The gear the schedule holds when cruising at v [m/s] at this throttle (0 = first; default:
    light load): the one reached by accelerating gently from rest."""
    omega_up = _economy_upshift(_torque_share(throttle, mp), mp, FloatOps)
    per_ratio = v * (1.0 / mp.wheel_radius)
    gear = 0
    while gear < mp.top_gear and mp.ratios[gear] * per_ratio > omega_up:
        gear += 1
    return gear
