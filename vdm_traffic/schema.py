"""The recording schema, defined once: every table writer, reader, test and the docs use it.

A trajectory row is one ego at one time. `MOTION` is the part a vehicle model alone produces
(the manoeuvre tables have exactly these columns); `TRAJECTORY` adds the ego's id and what
SUMO says about its surroundings. Frames: x, y at the centre of gravity in SUMO's network
frame; yaw counter-clockwise from +x; vx, vy in the body frame; SI units, radians.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import pyarrow as pa


class Column(NamedTuple):
    name: str
    type: pa.DataType
    unit: str  # "" for dimensionless, ids and flags
    description: str


F, S, B, I = pa.float64(), pa.string(), pa.bool_(), pa.int32()

MOTION: tuple[Column, ...] = (
    Column("x", F, "m", "centre of gravity, network frame"),
    Column("y", F, "m", "centre of gravity, network frame"),
    Column("yaw", F, "rad", "heading, counter-clockwise from +x (east)"),
    Column("vx", F, "m/s", "longitudinal velocity, body frame"),
    Column("vy", F, "m/s", "lateral velocity, body frame, + left"),
    Column("yaw_rate", F, "rad/s", "yaw rate, + counter-clockwise"),
    Column("ax", F, "m/s^2", "longitudinal acceleration dvx/dt - r vy"),
    Column("ay", F, "m/s^2", "lateral acceleration dvy/dt + r vx"),
    Column("throttle", F, "", "throttle pedal, 0..1"),
    Column("brake", F, "", "brake pedal, 0..1"),
    Column("steer", F, "", "normalised steering command, -1..1, + left"),
    Column("delta", F, "rad", "road wheel angle"),
    Column("gear", I, "", "gear, 1 = first"),
    Column("rpm", F, "1/min", "engine speed"),
    Column("f_drive", F, "N", "drive force at the wheels"),
    Column("f_brake", F, "N", "brake force"),
    Column("f_aero", F, "N", "aerodynamic drag"),
    Column("f_roll", F, "N", "rolling resistance"),
    Column("f_grade", F, "N", "grade force m g sin(grade), + uphill"),
    Column("f_yf", F, "N", "front axle lateral force"),
    Column("f_yr", F, "N", "rear axle lateral force"),
)

_TIME = Column("t", F, "s", "simulation time")
CONTEXT: tuple[Column, ...] = (  # what SUMO says about the ego and its surroundings
    Column("z", F, "m", "SUMO's elevation of the vehicle"),
    Column("edge", S, "", "SUMO edge id"),
    Column("lane", S, "", "SUMO lane id ('' off the network)"),
    Column("lane_pos", F, "m", "SUMO's position of the front bumper along the lane"),
    Column("lateral_offset", F, "m", "SUMO's lateral offset of the front bumper from the lane centre, + left (nan off "
           "the network, and where SUMO clamped a position beyond the lane's end: measured off its end point)"),
    Column("v_desired", F, "m/s", "SUMO's wanted speed for this time (getSpeedWithoutTraCI)"),
    Column("leader", S, "", "SUMO's leader id ('' none)"),
    Column("gap", F, "m", "SUMO's gap to the leader (front bumper + minGap to its rear), nan without one"),
    Column("leader_speed", F, "m/s", "the leader's speed, nan without one"),
    Column("slope", F, "rad", "SUMO's slope, + uphill (nan off the network: the grade holds its last value)"),
    Column("grade", F, "rad", "the filtered, clamped grade the model used"),
    Column("in_junction", B, "", "on a junction-internal lane or a normal lane shorter than 10 m"),
    Column("lane_change", B, "", "the driver is changing lanes"),
    Column("curve_limited", B, "", "the driver drives slower than SUMO wants, for a curve ahead"),
    Column("path_curvature", F, "1/m", "curvature the driver planned its speed for: the reference path's largest over the body (CoG to front bumper) and the steering's preview point, as the CoG turns (tighter than the bumper's line at low speed), + left (nan: none)"),
    Column("v_curve", F, "m/s", "the speed the reference path's curves allow at the end of the coming step (nan: none)"),
)
TRAJECTORY: tuple[Column, ...] = (_TIME, Column("ego", S, "", "ego vehicle id"), *MOTION, *CONTEXT)
MANEUVER: tuple[Column, ...] = (_TIME, *MOTION)

TRAJECTORY_COLUMNS = tuple(c.name for c in TRAJECTORY)
MOTION_COLUMNS = tuple(c.name for c in MOTION)
MANEUVER_COLUMNS = tuple(c.name for c in MANEUVER)
STRING_COLUMNS = frozenset(c.name for c in TRAJECTORY if c.type == S)

# the parts of a row are built by field name, and a row is (t, ego, *MotionValues, *SumoContext),
# the order TRAJECTORY is defined in: a value cannot land in another column
TrajectoryRow = NamedTuple("TrajectoryRow", [(c.name, Any) for c in TRAJECTORY])  # type: ignore[misc]
MotionValues = NamedTuple("MotionValues", [(c.name, Any) for c in MOTION])  # type: ignore[misc]
SumoContext = NamedTuple("SumoContext", [(c.name, Any) for c in CONTEXT])  # type: ignore[misc]


def arrow_schema(columns: tuple[Column, ...] = TRAJECTORY) -> pa.Schema:
    return pa.schema([pa.field(c.name, c.type, metadata={"unit": c.unit, "description": c.description})
                      for c in columns])


def markdown_table(columns: tuple[Column, ...] = TRAJECTORY) -> str:
    """The columns as a Markdown table (docs/cosim.md carries it; a test keeps them equal)."""
    lines = ["| column | type | unit | description |", "|---|---|---|---|"]
    lines += [f"| `{c.name}` | {c.type} | {c.unit or '-'} | {c.description} |" for c in columns]
    return "\n".join(lines)
