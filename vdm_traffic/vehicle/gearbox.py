"""The automatic gearbox's shift schedule."""

from __future__ import annotations

from vdm_traffic.vehicle.state import ModelParams


def gear_for_speed(v: float, mp: ModelParams) -> int:
    """The gear an automatic holds when cruising at v (0 = first): the highest one above the downshift rpm."""
    gear = mp.top_gear
    while gear > 0 and mp.ratios[gear] * v / mp.wheel_radius < mp.omega_down:
        gear -= 1
    return gear
