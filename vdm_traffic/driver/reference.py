"""The drivable reference path: a smooth line through the lane corridor, not SUMO's polyline.

SUMO draws lanes as polylines (OSM motorways: a 2-7 degree corner every 20-80 m; netconvert
junctions: zigzags of 0.5-2 m). Curvature read off such a drawing is the drawing's (theta /
chord at each vertex), not the road's. The reference path here is the lane centreline ahead,
resampled every `STEP` m, taken onto the drawing's arcs by q_i along the chord's normal m_i
(`drawn_arcs`: a curve's chords lie inside the road by their sagitta, its vertices on it), and
moved sideways by an offset d_i along the smoothed line's normal; the corridor is the drawn lane's:

    p_i = c_i + q_i m_i + d_i n_i,   |q_i + d_i| <= e_i = (lane width - vehicle width) / 2 - MARGIN

How the offsets are found (`smooth_offsets`): the centreline's segment headings psi are
averaged with a box kernel of length K convolved with a second box of RAMP K (a corner's
curvature becomes a trapezoid of the same area: curvature rises linearly, a clothoid-like
transition curve as in road design), and the line that has these headings is the
integral d = int (psi_smooth - psi) ds. Each node takes the longest kernel of KERNELS (no longer
than about KERNEL_TIME s of driving) whose line stays inside the corridor; where it leaves the
corridor the kernel is shortened locally, a few passes. A kink of theta is cut inside the
corridor with R ~ 8 e / theta^2 (one-sided: the line does not swing to the outside first), a
curve drawn with a vertex every 1, 2, 10 or 25 m gets the same smoothed curvature (within 5 % of
1/R over its interior, for R 60-400 m), and a long curve keeps its own curvature. This is the
moving-average form of the minimum-curvature line (Heilmeier et al. 2020, "Minimum curvature
trajectory planning and control for an autonomous race car", Vehicle System Dynamics 58(10), solve
a QP for it): no solver, ~1 ms for 600 m,
and the path is rebuilt every few seconds, never per step. A rebuilt path continues the one
driven so far (`drive_path`'s `previous`): the same line up to the ego, blended into the new one.

Arc length s on a `DrivePath` is the centreline's (s_i = s_0 + i h): lane starts, SUMO's
lane positions and the s of a path rebuilt from the same lanes agree with it.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy.linalg import LinAlgError, get_lapack_funcs

# LAPACK's dpbsv, the routine scipy.linalg.solveh_banded calls for a band of more than two rows (with
# check_finite=False and no overwrites, as here: the same call, without its validation and batching
# wrappers, ~0.2 ms per call)
_PBSV, = get_lapack_funcs(("pbsv",), (np.zeros((4, 1)), np.zeros(1)))

from vdm_traffic.driver.grid_line import GridLine
from vdm_traffic.driver.path import LanePath, unwrap

STEP = 1.0  # m, node spacing of the reference path
# kernel lengths tried, longest first (m): a corner's turn is spread over the longest that keeps
# the line inside the corridor
KERNELS = tuple(round(200.0 / 1.19 ** k, 1) for k in range(26))  # 200 m ... 2.6 m
RAMP = 0.2  # the second (ramp) kernel, as a share of the first: curvature rises linearly, no steps
MARGIN = 0.05  # m kept from the corridor's edge after the final clip
ARC_CHORDS = (30.0, 45.0)  # m: chords up to the first are taken as arcs of the road, from the second on as drawn
REFINE_CUTOFF = 40.0  # m: the smoothing spline over the kernel line removes ripples shorter than this


def _moving_average(v: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average over `width` samples (odd), ends padded with the end values."""
    k = width // 2
    if k <= 0:
        return v.copy()
    n = len(v)
    c = np.empty(n + 2 * k + 1)  # [0, k x v[0], v, k x v[-1]], summed up in place
    c[0] = 0.0
    c[1:k + 1] = v[0]
    c[k + 1:k + 1 + n] = v
    c[k + 1 + n:] = v[-1]
    np.cumsum(c, out=c)
    return (c[2 * k + 1:] - c[:-2 * k - 1]) / (2 * k + 1)


def _median(a: np.ndarray) -> float:
    """np.median of a 1-d float array, the same value (the same partition and mean of the middle
    pair, nan if any is nan) without np.median's generic-axis overhead (several per path build)."""
    n = a.size
    h = n // 2
    part = np.partition(a, [h - 1, h, -1] if n % 2 == 0 else [h, -1])
    if math.isnan(part[-1]):
        return math.nan
    return (part[h - 1] + part[h]) / 2.0 if n % 2 == 0 else part[h]


def _gradient(f: np.ndarray) -> np.ndarray:
    """np.gradient(f) of a 1-d float array (unit spacing, first-order ends): the same operations,
    (f[i+1] - f[i-1]) / 2 inside and one-sided differences at the ends (/ 1.0 is exact), without its
    generic axis and spacing handling (three per path build, ~25 us each)."""
    out = np.empty_like(f)
    out[1:-1] = (f[2:] - f[:-2]) / 2.0
    out[0] = f[1] - f[0]
    out[-1] = f[-1] - f[-2]
    return out


def _distinct(values: np.ndarray) -> np.ndarray:
    """The distinct values of a non-negative int array, ascending (np.unique for small ints)."""
    return np.flatnonzero(np.bincount(values))


class _Levels:
    """The segment headings psi averaged by each kernel of KERNELS (a box of that length
    convolved with a box of RAMP times it: a corner's curvature becomes a trapezoid of the same
    area), computed when first asked for."""

    def __init__(self, psi: np.ndarray, h: float) -> None:
        self.psi, self.h = psi, h
        self._rows: dict[int, np.ndarray] = {}

    def __getitem__(self, j: int) -> np.ndarray:
        row = self._rows.get(j)
        if row is None:
            length = KERNELS[j]
            w1 = max(int(round(length / self.h)) | 1, 1)
            w2 = max(int(round(RAMP * length / self.h)) | 1, 1)
            row = self._rows[j] = _moving_average(_moving_average(self.psi, w1), w2)
        return row

    def pick(self, level: np.ndarray) -> np.ndarray:
        """Per node, the row of its level (the rows are not written to: one level is its row itself)."""
        j = level[0]
        if (level == j).all():  # one level everywhere (most builds after the first pass): no masks
            return self[int(j)]
        out = np.empty(len(level))
        for j in _distinct(level):
            m = level == j
            out[m] = self[int(j)][m]
        return out


def smooth_offsets(cx: np.ndarray, cy: np.ndarray, lo: np.ndarray, hi: np.ndarray, h: float = STEP, i_car: int = 0,
                   d_car: float = 0.0, blend: float = 60.0, longest: float = KERNELS[0]) -> tuple[np.ndarray, np.ndarray]:
    """Offsets d (m, + = left) of the centreline nodes (cx, cy) (spacing h) and the smoothed segment
    headings: each node's heading is the centreline heading averaged over the longest kernel of
    KERNELS (none longer than `longest`) whose line stays within lo <= d <= hi (from node i_car on,
    where the line starts from d_car)."""
    n = len(cx)
    psi = unwrap(np.arctan2(np.diff(cy), np.diff(cx)))  # per segment
    if n < 3:
        return np.full(n, d_car), psi
    levels = _Levels(psi, h)
    last = len(KERNELS) - 1
    first = next((j for j, k in enumerate(KERNELS) if k <= longest), last)
    level = np.full(n - 1, first, int)
    i_car = min(max(i_car, 0), n - 2)
    # the kernels bring the line back towards (cx, cy) only: where that centreline (the drawing's arcs)
    # leaves the corridor, the side it leaves on is checked against half the corridor, the spline holds it
    half = 0.5 * (hi - lo)
    up, down = np.maximum(np.maximum(hi, 0.5 * half), 1e-3), np.maximum(np.maximum(-lo, 0.5 * half), 1e-3)
    step = math.log(KERNELS[0] / KERNELS[1])
    worst_before = math.inf
    for _ in range(len(KERNELS)):
        d = np.concatenate([[0.0], np.cumsum((levels.pick(level) - psi) * h)])
        d -= _median(d[i_car:])  # the integration constant: on the centreline away from corners
        excess = np.where(d[1:] > 0.0, d[1:] / up[1:], -d[1:] / down[1:])
        viol = excess > 1.0
        viol[:max(i_car - 2, 0)] = False  # behind the ego: not driven any more
        viol &= level < last
        if not viol.any():
            break
        # no progress: the offset there comes from kernels farther back (a long curve's entry sets
        # its offset), the spline's holds take the rest
        worst = float(excess[viol].max())
        if worst > worst_before - 1e-4:
            break
        worst_before = worst
        raise_to = np.zeros(n - 1, int)
        for j in _distinct(level[viol]):
            half = int(KERNELS[j] * (1.0 + RAMP) / h / 2) + 1
            here = viol & (level == j)
            # a corner's deviation grows with the kernel (linearly at a kink, squared at a curve's entry)
            jump = max(int(math.ceil(math.log(float(excess[here].max())) / (2.0 * step))), 1)
            near = _moving_average(here.astype(float), 2 * half + 1) > 0  # within the kernel's reach
            raise_to = np.maximum(raise_to, np.where(near, min(j + jump, last), 0))
        level = np.maximum(level, raise_to)
    head = _moving_average(levels.pick(level), max(int(round(4.0 / h)) | 1, 1))  # level seams
    d = np.concatenate([[0.0], np.cumsum((head - psi) * h)])
    d -= _median(d[i_car:])
    # from the offset the ego drives now back onto the free line, smoothly (smoothstep over `blend` m)
    u = np.clip((np.arange(n) - i_car) * h / max(blend, h), 0.0, 1.0)
    w = 1.0 - u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
    d = d + (d_car - d[i_car]) * w
    return np.clip(d, lo, hi), head


def refine_offsets(cx: np.ndarray, cy: np.ndarray, normal_heading: np.ndarray, d0: np.ndarray, lo: np.ndarray,
                   hi: np.ndarray, i_car: int, cutoff: float = REFINE_CUTOFF, passes: int = 8) -> np.ndarray:
    """The offsets d near d0 whose line p = c + d n (n the normals at normal_heading) changes its
    curvature least: minimise |D3 c + D3 (d n)|^2 + w |d - d0|^2, D3 the third difference (the rate
    of curvature: zero on arcs and straights, so no line is pushed outward in a long curve, as a
    curvature penalty would), w = (2 pi h / cutoff)^6: a smoothing spline of the kernel line
    (Reinsch 1967) that removes ripples shorter than `cutoff` m (a coarse drawing's vertex spacing,
    the kernels' seams) and keeps longer shapes. Nodes up to the ego (i_car) keep their offsets;
    lo <= d <= hi by holding, per run of nodes outside the corridor, the one farthest out at its
    edge and solving again (a few passes). Banded (half bandwidth 3): one Cholesky solve per pass."""
    coef = (-1.0, 3.0, -3.0, 1.0)
    n, order = len(cx), len(coef) - 1
    if n < 2 * len(coef):
        return d0
    h = math.hypot(cx[1] - cx[0], cy[1] - cy[0]) or STEP
    m = n - order
    nx, ny = -np.sin(normal_heading), np.cos(normal_heading)
    ab = np.zeros((order + 1, n))  # upper banded form of D3^T diag(n) ... (n_i . n_j) for solveh_banded
    rx, ry = np.zeros(m), np.zeros(m)
    # n_i . n_(i+o) per band offset o (the same product for each pair (a, b) with b - a = o: once each)
    dots = [None] + [nx[:n - o] * nx[o:] + ny[:n - o] * ny[o:] for o in range(1, order + 1)]
    for a, ca in enumerate(coef):
        rx += ca * cx[a:a + m]
        ry += ca * cy[a:a + m]
    # band o gets, per pair (a, a + o) in the order of a, ca c_(a+o) (n_j . n_(j+o)) on nodes a .. a + m - 1 of its
    # row: the same products added in the same order as a zero-padded term per pair (adding 0.0 changes nothing)
    for o in range(order + 1):
        row = ab[order - o, o:]
        for a in range(order + 1 - o):
            p = coef[a] * coef[a + o]
            row[a:a + m] += p * dots[o][a:a + m] if o else p
    atr_x, atr_y = np.zeros(n), np.zeros(n)
    for a, ca in enumerate(coef):  # D3^T applied to the centreline's third differences
        atr_x[a:a + m] += ca * rx
        atr_y[a:a + m] += ca * ry
    rhs0 = -(atr_x * nx + atr_y * ny)
    diag0 = ab[order].copy()
    w = np.full(n, (2.0 * math.pi * h / cutoff) ** 6)
    fixed = 1e6
    w[:max(i_car, 0) + 1] = fixed
    target = np.asarray(d0, float).copy()
    d = target
    for _ in range(passes):
        ab[order] = diag0 + w
        _, d, info = _PBSV(ab, rhs0 + w * target, lower=0, overwrite_ab=0, overwrite_b=0)  # solveh_banded's
        if info > 0:
            raise LinAlgError(f"{info}th leading minor not positive definite")
        excess = np.maximum(d - hi, lo - d)
        excess[:max(i_car, 0) + 1] = 0.0
        out = excess > 1e-6
        if not out.any():
            break
        # per run of nodes outside, the one farthest out is held at the edge (holding the whole run
        # at the edge would copy the centreline's corners into the line)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], out.astype(np.int8), [0]])))
        for a, b in zip(edges[::2], edges[1::2]):
            j = a + int(np.argmax(excess[a:b]))
            w[j], target[j] = fixed, hi[j] if d[j] > hi[j] else lo[j]
    return np.clip(d, lo, hi)


class DrivePath(GridLine, LanePath):
    """A reference path from smoothed nodes; the interface of `LanePath` (project, point,
    heading, curvature, lane_at, speed lookups: `GridLine`'s), with s the centreline's arc length."""

    def __init__(self, lanes: Sequence[str], lane_starts: Sequence[float], s0: float, h: float,
                 x: np.ndarray, y: np.ndarray, offsets: np.ndarray) -> None:
        self.lanes = tuple(lanes)
        self.edges = frozenset()
        self.lane_starts = tuple(lane_starts)
        self.xs, self.ys = x.tolist(), y.tolist()
        self.s = (s0 + h * np.arange(len(x))).tolist()
        self.length = self.s[-1]
        self.chord = h
        self.offsets = offsets  # m from the lane centreline, per node
        self._s0, self._h = s0, h
        dx, dy = _gradient(x), _gradient(y)
        heading = unwrap(np.arctan2(dy, dx))
        ds = np.hypot(dx, dy)
        ds[ds == 0] = h
        kappa = _gradient(heading) / ds
        self._heading = heading.tolist()
        self._curvature = kappa.tolist()
        self.kappa = kappa
        self._caps = {}
        self.profile: list[float] | None = None  # m/s per node, the speed the path allows (set by the planner)
        self.firm_profile: list[float] | None = None  # m/s per node, the fastest from which firm braking keeps to it
        self.bends: tuple[list[float], ...] = ([], [], [])  # the profile's minima (`bend_coast.bend_minima`)


def resample(path: LanePath, s_from: float, h: float = STEP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centreline nodes evenly from s_from to the path's end, spacing h or just below: (s, x, y)."""
    s_arr = np.asarray(path.s)
    n = max(int(math.ceil((path.length - s_from) / h - 1e-9)), 1)
    s_nodes = np.linspace(s_from, path.length, n + 1)
    return s_nodes, np.interp(s_nodes, s_arr, path.xs), np.interp(s_nodes, s_arr, path.ys)


def drive_path(raw: LanePath, corridor: Sequence[float], s_from: float = 0.0, s_car: float | None = None,
               d_car: float = 0.0, blend: float = 60.0, longest: float = KERNELS[0], h: float = STEP,
               previous: DrivePath | None = None, shift: float = 0.0) -> DrivePath:
    """The smoothed reference path over `raw` (a centreline LanePath) from s_from on.

    corridor: half-width e (m) per lane of raw.lanes; the line passes the ego's arc length s_car
    (default s_from) at offset d_car (continuity with the reference it drives now). With `previous`
    (the path driven so far, over the same centreline, its arc length = this one's + `shift`) the
    new line is that path up to the ego and blends into the new one over `blend` m: position,
    heading and curvature stay continuous (a line smoothed again from other lanes would differ in
    heading at the ego, and the steering would jump)."""
    s_from = min(max(s_from, 0.0), max(raw.length - 4 * h, 0.0))
    s_nodes, cx, cy = resample(raw, s_from, h)
    h = float(s_nodes[1] - s_nodes[0])
    starts = np.asarray(raw.lane_starts)
    lane_idx = np.clip(np.searchsorted(starts, s_nodes, side="right") - 1, 0, len(starts) - 1)
    bound = np.maximum(np.asarray(corridor, float)[lane_idx] - MARGIN, 0.0)
    i_car = int(round(((s_from if s_car is None else s_car) - s_from) / h))
    # the line is found about the drawing's arcs (q from the chords, along their normals); the
    # corridor stays the drawn lane's: |q + d| <= bound
    q, q_head = drawn_arcs(raw, s_nodes)
    cx, cy = cx - q * np.sin(q_head), cy + q * np.cos(q_head)
    lo, hi = -bound - q, bound - q
    d, head = smooth_offsets(cx, cy, lo, hi, h, i_car, d_car - q[min(max(i_car, 0), len(q) - 1)], blend, longest)
    node_head = np.concatenate([head[:1], 0.5 * (head[1:] + head[:-1]), head[-1:]])
    d = refine_offsets(cx, cy, node_head, d, lo, hi, i_car)
    x, y = cx - d * np.sin(node_head), cy + d * np.cos(node_head)
    d = d + q  # offsets from the drawn centreline
    if previous is not None:
        x, y, d = _continued(previous, s_nodes + shift, (x, y, d), i_car, blend / h)
    path = DrivePath(raw.lanes, raw.lane_starts, s_from, h, x, y, d)
    path.edges = raw.edges
    return path


def drawn_arcs(raw: LanePath, s_nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The drawing's arcs at s_nodes: offset q (m, + = left) of the road the polyline samples from its
    chord, along the chord's normal, and that chord's heading (rad).

    A curve drawn with a vertex every L m has its vertices on the road and its chords inside it by
    up to the sagitta L^2 kappa / 8 (150 m drawn every 25 m: 0.52 m, most of a 0.675 m corridor):
    the kernels and the spline pulled to the chords see a ripple of period L. Each vertex's
    circumcircle through its neighbours has kappa_j = 2 sin(theta_j) / |v_(j+1) - v_(j-1)| (theta_j
    the turn at v_j); a chord between two vertices turning the same way lies on the circle of the
    smaller |kappa| through its ends, q = -sign(kappa) (sqrt(R^2 - a^2) - sqrt(R^2 - L^2/4)), a the
    distance from the chord's middle. Otherwise (a lone corner, a zigzag, the path's ends) q = 0:
    a polyline corner between straights stays a corner, cut by the kernels as before. The arcs turn
    by at most each vertex's turn (asin(kappa L / 2) at either end of a chord of that circle)."""
    x, y, s = np.asarray(raw.xs), np.asarray(raw.ys), np.asarray(raw.s)
    seg = np.clip(np.searchsorted(s, s_nodes, side="right") - 1, 0, len(s) - 2)
    heading = np.arctan2(np.diff(y), np.diff(x))
    zero = np.zeros(len(s_nodes))
    if len(s) < 4:
        return zero, heading[seg]
    sin_turn = np.concatenate([[0.0], np.sin(np.diff(heading)), [0.0]])  # per vertex (none at the ends)
    span = np.maximum(np.hypot(x[2:] - x[:-2], y[2:] - y[:-2]), 1e-9)
    kv = 2.0 * sin_turn / np.concatenate([[1.0], span, [1.0]])  # per vertex, 1/m
    same = kv[:-1] * kv[1:] > 0.0  # per chord: both ends turn the same way
    if not same.any():
        return zero, heading[seg]
    chord = np.diff(s)
    inner = np.concatenate([[False], same[:-1] & same[1:], [False]])  # per vertex: inside a curve
    edge = np.concatenate([[False], same[:-1] ^ same[1:], [False]])  # a curve's first or last vertex
    # at a curve's first (last) vertex the straight before (after) turns nothing: the chord next to it
    # turns all of theta, asin(kappa L / 2) = theta (if its other end is inside the curve; a curve of
    # two vertices keeps the circumcircles, the smaller guess)
    one_sided = 2.0 * np.abs(sin_turn)
    k_a = np.where(edge[:-1] & inner[1:], one_sided[:-1] / chord, np.abs(kv[:-1]))
    k_b = np.where(edge[1:] & inner[:-1], one_sided[1:] / chord, np.abs(kv[1:]))
    k_seg = np.minimum(np.where(same, np.minimum(k_a, k_b), 0.0), 1.999 / chord)  # (chord < diameter)
    # chords longer than ARC_CHORDS[0] fade back to the drawing (at ARC_CHORDS[1] and beyond: a shape
    # the kernels and the spline resolve, with a sagitta of metres)
    u = np.clip((ARC_CHORDS[1] - chord) / (ARC_CHORDS[1] - ARC_CHORDS[0]), 0.0, 1.0)
    fade = -np.sign(kv[:-1]) * u * u * (3.0 - 2.0 * u)
    k, half = k_seg[seg], 0.5 * chord[seg]
    a = s_nodes - s[seg] - half
    sagitta = k * np.maximum(half * half - a * a, 0.0) / (
        np.sqrt(np.maximum(1.0 - (k * a) ** 2, 0.0)) + np.sqrt(1.0 - (k * half) ** 2))
    return fade[seg] * sagitta, heading[seg]


def _continued(previous: DrivePath, s_old: np.ndarray, new: tuple[np.ndarray, ...], i_car: int,
               blend_nodes: float) -> tuple[np.ndarray, ...]:
    """The new line's (x, y, offset) arrays as the previous path's up to node i_car, blended into
    the new ones with a smoothstep over blend_nodes nodes; the previous values are taken at the same
    centreline arc length s_old (where the previous path covers it)."""
    s_prev = np.asarray(previous.s)
    u = np.clip((np.arange(len(s_old)) - i_car) / max(blend_nodes, 1.0), 0.0, 1.0)
    w = 1.0 - u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
    w[(s_old < s_prev[0]) | (s_old > s_prev[-1])] = 0.0
    old = (previous.xs, previous.ys, previous.offsets)
    return tuple(v + w * (np.interp(s_old, s_prev, o) - v) for v, o in zip(new, old))
