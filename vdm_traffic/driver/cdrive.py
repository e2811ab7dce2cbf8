"""`driver.drive` in C: the same control period, compiled into a CPython extension (`vehicle.cbuild`).

The co-simulation calls `drive()` once per ego and SUMO step; in Python it costs ~15 us there (cold
caches between two SUMO steps), a fifth of the dynamic ego's cost per step. This module's C does the
same operations in the same order on the same doubles (no fused multiply-adds: `cbuild.FLAGS`; libm's
sin, cos, atan, tanh and pow, which Python's math and ** call too; CPython's own remainder), so the
controls, memory and offset are bit-identical (tests/test_cdrive.py, on random inputs and whole runs).

The C takes the common case: a smoothed path (`DrivePath`) with a projection hint, no lane change in
progress, no reaction delay, the settings of `drive_settings`. Everything else, and every input on
which Python raises (a division by zero, int() of a nan, an index out of range, a math domain error),
goes to the Python `drive()` with the same arguments: its result or its exception is the answer.
The extension's `drive` has `driver.drive`'s signature; `control_function()` picks it or the Python
one per VDM_TRAFFIC_KERNEL (`vehicle.kernels`: auto, python, c).
"""

from __future__ import annotations

from functools import cache
from pathlib import Path
from typing import Callable

from vdm_traffic.driver.driver import Actuation, DriverMemory, drive
from vdm_traffic.driver.longitudinal import (COAST_MIN_SPEED, LOW_SPEED_PEDAL_BAND, SHAPE_MIN_SPEED, STEADY_DEMAND,
                                             SWITCH_FIRM, GainValues)
from vdm_traffic.driver.reference import DrivePath
from vdm_traffic.vehicle.cbuild import C_SHARED, NAME_MARK, load_extension
from vdm_traffic.vehicle.kernels import choose_kernel
from vdm_traffic.vehicle.state import Controls

_CONSTANTS = {"COAST_MIN_SPEED": COAST_MIN_SPEED, "LOW_SPEED_PEDAL_BAND": LOW_SPEED_PEDAL_BAND,
              "SHAPE_MIN_SPEED": SHAPE_MIN_SPEED, "STEADY_DEMAND": STEADY_DEMAND, "SWITCH_FIRM": SWITCH_FIRM}


@cache
def c_source() -> str:
    """The extension's C (its module named NAME_MARK), with the longitudinal constants filled in (read once)."""
    source = (Path(__file__).with_name("cdrive.c")).read_text()
    for name, value in _CONSTANTS.items():
        source = source.replace(f"@{name}@", repr(float(value)))
    return source.replace("@SHARED@", C_SHARED).replace("@MODULE@", NAME_MARK)


def c_drive() -> Callable[..., Actuation]:
    """The compiled `drive` (raises cbuild.BuildError when it cannot be built here)."""
    module = load_extension(c_source())
    module._bind(drive, Controls, DriverMemory, Actuation, DrivePath, GainValues)
    return module.drive


def control_function() -> Callable[..., Actuation]:
    """`drive` for a loop that calls it every control period: the C one, or the Python one (see the module doc)."""
    return choose_kernel(c_drive, lambda: drive, "driver")
