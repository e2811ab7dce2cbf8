"""Lateral control: Stanley path tracking at the front axle with curvature feedforward.

Hoffmann et al. (2007), "Autonomous automobile trajectory tracking for off-road driving",
eq. (1): delta = psi_e + atan(k e_fa / v), plus feedforward atan(L kappa), yaw-rate damping
and a small integral on the offset that removes the understeer-induced steady offset.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from pydantic import BaseModel, ConfigDict, Field

from vdm_traffic.vehicle.state import ModelParams


class LateralGains(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    k_offset: float = Field(2.0, ge=0, description="Stanley gain on the front-axle offset, 1/s")
    k_heading: float = Field(1.0, ge=0, description="gain on the heading error")
    k_yaw_damping: float = Field(0.05, ge=0, description="yaw-rate damping, s (delta -= k (r - v kappa))")
    k_integral: float = Field(0.5, ge=0, description="integral gain on the offset, rad/(m s)")
    integral_limit: float = Field(0.05, gt=0, description="bound of the integral term, rad")
    soft_speed: float = Field(1.0, gt=0, description="softening speed in atan(k e / (v + v_s)), m/s")


class LateralCommand(NamedTuple):
    steer: float  # [-1, 1]
    integral: float  # integral of the offset, m s


def lateral_command(
    offset: float,
    heading_error: float,
    curvature: float,
    v: float,
    yaw_rate: float,
    integral: float,
    dt: float,
    mp: ModelParams,
    gains: LateralGains,
) -> LateralCommand:
    """Normalised steer for a front-axle offset [m, + = left of the path], heading error
    [rad, vehicle minus path, + = CCW], path curvature [1/m, + = left turn] at speed v [m/s]."""
    integral_term = max(-gains.integral_limit, min(gains.integral_limit, gains.k_integral * integral))
    delta = (
        math.atan(mp.wheelbase * curvature)
        - gains.k_heading * heading_error
        - math.atan(gains.k_offset * offset / (abs(v) + gains.soft_speed))
        - gains.k_yaw_damping * (yaw_rate - v * curvature)
        - integral_term
    )
    steer = delta / mp.max_steer
    if -1.0 < steer < 1.0 and v > gains.soft_speed:
        integral += offset * dt
    return LateralCommand(max(-1.0, min(1.0, steer)), integral)
