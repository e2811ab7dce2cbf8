"""`SumoEnv` ("vdm_traffic/Sumo-v0"): a Gymnasium environment on a scenario's SUMO traffic with the
dynamic ego as the agent, in highway-env's conventions (docs/env.md)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Mapping

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from vdm_traffic.env.action import action_type
from vdm_traffic.env.config import ConfigError, resolve_config
from vdm_traffic.env.observation import KinematicsObservation
from vdm_traffic.env.rewards import reward, rewards
from vdm_traffic.errors import InputError
from vdm_traffic.scenario import Scenario, load_scenario
from vdm_traffic.sumo.adapter import SumoError

TRUNCATING = ("arrived",)  # ego end reasons that truncate; every other one (collision, removed, ...) terminates
_LIBSUMO_OWNER: list[int] = []  # id of the env that holds this process's libsumo (one SUMO per process)


def prepare_scenario(scenario: str | Path | Scenario, config: dict[str, Any]) -> tuple[Scenario, float, int]:
    """The scenario for the env (its first ego only, the step of simulation_frequency, SUMO's warnings
    as configured), SUMO's step and the SUMO steps per action; ConfigError on what does not fit."""
    try:
        scn = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    except InputError as err:
        raise ConfigError(f"scenario: {err}") from None
    if scn.spec.driver.mode != "dynamic":
        raise ConfigError(f"scenario: {scn.path}: [driver] mode must be 'dynamic' for the env, got {scn.spec.driver.mode!r}")
    sumo_spec = scn.spec.sumo
    step = sumo_spec.step_length
    f_sim = config["simulation_frequency"]
    if f_sim is not None:
        step = 1.0 / f_sim
        if not 0 < step <= 1.0:
            raise ConfigError(f"config['simulation_frequency'] must be >= 1 Hz, got {f_sim!r}")
    frames = round(1.0 / (config["policy_frequency"] * step))
    if frames < 1 or abs(frames * step * config["policy_frequency"] - 1.0) > 1e-6:
        raise ConfigError(f"config['policy_frequency'] = {config['policy_frequency']:g} Hz: SUMO's step "
                          f"({step:g} s) must divide its period")
    extra = list(sumo_spec.extra_args) + ([] if config["sumo_warnings"] else ["--no-warnings", "true"])
    spec = scn.spec.model_copy(update={"sumo": sumo_spec.model_copy(update={"step_length": step,
                                                                         "extra_args": extra})})
    return dataclasses.replace(scn, spec=spec, egos=scn.egos[:1]), step, frames  # only the agent is the plug-in's


class SumoEnv(gym.Env):
    """The scenario's first ego is the agent (a dynamic vehicle of the plug-in); everything else is
    SUMO's traffic. `config`: highway-env's keys (see `config.DEFAULT_CONFIG`, docs/env.md)."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, scenario: str | Path | Scenario | None = None, config: Mapping[str, Any] | None = None,
                 render_mode: str | None = None) -> None:
        super().__init__()
        if scenario is None:
            raise ConfigError("scenario: a scenario file is needed (gymnasium.make(..., scenario='path/scenario.toml'))")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.config = resolve_config(config)
        self.scenario, step, frames = prepare_scenario(scenario, self.config)
        scn = self.scenario
        self.ego = scn.egos[0].spec.id
        self.ego_length = scn.egos[0].vehicle.length
        self.dt, self.frames = step, frames
        self.render_mode = render_mode
        self.observation_type = KinematicsObservation(self.config["observation"], lambda: self.np_random)
        self.action_type = action_type(self.config["action"])
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=self.observation_type.shape, dtype=np.float32)
        self.action_space = self.action_type.space
        self.sim = None
        self._sumo = None
        self._renderer = None
        self._half_widths: dict[str, float] = {}
        self._done = True
        self._obs = np.zeros(self.observation_type.shape, dtype=np.float32)

    # -- gymnasium ------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        from vdm_traffic.simulation import Simulation  # imports libsumo: only when an env is used

        if self._sumo is None and self.render_mode != "human":
            if _LIBSUMO_OWNER and _LIBSUMO_OWNER[0] != id(self):
                raise RuntimeError("libsumo runs one SUMO per process and another SumoEnv holds it: close it "
                                   "first, or use one process per env (gymnasium.vector.AsyncVectorEnv)")
            _LIBSUMO_OWNER[:] = [id(self)]
        sumo_seed = int(seed) % 2**31 if seed is not None else int(self.np_random.integers(0, 2**31 - 1))  # SUMO: int32
        scn = self.scenario
        scn = dataclasses.replace(scn, spec=scn.spec.model_copy(
            update={"sumo": scn.spec.sumo.model_copy(update={"seed": sumo_seed})}))
        self.sim = Simulation(scn, gui=self.render_mode == "human")
        self.sim.start(self._sumo)
        self._sumo = sumo = self.sim.sumo
        plugin = self.plugin = self.sim.plugin
        status = plugin.status(self.ego)
        while status.phase == "pending":  # the episode starts when the agent is in the network
            if sumo.time >= scn.end - 1e-9:
                raise RuntimeError(f"ego {self.ego!r} did not depart before the scenario's end ({scn.end:g} s)")
            sumo.step()
            status = plugin.status(self.ego)
        if status.phase != "active":
            raise RuntimeError(f"ego {self.ego!r} ended at its departure: {status.end_reason}")
        self.agent = plugin.agents[self.ego]
        self._vehicle = sumo._sim.vehicle
        self.t0 = sumo.time
        self.t_end = min(self.t0 + self.config["duration"], scn.end)
        self.distance0 = self._vehicle.getDistance(self.ego)
        route = self.agent.route
        self.max_lanes = max(sumo.edge_lane_count(e) for e in route)
        self.observation_type.reset(sumo, self.ego, self.max_lanes, self.ego_length)
        self.action_type.reset(plugin, self.ego)
        if self.render_mode == "human":
            try:
                sumo._sim.gui.trackVehicle("View #0", self.ego)
            except Exception:  # noqa: BLE001 - a view name of another GUI: follow it by hand
                pass
        self._done = False
        self._last_reading = self.agent.reading
        self._lane_index = self._last_reading.lane_index
        self._obs = self._observe()
        return self._obs, self._info(None, rewards(self, None))

    def step(self, action):
        if self._done:
            raise RuntimeError("the episode is over: call reset()")
        prepared = self.action_type.prepare(action)
        sumo, plugin, act = self._sumo, self.plugin, self.action_type
        for k in range(self.frames):
            if k == 0 or act.per_frame:
                act.apply(prepared)
            try:
                sumo.step()
            except SumoError:
                if sumo.exists(self.ego):
                    raise
                # the ego was removed by another client: libsumo fails the step at its end (the ego's
                # context subscription), after SUMO moved on and before the listeners ran: run ours
                plugin.step()
            if self.agent.status.phase != "active":
                break
        status = self.agent.status
        active = status.phase == "active"
        if active:
            self._obs = self._observe()
        rewarded = rewards(self, prepared)
        value = reward(self.config, rewarded)
        offroad = not rewarded["on_road_reward"]
        terminated = (not active and status.end_reason not in TRUNCATING) or (self.config["offroad_terminal"] and offroad)
        truncated = not terminated and (not active or sumo.time >= self.t_end - 1e-9)
        self._done = terminated or truncated
        self._lane_index = self._reading().lane_index
        if self.render_mode == "human":
            self.render()
        return self._obs, value, terminated, truncated, self._info(action, rewarded)

    def render(self):
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                from vdm_traffic.env.render import TopView

                self._renderer = TopView(self.config)
            return self._renderer.draw(self)
        return None

    def close(self) -> None:
        if self.sim is not None:
            self.sim.close()
            self.sim = None
        self._sumo = None
        if _LIBSUMO_OWNER and _LIBSUMO_OWNER[0] == id(self):
            _LIBSUMO_OWNER.clear()
        self._done = True

    # -- helpers --------------------------------------------------------------------------------
    def _reading(self):
        """SUMO's last reading of the ego (kept when the ego is gone)."""
        r = self.agent.reading
        if r is None:
            return self._last_reading
        self._last_reading = r
        return r

    def _lanes_here(self) -> int:
        r = self._reading()
        return self._sumo.edge_lane_count(r.edge) if r.lane else self.max_lanes

    def _observe(self) -> np.ndarray:
        snap = self.agent.now()
        r = self._reading()
        distance = self._vehicle.getDistance(self.ego) - self.distance0
        return self.observation_type.observe(snap, r, self._lanes_here(), distance)

    def _info(self, action: Any, rewards: dict[str, float]) -> dict[str, Any]:
        snap = self.agent.now()
        status = self.agent.status
        return {
            "speed": float(snap.state.vx),
            "crashed": status.end_reason == "collision",
            "action": action,
            "rewards": rewards,
            "forces": snap.forces._asdict(),
            "sumo_wanted_speed": float(self._reading().v_desired),
            "end_reason": status.end_reason,
            "time": self._sumo.time - self.t0,
        }
