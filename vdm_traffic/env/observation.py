"""highway-env's `Kinematics` observation, from SUMO around the ego.

Rows: the ego first, then up to vehicles_count - 1 neighbours within PERCEPTION_DISTANCE (200 m,
centre to centre), nearest first by longitudinal distance ("sorted"), those more than two ego
lengths behind left out unless see_behind; missing rows are zeros. Neighbours come from one
libsumo context subscription on the ego (re-made on each reset).

Frames (highway-env's axes: x forward, y to the RIGHT, headings positive clockwise):
- absolute = False: neighbours relative to the ego in the ego's frame (its CoG and heading):
  x, y their centre, vx, vy their velocity minus the ego's, heading theirs minus the ego's;
  the ego row is in the road frame at the ego: x the distance driven since the episode began,
  y the lateral position from the leftmost lane's centre (lane i at about 4 i m, like highway-env),
  vx, vy its velocity along / across the lane, heading its angle to the lane.
- absolute = True: every row in SUMO's network frame (x east, y north, heading
  counter-clockwise from +x), as SUMO has it.
long_off, lat_off (m along the lane / + right of its centre) and ang_off (to the lane, + clockwise)
are lane-relative in both. Normalisation maps features_range (default x +-200 m, y +-4 m per lane
of the widest edge of the ego's route, vx, vy +-80 m/s, as highway-env's) onto [-1, 1], clipped.
"""

from __future__ import annotations

import bisect
import math
from typing import Any

import numpy as np
import traci.constants as tc

from vdm_traffic.env.config import LANE_WIDTH, MAX_SPEED

PERCEPTION_DISTANCE = 5.0 * MAX_SPEED  # m, highway-env's AbstractEnv.PERCEPTION_DISTANCE
LANE_VARS = ("long_off", "lat_off", "ang_off")
POS, SPEED, ANGLE = tc.VAR_POSITION, tc.VAR_SPEED, tc.VAR_ANGLE


def _wrap(a: float) -> float:
    return math.remainder(a, 2.0 * math.pi)


class LaneGeometry:
    """Lane directions along SUMO's lane polylines (cached per lane)."""

    def __init__(self, sumo: Any) -> None:
        self.sumo = sumo
        self._cum: dict[str, tuple[list[float], list[float]]] = {}

    def angle(self, lane: str, pos: float) -> float:
        """Direction of `lane` at `pos` m from its start, rad counter-clockwise from +x."""
        entry = self._cum.get(lane)
        if entry is None:
            shape = self.sumo.lane_shape(lane)
            cum, angles, s = [], [], 0.0
            for (x0, y0), (x1, y1) in zip(shape, shape[1:]):
                cum.append(s)
                angles.append(math.atan2(y1 - y0, x1 - x0))
                s += math.hypot(x1 - x0, y1 - y0)
            entry = self._cum[lane] = (cum or [0.0], angles or [0.0])
        cum, angles = entry
        return angles[max(bisect.bisect_right(cum, pos) - 1, 0)]


class KinematicsObservation:
    def __init__(self, cfg: dict[str, Any], np_random_getter) -> None:
        self.features = cfg["features"]
        self.count = cfg["vehicles_count"]
        self.absolute = cfg["absolute"]
        self.normalize, self.clip = cfg["normalize"], cfg["clip"]
        self.see_behind = cfg["see_behind"]
        self.shuffled = cfg["order"] == "shuffled"
        self.user_range = cfg["features_range"]
        self.np_random = np_random_getter
        self.lane_vars = any(f in LANE_VARS for f in self.features)
        self.vars = [POS, SPEED, ANGLE]
        if self.lane_vars:
            self.vars += [tc.VAR_LANE_ID, tc.VAR_LANEPOSITION, tc.VAR_LANEPOSITION_LAT]
        self.shape = (self.count, len(self.features))
        self._index = {f: i for i, f in enumerate(self.features)}

    # -- per episode ------------------------------------------------------------------------
    def reset(self, sumo: Any, ego: str, max_lanes: int, ego_length: float) -> None:
        self.sumo, self.ego = sumo, ego
        self.behind = -math.inf if self.see_behind else -2.0 * ego_length  # highway-env: 2 ego lengths
        self.geometry = LaneGeometry(sumo)
        self.v = sumo._sim.vehicle
        self.v.subscribeContext(ego, tc.CMD_GET_VEHICLE_VARIABLE, PERCEPTION_DISTANCE + 20.0, self.vars)
        ranges = self.user_range
        if ranges is None:
            ranges = {"x": [-5.0 * MAX_SPEED, 5.0 * MAX_SPEED], "y": [-LANE_WIDTH * max_lanes, LANE_WIDTH * max_lanes],
                      "vx": [-2.0 * MAX_SPEED, 2.0 * MAX_SPEED], "vy": [-2.0 * MAX_SPEED, 2.0 * MAX_SPEED]}
        # lmap(v, [a, b], [-1, 1]) = (v - a) * 2 / (b - a) - 1, per column
        self._norm_of = {f: (r[0], 2.0 / (r[1] - r[0])) for f, r in ranges.items() if self.normalize}
        self._lengths: dict[str, float] = {}  # half lengths of the vehicles seen (static per vehicle)

    # -- per step ---------------------------------------------------------------------------
    def observe(self, snapshot, reading, lane_count: int, distance: float) -> np.ndarray:
        """snapshot: the ego's model state now; reading: SUMO's reading of it now (agents.EgoReading)."""
        st = snapshot.state
        yaw, c, s = st.yaw, math.cos(st.yaw), math.sin(st.yaw)
        evx, evy = st.vx * c - st.vy * s, st.vx * s + st.vy * c  # world velocity of the CoG
        lane_angle = self.geometry.angle(reading.lane, reading.lane_pos) if reading.lane else yaw
        rel = _wrap(yaw - lane_angle)
        # SUMO has no lane position off the network, nor an offset at a lane's end clamp (nan, Sumo.read): 0 there
        pos, lateral = reading.lane_pos, reading.lateral_offset
        pos, lateral = (pos if pos == pos else 0.0), (lateral if lateral == lateral else 0.0)
        ego = {"presence": 1.0, "long_off": pos, "lat_off": -lateral, "ang_off": -rel}
        if self.absolute:
            ego.update(x=st.x, y=st.y, vx=evx, vy=evy, heading=yaw)
        else:
            cr, sr = math.cos(rel), math.sin(rel)
            n = max(lane_count, 1)
            ego.update(x=distance, y=(n - 1 - max(reading.lane_index, 0)) * LANE_WIDTH - lateral,
                       vx=st.vx * cr - st.vy * sr, vy=-(st.vx * sr + st.vy * cr), heading=-rel)
        flat = self._row(ego)
        others = []
        behind, ego_id, lengths = self.behind, self.ego, self._lengths
        r2 = PERCEPTION_DISTANCE * PERCEPTION_DISTANCE
        for vid, r in self.v.getContextSubscriptionResults(ego_id).items():
            if vid == ego_id:
                continue
            half = lengths.get(vid)
            if half is None:
                half = lengths[vid] = 0.5 * self.v.getLength(vid)
            px, py = r[POS]
            oyaw = math.radians(90.0 - r[ANGLE])  # SUMO: degrees clockwise from north
            oc, os_ = math.cos(oyaw), math.sin(oyaw)
            dx, dy = px - half * oc - st.x, py - half * os_ - st.y
            if dx * dx + dy * dy >= r2:
                continue
            lon = dx * c + dy * s
            if lon <= behind:
                continue
            others.append((abs(lon), vid, lon, dx, dy, r, oyaw, oc, os_))
        others.sort()
        rows = 1
        for _, vid, lon, dx, dy, r, oyaw, oc, os_ in others[:self.count - 1]:
            sp = r[SPEED]
            ovx, ovy = sp * oc, sp * os_
            if self.absolute:
                d = {"presence": 1.0, "x": st.x + dx, "y": st.y + dy, "vx": ovx, "vy": ovy, "heading": oyaw}
            else:
                rvx, rvy = ovx - evx, ovy - evy
                d = {"presence": 1.0, "x": lon, "y": dx * s - dy * c, "vx": rvx * c + rvy * s,
                     "vy": rvx * s - rvy * c, "heading": -_wrap(oyaw - yaw)}
            if self.lane_vars:
                lane = r[tc.VAR_LANE_ID]
                pos = r[tc.VAR_LANEPOSITION]
                d.update(long_off=pos, lat_off=-r[tc.VAR_LANEPOSITION_LAT],
                         ang_off=-_wrap(oyaw - self.geometry.angle(lane, pos)) if lane else 0.0)
            flat += self._row(d)
            rows += 1
        obs = np.zeros(self.shape, dtype=np.float32)
        obs[:rows] = np.array(flat, dtype=np.float32).reshape(rows, -1)
        if not reading.lane:  # off every lane: the lane-relative values are unknown (SUMO's nan): 0
            np.nan_to_num(obs, copy=False, nan=0.0)
        if self.shuffled:
            self.np_random().shuffle(obs[1:])
        return obs

    def _row(self, d: dict[str, float]) -> list[float]:
        """One vehicle's features, normalised (lmap onto [-1, 1]) and clipped as configured."""
        out = []
        norm = self._norm_of
        for f in self.features:
            if f == "cos_h":
                v = math.cos(d["heading"])
            elif f == "sin_h":
                v = math.sin(d["heading"])
            else:
                v = d[f]
            n = norm.get(f)
            if n is not None:
                v = (v - n[0]) * n[1] - 1.0
                if self.clip:
                    v = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
            out.append(v)
        return out
