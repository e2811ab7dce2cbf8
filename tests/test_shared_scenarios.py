"""Real public scenarios from ../shared/scenarios (skipped where that folder is absent, never in CI).

Each ego is an existing vehicle on a long route through traffic lights, chosen by running plain
SUMO (see docs/cosim.md): it arrives in plain SUMO in 230-310 s."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import SHARED_SCENARIOS
from cosim_helpers import run_scenario, trajectory

pytestmark = [pytest.mark.sumo, pytest.mark.shared,
              pytest.mark.skipif(not SHARED_SCENARIOS.is_dir(), reason="../shared/scenarios is not here")]

CASES = {
    # name: (config, ego, simulated seconds from the begin, plain-SUMO travel time)
    "bologna": ("bologna_acosta/acosta.sumocfg", "Togliatti_10_7", 400.0, 231.9),
    "hamburg": ("hamburg_tavf/hamburg.sumocfg", "PKW208", 400.0, 232.3),
    "ingolstadt": ("resco_ingolstadt21/ingolstadt21.sumocfg", "randUni10474:1", 450.0, 307.2),
    "monaco": ("most_monaco_3d/most3d.sumocfg", "veh150", 450.0, 264.8),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_real_scenario_ego_completes_its_route(tmp_path, name):
    config, ego, duration, plain_travel = CASES[name]
    toml = tmp_path / "scenario.toml"
    toml.write_text(f'[sumo]\nconfig = "{SHARED_SCENARIOS / config}"\nduration = {duration}\n'
                    f'[[ego]]\nid = "{ego}"\npreset = "midsize-sedan"\n')
    summary = run_scenario(toml, tmp_path / "out")
    m = summary["egos"][ego]
    assert m["end_reason"] == "arrived", m
    assert m["lateral_offset_rms_m"] <= 0.25 and m["lateral_offset_max_m"] <= 0.8, m  # corners cut in the lane
    assert m["speed_error_rms_mps"] <= 0.5
    assert m["collisions"] == 0 and m["teleports"] == 0
    assert m["travel_time_s"] == pytest.approx(plain_travel, rel=0.25)
    c = trajectory(tmp_path / "out", ego)
    for col in ("x", "y", "z", "yaw", "vx", "vy", "yaw_rate", "ax", "ay", "grade"):
        assert np.all(np.isfinite(c[col])), col
    on = np.array([bool(lane) for lane in c["lane"]])  # SUMO has no slope off the network (a corner cut past its lanes)
    assert np.all(np.isfinite(c["slope"][on])) and not np.any(np.isfinite(c["slope"][~on]))
    assert np.all(c["vx"] >= 0.0)
    if name == "ingolstadt":  # x ~ 211 000 m, y ~ 451 000 m: positions must stay smooth to the centimetre
        step = np.hypot(np.diff(c["x"]), np.diff(c["y"]))
        speed = np.hypot(c["vx"], c["vy"])
        assert np.all(np.abs(step - 0.05 * (speed[1:] + speed[:-1])) < 0.01)
    if name == "monaco":  # noisy OSM elevation: the grade the model sees is filtered and clamped
        assert np.max(np.abs(c["slope"])) > 0.1 and np.max(np.abs(c["grade"])) <= 0.35 + 1e-9
