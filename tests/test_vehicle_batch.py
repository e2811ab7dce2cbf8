"""Vehicle model: the same code runs one vehicle (floats) or a batch (arrays); both shapes agree."""

from __future__ import annotations

import numpy as np
import pytest

from vdm_traffic.vehicle.dynamics import derivatives
from vdm_traffic.vehicle.model import step
from vdm_traffic.vehicle.params import load_preset, preset_names
from vdm_traffic.vehicle.state import (Controls, Road, VehicleState, compile_params, stack_fields, stack_params, stack_states,
                                       unstack_state)


def _cases(n):
    rng = np.random.default_rng(7)
    states = [VehicleState(0.0, 0.0, float(rng.uniform(-3, 3)), float(rng.uniform(0, 40)), 0.0, 0.0,
                           int(rng.integers(0, 3))) for _ in range(n)]
    controls = [Controls(float(rng.uniform(0, 1)), float(rng.uniform(0, 1) * (rng.uniform() < 0.3)),
                         float(rng.uniform(-1, 1))) for _ in range(n)]
    roads = [Road(float(rng.uniform(-0.08, 0.08)), float(rng.uniform(-0.05, 0.05)), 0.0) for _ in range(n)]
    return states, controls, roads


@pytest.mark.parametrize("heterogeneous", [False, True])
def test_batch_matches_single(heterogeneous):
    names = preset_names()
    n = 25
    states, controls, roads = _cases(n)
    params = [compile_params(load_preset(names[i % len(names)] if heterogeneous else "midsize-sedan"))
              for i in range(n)]
    states = [s._replace(gear=min(s.gear, p.top_gear)) for s, p in zip(states, params)]
    batch_params = stack_params(params) if heterogeneous else params[0]
    bs, bc, br = stack_states(states), stack_fields(Controls, controls), stack_fields(Road, roads)
    for _ in range(30):
        bs, bf = step(bs, bc, batch_params, br, 0.1)
    assert bs.vx.shape == (n,)
    for i in range(n):
        s = states[i]
        for _ in range(30):
            s, f = step(s, controls[i], params[i], roads[i], 0.1)
        np.testing.assert_allclose(unstack_state(bs, i)[:6], s[:6], rtol=1e-10, atol=1e-10)
        assert int(bs.gear[i]) == s.gear
        np.testing.assert_allclose([v[i] for v in bf], list(f), rtol=1e-9, atol=1e-9)


def test_derivatives_batch_shape(sedan_mp):
    states, controls, roads = _cases(5)
    d, f = derivatives(stack_states(states), stack_fields(Controls, controls), sedan_mp, stack_fields(Road, roads))
    for i in range(5):
        d1, f1 = derivatives(states[i], controls[i], sedan_mp, roads[i])
        np.testing.assert_allclose([v[i] for v in d], list(d1), rtol=1e-12, atol=1e-12)
