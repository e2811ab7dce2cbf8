"""highway-env's rewards (HighwayEnv._rewards / _reward) on the SUMO ego."""

from __future__ import annotations

import math
from typing import Any


def lmap(v: float, x: tuple[float, float], y: tuple[float, float]) -> float:
    return y[0] + (v - x[0]) * (y[1] - y[0]) / (x[1] - x[0])


def on_road(env) -> bool:
    """highway-env's `on_road`: the ego (front bumper) within the road's outer lane edges."""
    r = env._reading()
    if not r.lane:
        return False
    if r.lane.startswith(":"):
        return True  # junction-internal lanes: each its own edge, no outer edges to check
    half = env._half_widths.get(r.lane)
    if half is None:
        half = env._half_widths[r.lane] = 0.5 * float(env._sumo._sim.lane.getWidth(r.lane))
    n = env._sumo.edge_lane_count(r.edge)
    return not ((r.lane_index == 0 and r.lateral_offset < -half) or
                (r.lane_index == n - 1 and r.lateral_offset > half))


def rewards(env, prepared: Any) -> dict[str, float]:
    """highway-env's HighwayEnv._rewards (+ lane_change_reward as in its merge-v0)."""
    status = env.agent.status
    r = env._reading()
    st = env.agent.now().state
    n = env._lanes_here()
    lane_from_left = n - 1 - max(r.lane_index, 0) if r.lane else 0
    rel = 0.0
    if r.lane and not math.isnan(r.lane_pos):
        rel = st.yaw - env.observation_type.geometry.angle(r.lane, r.lane_pos)
    forward_speed = st.vx * math.cos(rel) - st.vy * math.sin(rel)
    if prepared is None:
        lane_change = False
    elif env.config["action"]["type"] == "DiscreteMetaAction":
        lane_change = env.action_type.lane_change(prepared)
    else:
        lane_change = r.lane_index != env._lane_index
    return {
        "collision_reward": float(status.end_reason == "collision"),
        "right_lane_reward": lane_from_left / max(n - 1, 1),
        "high_speed_reward": min(max(lmap(forward_speed, env.config["reward_speed_range"], (0.0, 1.0)), 0.0), 1.0),
        "lane_change_reward": float(lane_change),
        "on_road_reward": float(on_road(env)),
    }


def reward(cfg: dict[str, Any], rewards: dict[str, float]) -> float:
    """highway-env's HighwayEnv._reward: the weighted sum, normalised onto [0, 1] over [collision_reward,
    high_speed_reward + right_lane_reward] if normalize_reward, times on_road_reward."""
    reward = sum(cfg.get(name, 0.0) * value for name, value in rewards.items() if name != "on_road_reward")
    if cfg["normalize_reward"]:
        reward = lmap(reward, (cfg["collision_reward"], cfg["high_speed_reward"] + cfg["right_lane_reward"]), (0.0, 1.0))
    return float(reward * rewards["on_road_reward"])
