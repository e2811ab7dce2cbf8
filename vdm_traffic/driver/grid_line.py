"""The per-step queries of a line sampled on an even grid of arc length (`reference.DrivePath`).

Node i sits at s_i = s_0 + i h; a value between nodes is interpolated linearly, and beyond the
ends it is the end value. The lookups run several times per ego and SUMO step (the planner's
speed profile, the driver's heading and curvature, the row's curvature; about nine per ego-step):
all go through the one interpolation `_grid`, without builtin min/max calls (a conditional is ~5x
cheaper in CPython 3.11). Writing each out in its method saved ~80 ns per lookup, under 1 % of an
ego-step: not worth four copies of it.
"""

from __future__ import annotations

import math


class GridLine:
    """Lookups on the attributes a `DrivePath` sets: `_s0`, `_h` (m), `xs` (its nodes), `_heading` (rad),
    `_curvature` (1/m), `offsets` (m), `profile` and `firm_profile` (m/s, or None)."""

    _s0: float
    _h: float
    xs: list[float]
    _heading: list[float]
    _curvature: list[float]
    profile: list[float] | None
    firm_profile: list[float] | None

    def _grid(self, values: list[float], s: float) -> float:
        """values at arc length s: linear between nodes, the end value beyond the ends."""
        g = (s - self._s0) / self._h
        if g <= 0.0:
            return values[0]
        last = len(values) - 1
        if g >= last:
            return values[last]
        i = int(g)
        return values[i] + (g - i) * (values[i + 1] - values[i])

    @property
    def node_spacing(self) -> float:
        return self._h

    def node_hint(self, s: float) -> int:
        """The segment index at arc length s (a projection hint): min(max(i, 0), n - 2) inline."""
        i, last = int((s - self._s0) / self._h), len(self.xs) - 2
        i = i if i > 0 else 0
        return i if i <= last else last

    def heading(self, s: float) -> float:
        """Heading of the line at s [rad, CCW from +x, unwrapped along the path]."""
        return self._grid(self._heading, s)

    def curvature(self, s: float) -> float:
        """Curvature of the line at s [1/m, + = left turn]."""
        return self._grid(self._curvature, s)

    def heading_curvature(self, s: float, s_curve: float) -> tuple[float, float]:
        """(heading at s, curvature at s_curve): the driver's two lookups per control period in one call."""
        return self._grid(self._heading, s), self._grid(self._curvature, s_curve)

    def peak_curvature(self, s1: float, s2: float, s3: float) -> float:
        """Of the curvatures at s1, s2, s3 the largest in magnitude (the first on ties), 1/m."""
        grid, values = self._grid, self._curvature
        kappa = grid(values, s1)
        k = grid(values, s2)
        if abs(k) > abs(kappa):
            kappa = k
        k = grid(values, s3)
        return k if abs(k) > abs(kappa) else kappa

    def offset_at(self, s: float) -> float:
        """Offset of the line from the centreline at s, m."""
        g = min(max((s - self._s0) / self._h, 0.0), len(self.offsets) - 1.0)
        i = min(int(g), len(self.offsets) - 2)
        return float(self.offsets[i] + (g - i) * (self.offsets[i + 1] - self.offsets[i]))

    def speed(self, s: float) -> float:
        """The speed the path allows at s (m/s, interpolated in arc length); inf without a profile."""
        values = self.profile
        return math.inf if values is None else self._grid(values, s)

    def top_speed(self, s1: float, s2: float) -> float:
        """The highest speed the path allows on its nodes from s1 to s2 (m/s; inf without a profile)."""
        values = self.profile
        if values is None:
            return math.inf
        last = len(values) - 1
        i, j = int((s1 - self._s0) / self._h), int((s2 - self._s0) / self._h) + 1
        return max(values[min(max(i, 0), last):min(max(j, 1), last + 1)])

    def firm_speed(self, s: float) -> float:
        """The highest speed at s (m/s) from which braking at the planner's firm rate reaches every speed
        the path allows ahead in time (`firm_profile`); inf without one."""
        values = self.firm_profile
        return math.inf if values is None else self._grid(values, s)

    def profile_speeds(self, s: float, s_body: float, s_lead: float) -> tuple[float, float, float, float]:
        """speed(s), speed(s_body), speed(s_lead), firm_speed(s): the planner's four reads per step in one call."""
        values, firm, grid = self.profile, self.firm_profile, self._grid
        if values is None:
            return math.inf, math.inf, math.inf, math.inf if firm is None else grid(firm, s)
        return grid(values, s), grid(values, s_body), grid(values, s_lead), math.inf if firm is None else grid(firm, s)

    def speed_cap(self, s: float, lateral_accel: float, decel: float) -> float:  # the old constant-a_y cap
        return self.speed(s)
