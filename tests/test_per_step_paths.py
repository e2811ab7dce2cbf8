"""The per-step shortcuts against what they stand for, bit for bit:
- the float-only longitudinal inverse model (`inverse.pedal_map` / `pedal_forces`, the driver's per-period
  path) against the generic functions, for every preset, gear, a speed sweep through the tables' segments,
  accelerations both ways and grades; longitudinal_command with and without it, command for command;
- `sumo_wish.sumo_target` against next_target_speed and wish_bound, `intention` with its settings read once;
- a centreline path's heading and curvature grids computed on first use, and no `__getattr__` on the path
  classes (it would leave every attribute read of theirs unspecialised in CPython 3.11);
- refine_offsets' banded system against the dense normal equations of its objective."""

from __future__ import annotations

import itertools
import math

import pytest

from vdm_traffic.driver.driver import DriverConfig, DriverMemory
from vdm_traffic.driver.path import LanePath, _grids
from vdm_traffic.driver.reference import DrivePath
from vdm_traffic.driver.sumo_wish import intention, next_target_speed, sumo_target, wish_bound
from vdm_traffic.driver.longitudinal import LongitudinalGains, gain_values, longitudinal_command
from vdm_traffic.vehicle.backend import FloatOps
from vdm_traffic.vehicle.dynamics import engine_drag_force, max_drive_force
from vdm_traffic.vehicle.inverse import pedal_forces, pedal_map, pedals_for_force, required_force
from vdm_traffic.vehicle.params import load_preset, preset_names
from vdm_traffic.vehicle.state import Road, compile_params

SPEEDS = [0.0, 0.05, 0.3, 1.0, 2.5, 4.99, 5.0, 7.3, 11.1, 13.9, 16.7, 22.2, 27.8, 33.3, 41.0, 55.0, 70.0]
ACCELS = [-8.0, -3.1, -0.4, -0.02, 0.0, 0.01, 0.35, 1.7, 4.2]
GRADES = [-0.12, -0.031, 0.0, 0.017, 0.09]


@pytest.mark.parametrize("name", preset_names())
def test_pedal_forces_equal_the_generic_functions(name):
    mp = compile_params(load_preset(name))
    pm = pedal_map(mp)
    for gear, v, a, grade in itertools.product(range(len(mp.ratios)), SPEEDS, ACCELS, GRADES):
        road = Road(grade, 0.0, 0.0)
        force, drag, full = pedal_forces(v, a, gear, grade, pm)
        assert force == required_force(v, a, mp, road)  # exact: the same operations in the same order
        assert drag == engine_drag_force(v, gear, mp, FloatOps)
        assert full == max_drive_force(v, gear, mp, FloatOps)
        assert pedals_for_force(force, v, gear, mp, drag) == pedals_for_force(force, v, gear, mp)


@pytest.mark.parametrize("name", ["midsize-sedan", "city-car", "electric-sedan"])
def test_longitudinal_command_same_with_the_pedal_map(name):
    mp = compile_params(load_preset(name))
    pm = pedal_map(mp)
    gains = gain_values(LongitudinalGains(max_jerk=10.0, coast_band=0.3, pedal_band=0.2, switch_speed_error=0.3))
    for gear, v, a, grade, dv, braking, no_drive in itertools.product(
            range(len(mp.ratios)), SPEEDS[::2], ACCELS[::2], GRADES[::2], (-1.3, 0.0, 0.4), (False, True),
            (False, True)):
        args = (v, v + dv, a, gear, 0.7, 0.1, mp, Road(grade, 0.0, 0.0), gains, 0.2, braking, no_drive)
        assert longitudinal_command(*args, pedals=pm) == longitudinal_command(*args)


WISHES = [0.0, 0.5, 4.9, 5.0, 9.55, 9.7, 9.95, 10.0, 10.04, 10.26, 10.3, 13.9, math.nan]


def test_sumo_target_is_next_target_speed_and_the_bound():
    acc, dec, dt = 2.6, 4.5, 0.1
    for wish, then, now, mean in itertools.product(WISHES, [0.0, 0.3, 10.0, 13.8], [0.0, 0.1, 9.8, 10.2],
                                                   [None, 2.2]):
        v, at_bound = sumo_target(wish, then, now, acc, dec, dt, mean)
        expected = next_target_speed(wish, then, now, acc, dec, dt, mean)
        assert v == expected or (math.isnan(v) and math.isnan(expected))
        assert at_bound == (wish_bound(wish, then, acc, dec, dt) != 0)


def test_intention_with_its_settings_read_once():
    cfg = DriverConfig()
    for v_sumo, held, at_bound, gap in itertools.product(WISHES[:-1], [math.nan, 0.0, 4.0, 9.9, 10.1, 10.3, 14.0],
                                                        (False, True), (math.nan, 5.0, 30.0)):
        memory = DriverMemory(v_intent=held)
        fast = intention(v_sumo, memory, cfg, 0.1, at_bound, gap, (cfg.intent_decay, cfg.intent_band))
        assert fast == intention(v_sumo, memory, cfg, 0.1, at_bound, gap)
        f = min(max(v_sumo, held - cfg.intent_decay * 0.1), v_sumo + cfg.intent_band)  # the rule, written out
        slow = v_sumo < 5.0 and (v_sumo < 1.0 or gap < 20.0)
        assert fast == (v_sumo if math.isnan(held) or slow or at_bound else f)


def test_centreline_grids_on_first_use_and_no_getattr_hook():
    pts = [(float(x), 0.002 * x * x) for x in range(0, 200, 7)]
    path = LanePath(["l_0"], pts, [0.0])
    assert "_heading" not in path.__dict__  # not computed by the constructor
    curvature = path.curvature(50.0)
    assert "_heading" in path.__dict__ and "_curvature" in path.__dict__  # then plain attributes
    heading, kappa = _grids(path.s, path.xs, path.ys, path.length, path.chord)
    assert path._heading == heading and path._curvature == kappa and curvature == path._grid(kappa, 50.0)
    for cls in (LanePath, DrivePath):
        assert all("__getattr__" not in vars(c) for c in cls.__mro__ if c is not object)


def _follow_target_reference(v_wanted, v_then, v_now, follow_then, follow_now, accel, decel, dt, mean_accel):
    """follow_target's rule with wish_bound and builtin max (as sumo_wish wrote it before its tests inline)."""
    if not (math.isfinite(follow_then) and math.isfinite(follow_now)):
        return None
    dawdle = 2.0 * (mean_accel - accel) * dt if mean_accel is not None else 0.0
    floor = max(v_then - decel * dt, 0.0)
    if not (follow_then - dawdle - 1e-3 <= v_wanted <= follow_then + 1e-3 or
            (follow_then < floor and v_wanted <= floor + 1e-3)):
        return None
    bound = wish_bound(follow_now, v_now, accel, decel, dt)
    if bound > 0:
        return min(v_now + (mean_accel if mean_accel is not None else accel) * dt, follow_now), True
    if bound < 0:
        return max(follow_now, 0.0), True
    return follow_now, False


def test_follow_target_against_its_rule():
    from vdm_traffic.driver.sumo_wish import follow_target

    for wish, then, now, f_then, f_now, mean in itertools.product(
            [0.0, 9.6, 9.8, 10.0, 10.26], [0.0, 0.2, 10.0], [0.0, 9.9, 10.1], [math.nan, -0.1, 0.0, 9.8, 10.26],
            [math.nan, -0.2, 0.0, 9.5, 9.99, 10.2, 10.5], [None, 2.2]):
        got = follow_target(wish, then, now, f_then, f_now, 2.6, 4.5, 0.1, mean)
        assert got == _follow_target_reference(wish, then, now, f_then, f_now, 2.6, 4.5, 0.1, mean)


def test_reference_pbsv_is_solveh_banded():
    """refine_offsets' direct LAPACK call: scipy's solveh_banded's own result, bit for bit, inputs untouched."""
    import numpy as np
    from scipy.linalg import solveh_banded

    from vdm_traffic.driver.reference import _PBSV

    rng = np.random.default_rng(7)
    for n in (8, 61, 700):
        ab = rng.normal(size=(4, n)) * 0.2
        ab[3] = 4.0 + rng.random(n)  # diagonally dominant: positive definite
        rhs = rng.normal(size=n)
        before = ab.copy(), rhs.copy()
        _, d, info = _PBSV(ab, rhs, lower=0, overwrite_ab=0, overwrite_b=0)
        assert info == 0 and d.tobytes() == solveh_banded(ab, rhs, check_finite=False).tobytes()
        assert (ab == before[0]).all() and (rhs == before[1]).all()


def test_libsumo_domains_without_getattr_hook():
    """adapter._Direct: the per-step calls bound to libsumo's C functions, every other name the domain's own."""
    import libsumo

    from vdm_traffic.sumo.adapter import _DIRECT, _Direct

    assert "__getattr__" not in vars(_Direct)
    v = _Direct(libsumo.vehicle, "vehicle")
    assert v.getSpeedMode is libsumo.vehicle.getSpeedMode and v.setLength is libsumo.vehicle.setLength
    assert v.moveToXY is libsumo._libsumo.vehicle_moveToXY
    assert all(callable(getattr(v, call)) for call in _DIRECT["vehicle"])


def test_refine_offsets_solves_its_normal_equations():
    """refine_offsets' banded system against the dense normal equations of its objective (one pass, no bound
    active): minimise |D3 (c + d n)|^2 + w |d - d0|^2, n the normals at normal_heading."""
    import numpy as np

    from vdm_traffic.driver.reference import refine_offsets

    n = 90
    t = np.arange(n) * 1.0
    cx, cy = t, 0.004 * t * t + 0.3 * np.sin(t / 3.0)
    head = np.arctan2(np.gradient(cy), np.gradient(cx))
    d0 = 0.2 * np.cos(t / 7.0)
    d = refine_offsets(cx, cy, head, d0, np.full(n, -50.0), np.full(n, 50.0), 4, cutoff=40.0, passes=1)
    D3 = np.zeros((n - 3, n))
    for a, c in enumerate((-1.0, 3.0, -3.0, 1.0)):
        D3[np.arange(n - 3), np.arange(n - 3) + a] = c
    nx, ny = -np.sin(head), np.cos(head)
    h = math.hypot(cx[1] - cx[0], cy[1] - cy[0])
    w = np.full(n, (2.0 * math.pi * h / 40.0) ** 6)
    w[:5] = 1e6
    A = (D3 * nx).T @ (D3 * nx) + (D3 * ny).T @ (D3 * ny) + np.diag(w)
    rhs = -(nx * (D3.T @ (D3 @ cx)) + ny * (D3.T @ (D3 @ cy))) + w * d0
    assert np.allclose(d, np.linalg.solve(A, rhs), rtol=1e-9, atol=1e-9)
