"""The path builds' numeric shortcuts give numpy's own results bit for bit (the co-simulation's
trajectories must not change with them), and a lazily gridded LanePath answers like an eager one."""

from __future__ import annotations

import math

import numpy as np

from vdm_traffic.driver.path import LanePath, unwrap
from vdm_traffic.driver.reference import _Levels, _distinct, _gradient, _median, _moving_average


def _same_bits(a, b) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


def test_unwrap_is_numpys_bit_for_bit():
    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 50, 700):
        for scale in (0.05, 2.0, 9.0):
            p = np.cumsum(rng.normal(0.0, scale, n))
            wrapped = np.arctan2(np.sin(p), np.cos(p))
            for q in (p, wrapped):
                assert _same_bits(unwrap(q), np.unwrap(q))
    edges = np.array([0.0, math.pi, 0.0, -math.pi, 2 * math.pi, -0.0, 1e-300, -math.pi, math.pi])
    assert _same_bits(unwrap(edges), np.unwrap(edges))
    # a known answer: a heading turning steadily through +-pi comes out as one straight ramp
    ramp = np.linspace(0.0, 12.0, 121)
    assert np.allclose(unwrap(np.arctan2(np.sin(ramp), np.cos(ramp))), ramp, atol=1e-12)


def test_gradient_is_numpys_bit_for_bit():
    rng = np.random.default_rng(13)
    for n in (2, 3, 4, 60, 900):
        for f in (np.cumsum(rng.normal(0.0, 3.0, n)), rng.uniform(-1e6, 1e6, n), np.full(n, -0.0)):
            assert _same_bits(_gradient(f), np.gradient(f))
    # a known answer: the gradient of i^2 is 2 i inside, one-sided differences at the ends
    assert _gradient(np.arange(5.0) ** 2).tolist() == [1.0, 2.0, 4.0, 6.0, 7.0]


def test_one_level_pick_is_the_masked_pick():
    """`_Levels.pick` with a single level everywhere returns that level's row, as the masked copy would."""
    rng = np.random.default_rng(17)
    levels = _Levels(np.cumsum(rng.normal(0.0, 0.01, 300)), 1.0)
    for j in (0, 7, 25):
        one = levels.pick(np.full(300, j))
        mixed = levels.pick(np.array([j] * 299 + [(j + 1) % 26]))
        assert _same_bits(one, levels[j]) and _same_bits(one[:299], mixed[:299])


def test_median_is_numpys():
    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 4, 101, 600):
        a = rng.normal(0.0, 1.0, n)
        assert _same_bits(_median(a.copy()), np.median(a))
    assert _median(np.array([4.0, 1.0, 3.0, 2.0])) == 2.5
    assert math.isnan(_median(np.array([1.0, math.nan, 2.0])))


def test_distinct_levels_are_numpys_unique():
    rng = np.random.default_rng(5)
    for _ in range(20):
        v = rng.integers(0, 26, rng.integers(1, 400))
        assert np.array_equal(_distinct(v), np.unique(v))


def test_moving_average_against_a_direct_sum():
    rng = np.random.default_rng(11)
    v = np.cumsum(rng.normal(0.0, 0.1, 40))
    for width in (1, 3, 7, 15, 99):
        k = width // 2
        padded = np.concatenate([np.full(k, v[0]), v, np.full(k, v[-1])])
        direct = np.array([padded[i:i + 2 * k + 1].mean() for i in range(len(v))])
        assert np.allclose(_moving_average(v, width), direct, rtol=0.0, atol=1e-12)
    assert _same_bits(_moving_average(np.full(9, 2.5), 5), np.full(9, 2.5))


def test_lazy_grids_answer_like_a_circle():
    """A lane polyline sampling an R = 100 m circle every 2 m: heading and curvature grids are
    computed on first use and give the circle's (kappa = 1/R; heading = s/R)."""
    r = 100.0
    phi = np.arange(0.0, 1.0, 0.02)
    pts = [(r * math.sin(a), r - r * math.cos(a)) for a in phi]
    path = LanePath(["l_0"], pts, [0.0])
    assert "_curvature" not in path.__dict__ and "_heading" not in path.__dict__
    assert abs(path.curvature(40.0) - 1.0 / r) < 1e-4
    assert abs(path.heading(40.0) - 40.0 / r) < 1e-3
    assert abs(path.speed_cap(50.0, 4.0, 2.5) - math.sqrt(4.0 * r)) < 0.05


def test_grid_line_lookups_are_linear_interpolation():
    """DrivePath's per-step lookups (`GridLine`, all through `_grid`) agree with numpy's linear
    interpolation and clamp to the end values beyond the ends."""
    from vdm_traffic.driver.reference import DrivePath

    rng = np.random.default_rng(11)
    n, s0, h = 40, 12.5, 1.0
    x = np.cumsum(np.full(n, h))
    y = np.cumsum(rng.normal(0.0, 0.02, n))
    path = DrivePath(("a_0",), (0.0,), s0, h, x, y, np.zeros(n))
    path.profile = list(rng.uniform(5.0, 30.0, n))
    path.firm_profile = list(rng.uniform(5.0, 30.0, n))
    nodes = s0 + h * np.arange(n)
    queries = np.concatenate([rng.uniform(s0 - 5.0, nodes[-1] + 5.0, 200), nodes, [s0 - 1e-9, nodes[-1] + 1e-9]])
    for name, values in (("heading", path._heading), ("curvature", path._curvature), ("speed", path.profile),
                         ("firm_speed", path.firm_profile)):
        lookup = getattr(path, name)
        got = [lookup(float(s)) for s in queries]
        assert np.allclose(got, np.interp(queries, nodes, values), rtol=0.0, atol=1e-12), name
    assert [path.node_hint(s) for s in (s0 - 3.0, s0, s0 + 2.5, nodes[-1], nodes[-1] + 9.0)] == [0, 0, 2, n - 2, n - 2]
    bare = DrivePath(("a_0",), (0.0,), s0, h, x, y, np.zeros(n))
    assert bare.speed(20.0) == math.inf and bare.firm_speed(20.0) == math.inf
    # the fused reads (one call per step) answer what the single lookups answer
    for a, b, c in rng.uniform(s0 - 5.0, nodes[-1] + 5.0, (100, 3)):
        assert path.heading_curvature(a, b) == (path.heading(a), path.curvature(b))
        assert path.profile_speeds(a, b, c) == (path.speed(a), path.speed(b), path.speed(c), path.firm_speed(a))
        peak = max((path.curvature(a), path.curvature(b), path.curvature(c)), key=abs)  # max: the first on ties
        assert path.peak_curvature(a, b, c) == peak == LanePath.peak_curvature(path, a, b, c)
    assert bare.profile_speeds(20.0, 19.0, 21.0) == (math.inf,) * 4
    assert path.peak_curvature(20.0, 20.0, 20.0) == path.curvature(20.0)
