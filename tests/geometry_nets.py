"""Road geometry as SUMO draws it, built at test time with netconvert (no files committed): isolated
polyline kinks, one curve drawn at several vertex spacings, an S-curve, a hairpin and a right
turn at a city junction. One lane of 3.2 m unless said; the ego (midsize-sedan, sigma 0) drives alone."""

from __future__ import annotations

import math
from pathlib import Path

from sumo_nets import EGO_TYPE, _netconvert, _scenario

LANE_WIDTH = 3.2


def _shape(points) -> str:
    return " ".join(f"{x:.3f},{y:.3f}" for x, y in points)


def _single_edge(folder: Path, points, speed: float, duration: float, width: float = LANE_WIDTH) -> Path:
    """One edge `r` along `points` (its shape), the ego departing at full speed at its start."""
    folder.mkdir(parents=True, exist_ok=True)
    (x0, y0), (x1, y1) = points[0], points[-1]
    _netconvert(folder, f"""\
        <node id="a" x="{x0:.3f}" y="{y0:.3f}"/>
        <node id="b" x="{x1:.3f}" y="{y1:.3f}"/>
        """, f"""\
        <edge id="r" from="a" to="b" numLanes="1" speed="{speed}" width="{width}" shape="{_shape(points)}"/>
        """)
    return _scenario(folder, f"""\
        {EGO_TYPE}
        <vehicle id="ego" type="ego_type" depart="0" departSpeed="max"><route edges="r"/></vehicle>
        """, duration, 'id = "ego"\npreset = "midsize-sedan"')


def kink(folder: Path, degrees: float, leg: float = 400.0, speed: float = 33.33) -> Path:
    """A straight road with one polyline corner of `degrees` halfway (legs of `leg` m)."""
    t = math.radians(degrees)
    pts = [(0.0, 0.0), (leg, 0.0), (leg + leg * math.cos(t), leg * math.sin(t))]
    return _single_edge(folder, pts, speed, 2 * leg / speed + 15.0)


def arc_points(radius: float, degrees: float, spacing: float, lead: float = 300.0):
    """Straight `lead` m, an arc (left) of `radius` and `degrees` with a vertex every `spacing` m
    (the last vertex at the arc's end), straight `lead` m on."""
    arc = radius * math.radians(degrees)
    n = max(int(math.ceil(arc / spacing)), 1)
    pts = [(-lead, 0.0), (0.0, 0.0)]
    pts += [(radius * math.sin(a / radius), radius - radius * math.cos(a / radius))
            for a in (arc * k / n for k in range(1, n + 1))]
    end = math.radians(degrees)
    x, y = pts[-1]
    return pts + [(x + lead * math.cos(end), y + lead * math.sin(end))]


def curve(folder: Path, spacing: float, radius: float = 150.0, degrees: float = 90.0, speed: float = 27.78) -> Path:
    """One curve drawn with a vertex every `spacing` m."""
    pts = arc_points(radius, degrees, spacing)
    return _single_edge(folder, pts, speed, 120.0)


def s_curve(folder: Path, radius: float = 80.0, degrees: float = 50.0, spacing: float = 10.0,
            speed: float = 22.22, second_radius: float | None = None, straight: float = 30.0) -> Path:
    """Left arc, `straight` m, right arc of `second_radius` (default: the same radius; vertex every `spacing` m)."""
    pts = arc_points(radius, degrees, spacing, lead=200.0)[:-1]
    x, y = pts[-1]
    h = math.radians(degrees)
    x, y = x + straight * math.cos(h), y + straight * math.sin(h)
    pts.append((x, y))
    radius = radius if second_radius is None else second_radius
    arc = radius * h
    n = max(int(math.ceil(arc / spacing)), 1)
    cx, cy = x + radius * math.sin(h), y - radius * math.cos(h)  # centre to the right
    for k in range(1, n + 1):
        a = h - h * k / n
        pts.append((cx - radius * math.sin(a), cy + radius * math.cos(a)))
    x, y = pts[-1]
    pts.append((x + 200.0, y))
    return _single_edge(folder, pts, speed, 90.0)


def hairpin(folder: Path, radius: float = 15.0, spacing: float = 3.0, speed: float = 16.67) -> Path:
    """A 180 degree turn of `radius` between two 200 m straights."""
    pts = arc_points(radius, 180.0, spacing, lead=200.0)
    return _single_edge(folder, pts, speed, 90.0)


def city_right_turn(folder: Path) -> Path:
    """A four-arm priority junction of two-lane city streets (13.89 m/s); the ego comes from the
    west and turns right (south) through netconvert's internal lanes."""
    folder.mkdir(parents=True, exist_ok=True)
    _netconvert(folder, """\
        <node id="w" x="-250" y="0"/>
        <node id="c" x="0" y="0" type="priority"/>
        <node id="e" x="250" y="0"/>
        <node id="s" x="0" y="-250"/>
        <node id="n" x="0" y="250"/>
        """, """\
        <edge id="wc" from="w" to="c" numLanes="2" speed="13.89" priority="3"/>
        <edge id="cw" from="c" to="w" numLanes="2" speed="13.89" priority="3"/>
        <edge id="ce" from="c" to="e" numLanes="2" speed="13.89" priority="3"/>
        <edge id="ec" from="e" to="c" numLanes="2" speed="13.89" priority="3"/>
        <edge id="sc" from="s" to="c" numLanes="2" speed="13.89" priority="1"/>
        <edge id="cs" from="c" to="s" numLanes="2" speed="13.89" priority="1"/>
        <edge id="nc" from="n" to="c" numLanes="2" speed="13.89" priority="1"/>
        <edge id="cn" from="c" to="n" numLanes="2" speed="13.89" priority="1"/>
        """)
    return _scenario(folder, f"""\
        {EGO_TYPE}
        <vehicle id="ego" type="ego_type" depart="0" departLane="0" departSpeed="max"><route edges="wc cs"/></vehicle>
        """, 60.0, 'id = "ego"\npreset = "midsize-sedan"')
