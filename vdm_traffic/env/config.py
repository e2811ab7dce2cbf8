"""The environment's `config`: highway-env's keys, meanings and (highway-v0's) defaults where they
apply, checked at construction so that a bad key or value fails with one line naming it."""

from __future__ import annotations

import copy
import math
from typing import Any, Mapping

KINEMATICS_FEATURES = ("presence", "x", "y", "vx", "vy", "heading", "cos_h", "sin_h", "long_off", "lat_off", "ang_off")
DEFAULT_FEATURES = ["presence", "x", "y", "vx", "vy"]  # highway-env's KinematicObservation.FEATURES
MAX_SPEED = 40.0  # m/s, highway-env's Vehicle.MAX_SPEED: its default normalisation ranges derive from it
LANE_WIDTH = 4.0  # m, highway-env's AbstractLane.DEFAULT_WIDTH (the default y range: +-4 m per lane)
DEFAULT_TARGET_SPEEDS = [20.0, 25.0, 30.0]  # m/s, highway-env's MDPVehicle.DEFAULT_TARGET_SPEEDS

DEFAULT_CONFIG: dict[str, Any] = {
    "observation": {"type": "Kinematics"},
    "action": {"type": "DiscreteMetaAction"},
    "simulation_frequency": None,  # Hz; None: the scenario's SUMO step (1 / step_length)
    "policy_frequency": 1,  # Hz
    "duration": 40.0,  # s after the agent's departure (the scenario's own end also truncates)
    "collision_reward": -1.0,
    "right_lane_reward": 0.1,
    "high_speed_reward": 0.4,
    "lane_change_reward": 0.0,
    "reward_speed_range": [20.0, 30.0],
    "normalize_reward": True,
    "offroad_terminal": False,
    "screen_width": 600,  # px (rgb_array)
    "screen_height": 150,
    "scaling": 5.5,  # px per m
    "centering_position": [0.3, 0.5],
    "sumo_warnings": False,  # False: SUMO runs with --no-warnings
}

OBSERVATION_DEFAULTS = {
    "Kinematics": {"type": "Kinematics", "features": DEFAULT_FEATURES, "vehicles_count": 5, "features_range": None,
                   "absolute": False, "order": "sorted", "normalize": True, "clip": True, "see_behind": False,
                   "observe_intentions": False, "include_obstacles": True},
}
ACTION_DEFAULTS = {
    "ContinuousAction": {"type": "ContinuousAction", "longitudinal": True, "lateral": True, "clip": True},
    "DiscreteMetaAction": {"type": "DiscreteMetaAction", "longitudinal": True, "lateral": True,
                           "target_speeds": None},
}
# highway-env keys that describe its own road and traffic: here the scenario does
NOT_APPLICABLE = {"lanes_count", "vehicles_count", "vehicles_density", "controlled_vehicles", "initial_lane_id",
                  "ego_spacing", "other_vehicles_type", "manual_control", "real_time_rendering",
                  "show_trajectories", "render_agent", "offscreen_rendering", "neighbour_vehicles_connected_lanes"}


class ConfigError(ValueError):
    """A bad `config` key or value (the message is one line and names the key)."""


def _number(key: str, value: Any, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"config[{key!r}] must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ConfigError(f"config[{key!r}] must be > 0, got {value!r}")
    return float(value)


def _bool(key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"config[{key!r}] must be true or false, got {value!r}")
    return value


def _pair(key: str, value: Any, increasing: bool = True) -> list[float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ConfigError(f"config[{key!r}] must be [low, high], got {value!r}")
    lo, hi = (_number(key, v) for v in value)
    if increasing and not lo < hi:
        raise ConfigError(f"config[{key!r}] must be [low, high] with low < high, got {value!r}")
    return [lo, hi]


def _section(key: str, value: Any, defaults: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"config[{key!r}] must be a table with a 'type', got {value!r}")
    kind = value.get("type")
    if kind not in defaults:
        raise ConfigError(f"config[{key!r}]['type'] must be one of {', '.join(defaults)}, got {kind!r}")
    out = copy.deepcopy(dict(defaults[kind]))
    for k, v in value.items():
        if k not in out:
            raise ConfigError(f"config[{key!r}][{k!r}]: unknown key for {kind} (known: {', '.join(out)})")
        out[k] = v
    return out


def _observation(obs: dict[str, Any]) -> dict[str, Any]:
    key = "observation"
    feats = obs["features"]
    if not isinstance(feats, (list, tuple)) or not feats:
        raise ConfigError(f"config[{key!r}]['features'] must be a non-empty list, got {feats!r}")
    for f in feats:
        if f not in KINEMATICS_FEATURES:
            raise ConfigError(f"config[{key!r}]['features']: unknown feature {f!r} (known: {', '.join(KINEMATICS_FEATURES)})")
    obs["features"] = list(feats)
    n = obs["vehicles_count"]
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"config[{key!r}]['vehicles_count'] must be an integer >= 1, got {n!r}")
    if obs["order"] not in ("sorted", "shuffled"):
        raise ConfigError(f"config[{key!r}]['order'] must be 'sorted' or 'shuffled', got {obs['order']!r}")
    for k in ("absolute", "normalize", "clip", "see_behind", "include_obstacles"):
        _bool(f"{key}.{k}", obs[k])
    if obs["observe_intentions"]:
        raise ConfigError(f"config[{key!r}]['observe_intentions']: not supported (no destination features)")
    fr = obs["features_range"]
    if fr is not None:
        if not isinstance(fr, Mapping):
            raise ConfigError(f"config[{key!r}]['features_range'] must map features to [min, max], got {fr!r}")
        for f, r in fr.items():
            if f not in KINEMATICS_FEATURES:
                raise ConfigError(f"config[{key!r}]['features_range']: unknown feature {f!r}")
            _pair(f"{key}.features_range.{f}", r)
        obs["features_range"] = {f: [float(r[0]), float(r[1])] for f, r in fr.items()}
    return obs


def _action(act: dict[str, Any]) -> dict[str, Any]:
    key = "action"
    for k in ("longitudinal", "lateral"):
        _bool(f"{key}.{k}", act[k])
    if not (act["longitudinal"] or act["lateral"]):
        raise ConfigError(f"config[{key!r}]: at least one of 'longitudinal' and 'lateral' must be true")
    if act["type"] == "ContinuousAction":
        _bool(f"{key}.clip", act["clip"])
    else:
        speeds = act["target_speeds"]
        if speeds is None:
            speeds = DEFAULT_TARGET_SPEEDS
        if not isinstance(speeds, (list, tuple)) and not hasattr(speeds, "tolist"):
            raise ConfigError(f"config[{key!r}]['target_speeds'] must be a list of speeds (m/s), got {speeds!r}")
        speeds = [_number(f"{key}.target_speeds", float(s) if hasattr(s, "item") else s) for s in list(speeds)]
        if len(speeds) < 2 or any(b <= a for a, b in zip(speeds, speeds[1:])) or speeds[0] < 0:
            raise ConfigError(f"config[{key!r}]['target_speeds'] must be >= 2 increasing speeds >= 0, got {speeds!r}")
        act["target_speeds"] = speeds
    return act


def resolve_config(config: Mapping[str, Any] | None) -> dict[str, Any]:
    """The full config: DEFAULT_CONFIG updated by `config` (the observation and action tables are
    completed with their type's defaults), every value checked."""
    if config is not None and not isinstance(config, Mapping):
        raise ConfigError(f"config must be a dict, got {config!r}")
    out = copy.deepcopy(DEFAULT_CONFIG)
    for k, v in (config or {}).items():
        if k in NOT_APPLICABLE:
            raise ConfigError(f"config[{k!r}] does not apply here: the road and traffic come from the scenario")
        if k not in out:
            raise ConfigError(f"config[{k!r}]: unknown key (known: {', '.join(out)})")
        out[k] = v
    out["observation"] = _observation(_section("observation", out["observation"], OBSERVATION_DEFAULTS))
    out["action"] = _action(_section("action", out["action"], ACTION_DEFAULTS))
    if out["simulation_frequency"] is not None:
        _number("simulation_frequency", out["simulation_frequency"], positive=True)
    for k in ("policy_frequency", "duration", "scaling"):
        out[k] = _number(k, out[k], positive=True)
    for k in ("collision_reward", "right_lane_reward", "high_speed_reward", "lane_change_reward"):
        out[k] = _number(k, out[k])
    out["reward_speed_range"] = _pair("reward_speed_range", out["reward_speed_range"])
    out["centering_position"] = _pair("centering_position", out["centering_position"], increasing=False)
    for k in ("normalize_reward", "offroad_terminal", "sumo_warnings"):
        _bool(k, out[k])
    for k in ("screen_width", "screen_height"):
        v = out[k]
        if isinstance(v, bool) or not isinstance(v, int) or v < 16:
            raise ConfigError(f"config[{k!r}] must be an integer >= 16 (pixels), got {v!r}")
    if out["normalize_reward"] and not out["collision_reward"] < out["high_speed_reward"] + out["right_lane_reward"]:
        raise ConfigError("config['normalize_reward']: needs collision_reward < high_speed_reward + right_lane_reward")
    return out
