"""SUMO's pose conventions, in one place (pure functions, no libsumo import).

SUMO: position = front-bumper centre; angle = degrees clockwise from north.
Model: position = centre of gravity; yaw = radians counter-clockwise from +x (east).
"""

from __future__ import annotations

import math


def sumo_angle(yaw: float) -> float:
    """SUMO angle [deg, clockwise from north] of a heading yaw [rad, CCW from +x]."""
    return (90.0 - math.degrees(yaw)) % 360.0


def yaw_from_sumo_angle(angle: float) -> float:
    """Heading [rad, CCW from +x, in (-pi, pi]] of a SUMO angle [deg, clockwise from north]."""
    return math.remainder(math.radians(90.0 - angle), 2.0 * math.pi)


def front_from_cog(x: float, y: float, yaw: float, cog_to_front: float) -> tuple[float, float]:
    """Front-bumper centre of a vehicle whose CoG is at (x, y) with heading yaw."""
    return x + cog_to_front * math.cos(yaw), y + cog_to_front * math.sin(yaw)


def cog_from_front(x: float, y: float, yaw: float, cog_to_front: float) -> tuple[float, float]:
    """Centre of gravity of a vehicle whose front bumper is at (x, y) with heading yaw."""
    return x - cog_to_front * math.cos(yaw), y - cog_to_front * math.sin(yaw)
