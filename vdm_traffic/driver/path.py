"""Reference paths through consecutive lane centrelines, and projection onto them.

A `LanePath` is one polyline through the lanes ahead of the ego (junction-internal lanes
included), with the arc length s along it. Headings and curvatures are taken over short
chords (+-`chord` m), so polyline corners do not reach the controller as steps.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from typing import NamedTuple, Protocol, Sequence

import numpy as np

from vdm_traffic.vehicle.backend import clip

_GRID = 1.0  # m, spacing of the precomputed heading/curvature samples
_CURVATURE_SPAN = 4.0  # m, curvature = heading change over +-span


class LaneNetwork(Protocol):
    """What the path planner needs from SUMO (see `sumo.adapter.Sumo`)."""

    def lane_shape(self, lane: str) -> tuple[tuple[float, float], ...]: ...
    def lane_links(self, lane: str) -> tuple[tuple[str, str], ...]: ...
    def lane_edge(self, lane: str) -> str: ...


_new_tuple = tuple.__new__  # what a NamedTuple's own __new__ calls, without its Python frame


class Projection(NamedTuple):
    s: float  # m along the path
    offset: float  # m, + = left of the path
    segment: int  # index of the nearest segment (a hint for the next projection)


class _LazyGrid:
    """`LanePath._heading` / `_curvature`: both 1 m grids computed on the first read of either, then plain
    instance attributes (which a non-data descriptor leaves to the instance: a `DrivePath` sets its own).
    Not `__getattr__`: a class with one has none of its attribute reads specialised by CPython 3.11
    (~4x slower each, ~40 of them per ego-step on the planner's, driver's and row's paths)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, path: "LanePath | None", owner: type | None = None) -> list[float]:
        if path is None:
            return self  # type: ignore[return-value]
        path._heading, path._curvature = _grids(path.s, path.xs, path.ys, path.length, path.chord)
        return path.__dict__[self.name]


class LanePath:
    """Polyline through `lanes` (in driving order); points in the network frame (m)."""

    _heading = _LazyGrid()  # rad per 1 m of arc length (computed on first use)
    _curvature = _LazyGrid()  # 1/m per 1 m of arc length

    def __init__(self, lanes: Sequence[str], points: Sequence[tuple[float, float]], lane_starts: Sequence[float],
                 chord: float = 2.0) -> None:
        pts = [points[0]]
        for p in points[1:]:
            if math.hypot(p[0] - pts[-1][0], p[1] - pts[-1][1]) > 1e-6:
                pts.append(p)
        if len(pts) < 2:
            raise ValueError(f"path through {list(lanes)} has no length")
        self.lanes = tuple(lanes)
        self.edges: frozenset[str] = frozenset()  # the edges of `lanes` (set by build_path)
        self.lane_starts = tuple(lane_starts)  # s at which each lane begins
        self.xs = [p[0] for p in pts]
        self.ys = [p[1] for p in pts]
        self.s = [0.0]
        for i in range(1, len(pts)):
            self.s.append(self.s[-1] + math.hypot(self.xs[i] - self.xs[i - 1], self.ys[i] - self.ys[i - 1]))
        self.length = self.s[-1]
        self.chord = chord
        self._caps: dict[tuple[float, float], list[float]] = {}
        # _heading and _curvature (1 m grids) are computed on first use (_LazyGrid): a centreline
        # path the planner only smooths (reference.drive_path) never needs them

    def point(self, s: float) -> tuple[float, float]:
        """Point at arc length s (clamped to the path; extrapolated linearly past the ends)."""
        i = min(max(bisect_right(self.s, s) - 1, 0), len(self.s) - 2)
        ds = self.s[i + 1] - self.s[i]
        f = (s - self.s[i]) / ds
        return self.xs[i] + f * (self.xs[i + 1] - self.xs[i]), self.ys[i] + f * (self.ys[i + 1] - self.ys[i])

    def _grid(self, values: list[float], s: float) -> float:
        g = s / _GRID
        last = len(values) - 2
        if g <= 0.0:
            return values[0]
        if g >= last + 1:
            return values[-1]
        i = int(g)
        return values[i] + (g - i) * (values[i + 1] - values[i])

    def speed_cap(self, s: float, lateral_accel: float, decel: float) -> float:
        """Highest speed [m/s] at s from which the curves ahead can be taken at `lateral_accel`
        [m/s^2] when braking at `decel` [m/s^2] before them (v^2 = a_y / |kappa| per grid point,
        then v_i^2 <= v_(i+1)^2 + 2 decel ds backwards)."""
        key = (lateral_accel, decel)
        cap = self._caps.get(key)
        if cap is None:
            v2 = lateral_accel / np.maximum(np.abs(np.asarray(self._curvature)), 1e-6)
            # v2_i = min over j >= i of (v2_j + 2 decel (s_j - s_i)): a reversed running minimum
            ramp = 2.0 * decel * _GRID * np.arange(v2.size)
            v2 = np.minimum.accumulate((v2 + ramp)[::-1])[::-1] - ramp
            cap = self._caps[key] = np.sqrt(v2).tolist()
        i = clip(int(s / _GRID), 0, len(cap) - 1)
        return cap[i]

    def heading(self, s: float) -> float:
        """Direction of the chord from s - chord to s + chord [rad, CCW from +x, unwrapped along the path]."""
        return self._grid(self._heading, s)

    def curvature(self, s: float) -> float:
        """Heading change per metre over +-4 m [1/m, + = left turn]."""
        return self._grid(self._curvature, s)

    def heading_curvature(self, s: float, s_curve: float) -> tuple[float, float]:
        """(heading at s, curvature at s_curve)."""
        return self.heading(s), self.curvature(s_curve)

    def peak_curvature(self, s1: float, s2: float, s3: float) -> float:
        """Of the curvatures at s1, s2, s3 the largest in magnitude (the first on ties), 1/m."""
        kappa = self.curvature(s1)
        for k in (self.curvature(s2), self.curvature(s3)):
            if abs(k) > abs(kappa):
                kappa = k
        return kappa

    def project(self, x: float, y: float, hint: int | None = None) -> Projection:
        """Nearest point of the path to (x, y). With `hint` (the segment of the last projection)
        it walks from there to the segment containing the foot point: O(1) per control step."""
        xs, ys = self.xs, self.ys
        n = len(xs) - 1
        i = self._nearest_segment(x, y) if hint is None else 0 if hint < 0 else n - 1 if hint >= n else hint
        first = i
        ax, ay = xs[i], ys[i]  # _foot(xs, ys, i, x, y) inline (the common case: the hint's segment)
        dx, dy = xs[i + 1] - ax, ys[i + 1] - ay
        t = ((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy)
        if t > 1.0:  # ahead of this segment: walk forward
            while i < n - 1:
                t_next = _foot(xs, ys, i + 1, x, y)
                if t_next < 0.0:  # outside a corner: its vertex is nearest
                    t = 1.0
                    break
                i, t = i + 1, t_next
                if t <= 1.0:
                    break
        elif t < 0.0:  # behind it: walk back
            while i > 0:
                t_prev = _foot(xs, ys, i - 1, x, y)
                if t_prev > 1.0:
                    t = 0.0
                    break
                i, t = i - 1, t_prev
                if t >= 0.0:
                    break
        if 0.0 <= t <= 1.0 and (t < 0.5 and i > 0 or t >= 0.5 and i < n - 1):
            # inside a corner the neighbour's foot may lie on it too: take the nearer one
            k = i - 1 if t < 0.5 else i + 1
            bx, by = xs[k], ys[k]  # _foot(xs, ys, k, x, y) inline (once per control step)
            ex, ey = xs[k + 1] - bx, ys[k + 1] - by
            tk = ((x - bx) * ex + (y - by) * ey) / (ex * ex + ey * ey)
            if 0.0 <= tk <= 1.0 and _dist2(xs, ys, k, tk, x, y) < _dist2(xs, ys, i, t, x, y):
                i, t = k, tk
        if i != first:  # (the hint's segment: ax, ay, dx, dy are its own already)
            ax, ay = xs[i], ys[i]
            dx, dy = xs[i + 1] - ax, ys[i + 1] - ay
        d2 = (x - ax - t * dx) ** 2 + (y - ay - t * dy) ** 2  # _dist2(xs, ys, i, t, x, y) inline
        s_path = self.s
        return _new_tuple(Projection, (s_path[i] + t * (s_path[i + 1] - s_path[i]),
                                       math.copysign(math.sqrt(d2), dx * (y - ay) - dy * (x - ax)), i))

    def _nearest_segment(self, x: float, y: float) -> int:
        """Index of the segment nearest to (x, y): a full search (after a path is built)."""
        xs, ys = self.xs, self.ys
        best, best_i = math.inf, 0
        for i in range(len(xs) - 1):
            ax, ay = xs[i], ys[i]
            dx, dy = xs[i + 1] - ax, ys[i + 1] - ay
            t = min(max(((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy), 0.0), 1.0)
            d2 = (x - ax - t * dx) ** 2 + (y - ay - t * dy) ** 2
            if d2 < best:
                best, best_i = d2, i
        return best_i

    def lane_at(self, s: float) -> str:
        return self.lanes[max(bisect_right(self.lane_starts, s) - 1, 0)]


def unwrap(p: np.ndarray) -> np.ndarray:
    """np.unwrap(p) of a 1-d float array (period 2 pi, discontinuity pi), the same operations
    without its generic-axis and dtype handling (two per path build, ~5x faster)."""
    dd = p[1:] - p[:-1]
    if (np.abs(dd) < math.pi).all():  # no jump (a smooth line's headings; nan takes the general way): all
        up = np.array(p, dtype=float)  # corrections are 0.0, and adding them is adding 0.0 (-0.0 becomes 0.0)
        up[1:] = p[1:] + 0.0
        return up
    ddmod = np.mod(dd + math.pi, 2.0 * math.pi) - math.pi
    ddmod[(ddmod == -math.pi) & (dd > 0)] = math.pi  # a jump of exactly +pi stays +pi
    correction = ddmod - dd
    correction[np.abs(dd) < math.pi] = 0.0
    up = np.array(p, dtype=float)
    up[1:] = p[1:] + correction.cumsum()
    return up


def _grids(s: list[float], xs: list[float], ys: list[float], length: float, chord: float) -> tuple[list[float], list[float]]:
    """Heading (unwrapped, over +-chord) and curvature (heading change over +-_CURVATURE_SPAN) on a
    1 m grid: O(1) lookups in the control loop."""
    n = int(length / _GRID) + 2
    grid = np.arange(n) * _GRID
    s_arr, x_arr, y_arr = np.asarray(s), np.asarray(xs), np.asarray(ys)
    ahead, behind = _extrapolated(grid + chord, s_arr, x_arr, y_arr), _extrapolated(grid - chord, s_arr, x_arr, y_arr)
    heading = unwrap(np.arctan2(ahead[1] - behind[1], ahead[0] - behind[0]))
    k = int(round(_CURVATURE_SPAN / _GRID))
    padded = np.concatenate([np.full(k, heading[0]), heading, np.full(k, heading[-1])])
    return heading.tolist(), ((padded[2 * k:] - padded[:-2 * k]) / (2 * k * _GRID)).tolist()


def _foot(xs: list[float], ys: list[float], i: int, x: float, y: float) -> float:
    """Parameter t of the foot of (x, y) on segment i (0 at its start, 1 at its end)."""
    ax, ay = xs[i], ys[i]
    dx, dy = xs[i + 1] - ax, ys[i + 1] - ay
    return ((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy)


def _dist2(xs: list[float], ys: list[float], i: int, t: float, x: float, y: float) -> float:
    ax, ay = xs[i], ys[i]
    return (x - ax - t * (xs[i + 1] - ax)) ** 2 + (y - ay - t * (ys[i + 1] - ay)) ** 2


def _extrapolated(q: np.ndarray, s: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points at arc lengths q, linear past both ends (like `LanePath.point`)."""
    xs, ys = np.interp(q, s, x), np.interp(q, s, y)
    lo, hi = q < s[0], q > s[-1]
    for mask, i0, i1, ref in ((lo, 0, 1, s[0]), (hi, -2, -1, s[-1])):
        if mask.any():
            ds = s[i1] - s[i0]
            xs[mask] = x[i1 if ref == s[-1] else i0] + (q[mask] - ref) * (x[i1] - x[i0]) / ds
            ys[mask] = y[i1 if ref == s[-1] else i0] + (q[mask] - ref) * (y[i1] - y[i0]) / ds
    return xs, ys


def plan_lanes(net: LaneNetwork, start_lane: str, route: Sequence[str], route_index: int,
               min_length: float, preferred: Sequence[str] = ()) -> list[str]:
    """Lanes from `start_lane` along the route (internal lanes included) covering >= min_length m.

    Where a lane links to several lanes of the next route edge, the one in `preferred` (SUMO's
    best continuation, normal lanes) is taken. Stops early at the route's end or where the lane
    does not reach the next route edge (the lane-change model will ask for a change before).
    """
    preferred = set(preferred)
    lanes = [start_lane]
    length = shape_length(net.lane_shape(start_lane))
    edge_index = _edge_index(route, net.lane_edge(start_lane), route_index)
    current = start_lane
    while length < min_length:
        if current.startswith(":"):  # inside a junction: an internal lane has one way out
            links = net.lane_links(current)
            if not links:
                break
            nxt, via = links[0]
            chain = _through_junction(net, via, nxt)
        else:
            if edge_index + 1 >= len(route):
                break
            target_edge = route[edge_index + 1]
            options = [(to, via) for to, via in net.lane_links(current) if net.lane_edge(to) == target_edge]
            if not options:
                break
            nxt, via = next((o for o in options if o[0] in preferred), options[0])
            chain = _through_junction(net, via, nxt)
        for lane in chain:
            lanes.append(lane)
            length += shape_length(net.lane_shape(lane))
        current = chain[-1]
        if not current.startswith(":"):
            edge_index = _edge_index(route, net.lane_edge(current), edge_index)
    return lanes


def _through_junction(net: LaneNetwork, via: str, target: str) -> list[str]:
    """The internal lanes from `via` to `target` (a left turn may cross an internal junction:
    its first internal lane links to the target through a second one), then `target`."""
    chain: list[str] = []
    while via and via not in chain and len(chain) < 8:
        chain.append(via)
        links = net.lane_links(via)
        via = links[0][1] if links and links[0][0] == target else ""
    return chain + [target]


def build_path(net: LaneNetwork, lanes: Sequence[str], chord: float = 2.0) -> LanePath:
    points: list[tuple[float, float]] = []
    starts: list[float] = []
    s = 0.0
    for lane in lanes:
        shape = net.lane_shape(lane)
        if points:
            s += math.hypot(shape[0][0] - points[-1][0], shape[0][1] - points[-1][1])
        starts.append(s)
        s += shape_length(shape)
        points.extend(shape)
    path = LanePath(lanes, points, starts, chord)
    path.edges = frozenset(net.lane_edge(lane) for lane in lanes)
    return path


def shape_length(shape: Sequence[tuple[float, float]]) -> float:
    """Length [m] of a polyline (a lane shape)."""
    return sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(shape, shape[1:]))


def _edge_index(route: Sequence[str], edge: str, start: int) -> int:
    """Index of `edge` in the route at or after `start` (internal edges keep `start`)."""
    if edge.startswith(":"):
        return start
    for i in range(max(start, 0), len(route)):
        if route[i] == edge:
            return i
    return start
