"""Longitudinal control: inverse-vehicle-model feedforward plus PI feedback on speed.

The pedals for the wanted acceleration come from the vehicle layer's inverse model
(`vehicle/inverse.py`: the model's own force terms, mapped to throttle through the full-load
wheel force of the current gear, or to brake through the brake force).
"""

from __future__ import annotations

from typing import NamedTuple

from pydantic import BaseModel, ConfigDict, Field

from vdm_traffic.vehicle.backend import rate_limit
from vdm_traffic.vehicle.inverse import pedals_for_force, required_force
from vdm_traffic.vehicle.state import ModelParams, Road


class LongitudinalGains(BaseModel):
    """Speed-tracking gains (the defaults track SUMO's wanted speed well for passenger cars)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    kp: float = Field(1.5, ge=0, description="proportional gain on speed error, 1/s")
    ki: float = Field(0.3, ge=0, description="integral gain, 1/s^2")
    integral_limit: float = Field(2.0, gt=0, description="anti-windup bound on the integral term, m/s^2")
    hold_speed: float = Field(0.1, gt=0, description="below this with a ~zero target the brake holds the car, m/s")
    hold_brake: float = Field(0.4, ge=0, le=1, description="brake used to hold the car at standstill")
    max_jerk: float | None = Field(None, gt=0, description="limit on the change of the commanded acceleration, "
                                   "m/s^3 (default none: SUMO's Krauss intention itself jumps; 15 halves the jerk "
                                   "RMS behind a sigma 0.5 leader and doubles the speed-tracking error)")


class LongitudinalCommand(NamedTuple):
    throttle: float
    brake: float
    integral: float  # controller state: integral of the speed error, m/s * s, carried to the next call
    accel: float  # m/s^2, the acceleration commanded (for the jerk limit of the next call)


def longitudinal_command(
    v: float,
    v_target: float,
    accel_target: float,
    gear: int,
    integral: float,
    dt: float,
    mp: ModelParams,
    road: Road,
    gains: LongitudinalGains,
    accel_before: float = 0.0,
) -> LongitudinalCommand:
    """Throttle and brake in [0, 1] to follow v_target [m/s] with feedforward accel_target [m/s^2];
    the commanded acceleration moves from `accel_before` by at most max_jerk * dt."""
    if v_target <= gains.hold_speed and v <= gains.hold_speed:
        return LongitudinalCommand(0.0, gains.hold_brake, 0.0, 0.0)  # stand still: hold, no creep
    error = v_target - v
    ki_term = gains.ki * integral
    accel = accel_target + gains.kp * error + ki_term
    if gains.max_jerk is not None:
        accel = rate_limit(accel_before, accel, gains.max_jerk * dt)
    throttle, brake = pedals_for_force(required_force(v, accel, mp, road), v, gear, mp)
    saturated = throttle > 1.0 or brake > 1.0
    if not saturated and abs(ki_term + gains.ki * error * dt) <= gains.integral_limit:
        integral += error * dt  # anti-windup: integrate only while the actuators can respond
    return LongitudinalCommand(throttle if throttle < 1.0 else 1.0, brake if brake < 1.0 else 1.0, integral, accel)
