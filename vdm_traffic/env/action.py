"""highway-env's action types, executed by the plug-in on the dynamic ego.

- ContinuousAction: Box(-1, 1, (2,)), [longitudinal, lateral] (one entry when only one is on):
  longitudinal > 0 is the throttle fraction, < 0 the brake fraction; lateral is the normalised
  road-wheel angle, POSITIVE TO THE RIGHT (highway-env's steering sign: its y axis points to the
  right). Applied with `plugin.set_controls` before every SUMO step of the action; the axis that is
  off (longitudinal / lateral = False) keeps the project's driver's value for that step.
- DiscreteMetaAction: 0 LANE_LEFT, 1 IDLE, 2 LANE_RIGHT, 3 FASTER, 4 SLOWER (highway-env's
  indices; longitudinal only: 0 SLOWER, 1 IDLE, 2 FASTER; lateral only: 0 LANE_LEFT, 1 IDLE,
  2 LANE_RIGHT). FASTER / SLOWER move the target speed to target_speeds[index of the present speed
  +- 1] (highway-env's MDPVehicle); LANE_LEFT / LANE_RIGHT ask for one change to that lane, none
  where there is no lane. Executed by the driver through `plugin.command(id, lane_change=+-1,
  max_speed=target)`: the target caps the driver's speed below SUMO's safe speed (a leader, the
  limit), and SUMO's own lane-change wishes are ignored from the first action on. A change the
  driver cannot start at once (on a junction, within 3 s of the last one) stays asked for through
  the following IDLE / FASTER / SLOWER actions, like highway-env's target lane.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

ACTIONS_ALL = {0: "LANE_LEFT", 1: "IDLE", 2: "LANE_RIGHT", 3: "FASTER", 4: "SLOWER"}
ACTIONS_LONGI = {0: "SLOWER", 1: "IDLE", 2: "FASTER"}
ACTIONS_LAT = {0: "LANE_LEFT", 1: "IDLE", 2: "LANE_RIGHT"}


class ContinuousAction:
    per_frame = True

    def __init__(self, cfg: dict[str, Any]) -> None:
        self.longitudinal, self.lateral, self.clip = cfg["longitudinal"], cfg["lateral"], cfg["clip"]
        self.size = 2 if self.longitudinal and self.lateral else 1
        self.space = spaces.Box(-1.0, 1.0, shape=(self.size,), dtype=np.float32)

    def reset(self, plugin: Any, ego: str) -> None:
        self.plugin, self.ego = plugin, ego

    def prepare(self, action: Any) -> tuple[float | None, float | None]:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (self.size,) or not np.all(np.isfinite(a)):
            raise ValueError(f"invalid action {action!r}: {self.size} finite values in [-1, 1] expected")
        if self.clip:
            a = np.clip(a, -1.0, 1.0)
        elif np.any(np.abs(a) > 1.0):
            raise ValueError(f"invalid action {action!r}: values must be in [-1, 1]")
        lon = float(a[0]) if self.longitudinal else None
        lat = float(a[-1]) if self.lateral else None
        return lon, lat

    def apply(self, prepared: tuple[float | None, float | None]) -> None:
        lon, lat = prepared
        if lon is None or lat is None:
            driver = self.plugin.state(self.ego).controls  # what the driver chose for the coming step
        if lon is None:
            throttle, brake = driver.throttle, driver.brake
        else:
            throttle, brake = (lon, 0.0) if lon >= 0.0 else (0.0, -lon)
        steer = driver.steer if lat is None else -lat  # the model's steer is + left
        self.plugin.set_controls(self.ego, throttle, brake, steer)

    def lane_change(self, action: Any) -> bool:
        return False


class DiscreteMetaAction:
    per_frame = False

    def __init__(self, cfg: dict[str, Any]) -> None:
        lon, lat = cfg["longitudinal"], cfg["lateral"]
        self.actions = ACTIONS_ALL if lon and lat else (ACTIONS_LONGI if lon else ACTIONS_LAT)
        self.target_speeds = np.array(cfg["target_speeds"], dtype=np.float64)
        self.space = spaces.Discrete(len(self.actions))
        self.speed_index = 0

    def speed_to_index(self, speed: float) -> int:
        """highway-env's MDPVehicle.speed_to_index: the nearest target speed (uniform grid assumed)."""
        ts = self.target_speeds
        x = (speed - ts[0]) / (ts[-1] - ts[0])
        return int(np.clip(np.round(x * (ts.size - 1)), 0, ts.size - 1))

    def reset(self, plugin: Any, ego: str) -> None:
        self.plugin, self.ego = plugin, ego
        self.speed_index = self.speed_to_index(plugin.agents[ego].now().state.vx)  # MDPVehicle.__init__

    @property
    def target_speed(self) -> float:
        return float(self.target_speeds[self.speed_index])

    def prepare(self, action: Any) -> str:
        try:
            index = int(action)
        except (TypeError, ValueError):
            raise ValueError(f"invalid action {action!r}: an index in 0..{len(self.actions) - 1}") from None
        if index not in self.actions or (isinstance(action, float) and not action.is_integer()):
            raise ValueError(f"invalid action {action!r}: an index in 0..{len(self.actions) - 1}")
        return self.actions[index]

    def apply(self, name: str) -> None:
        lane = 0
        if name in ("FASTER", "SLOWER"):
            speed = self.plugin.agents[self.ego].now().state.vx
            step = 1 if name == "FASTER" else -1
            self.speed_index = int(np.clip(self.speed_to_index(speed) + step, 0, self.target_speeds.size - 1))
        agent = self.plugin.agents[self.ego]
        if name in ("LANE_LEFT", "LANE_RIGHT"):
            r = agent.reading  # SUMO's lane index counts from the right
            lanes = self.plugin.sumo.edge_lane_count(r.edge) if r.lane else 0
            want = 1 if name == "LANE_LEFT" else -1
            lane = want if r.lane and 0 <= r.lane_index + want < lanes else 0  # no lane there: no change
        elif agent.command is not None:
            lane = agent.command.lane_change  # a change asked for and not started yet goes on (a target lane)
        self.plugin.command(self.ego, lane_change=lane, max_speed=self.target_speed)

    def lane_change(self, name: str) -> bool:
        return name in ("LANE_LEFT", "LANE_RIGHT")


def action_type(cfg: dict[str, Any]):
    return ContinuousAction(cfg) if cfg["type"] == "ContinuousAction" else DiscreteMetaAction(cfg)

