"""`render_mode="rgb_array"`: a top view around the ego with matplotlib (Agg), in highway-env's
layout: the ego's heading points right, its right side down, the ego at `centering_position`
of a `screen_width` x `screen_height` image at `scaling` px per m. Lanes grey, SUMO's vehicles
yellow, the ego green (red once crashed)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import traci.constants as tc
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure

from vdm_traffic.sumo.convert import yaw_from_sumo_angle


def _box(x: float, y: float, yaw: float, length: float, width: float, front: bool) -> np.ndarray:
    """Corners of a vehicle; (x, y) its front bumper (front=True) or its centre."""
    c, s = math.cos(yaw), math.sin(yaw)
    cx, cy = (x - 0.5 * length * c, y - 0.5 * length * s) if front else (x, y)
    hl, hw = 0.5 * length, 0.5 * width
    return np.array([(cx + a * c - b * s, cy + a * s + b * c) for a, b in ((hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw))])


class TopView:
    def __init__(self, cfg: dict[str, Any]) -> None:
        self.w, self.h = cfg["screen_width"], cfg["screen_height"]
        self.scale = cfg["scaling"]
        self.centre = cfg["centering_position"]
        self.fig = Figure(figsize=(self.w / 100.0, self.h / 100.0), dpi=100)
        self.canvas = FigureCanvasAgg(self.fig)
        self.fig.patch.set_facecolor((0.39, 0.39, 0.39))
        self.ax = self.fig.add_axes((0, 0, 1, 1))
        self._lanes: list[tuple[np.ndarray, float]] | None = None
        self._net_of = None

    def _lane_shapes(self, sumo: Any) -> list[tuple[np.ndarray, float]]:
        if self._lanes is None or self._net_of is not sumo:
            lane = sumo._sim.lane
            self._lanes = [(np.array(sumo.lane_shape(lid)), float(lane.getWidth(lid))) for lid in lane.getIDList()]
            self._net_of = sumo
        return self._lanes

    def draw(self, env: Any) -> np.ndarray:
        sumo, agent = env._sumo, env.agent
        st = agent.now().state
        ox, oy, yaw = st.x, st.y, st.yaw
        c, s = math.cos(yaw), math.sin(yaw)

        def to_view(p: np.ndarray) -> np.ndarray:  # network frame -> ego frame, x forward, y to the right
            d = p - (ox, oy)
            return np.stack([d[:, 0] * c + d[:, 1] * s, d[:, 0] * s - d[:, 1] * c], axis=1)

        ax = self.ax
        ax.clear()
        span_x, span_y = self.w / self.scale, self.h / self.scale
        x0, y0 = -self.centre[0] * span_x, -self.centre[1] * span_y
        ax.set_xlim(x0, x0 + span_x)
        ax.set_ylim(y0 + span_y, y0)  # y to the right of the ego points down, as in highway-env's view
        ax.set_axis_off()
        reach = math.hypot(span_x, span_y)
        segs, widths = [], []
        for shape, width in self._lane_shapes(sumo):
            if np.min(np.hypot(shape[:, 0] - ox, shape[:, 1] - oy)) > reach + 200.0:
                continue
            segs.append(to_view(shape))
            widths.append(width * self.scale * 72.0 / 100.0)  # m -> points
        ax.add_collection(LineCollection(segs, linewidths=widths, colors=[(0.6, 0.6, 0.6)], capstyle="butt"))
        ax.add_collection(LineCollection(segs, linewidths=0.6, colors=["white"], linestyles="dashed"))
        boxes, colors = [], []
        v = sumo._sim.vehicle
        results = v.getContextSubscriptionResults(env.ego) if agent.status.phase == "active" else {}
        for vid, r in results.items():
            if vid == env.ego:
                continue
            px, py = r[tc.VAR_POSITION]
            try:
                width = v.getWidth(vid)
            except Exception:  # noqa: BLE001 - gone since the subscription's step
                continue
            boxes.append(to_view(_box(px, py, yaw_from_sumo_angle(r[tc.VAR_ANGLE]), v.getLength(vid), width, True)))
            colors.append((0.78, 0.78, 0.0))
        params = agent.vehicle
        boxes.append(to_view(_box(ox, oy, yaw, params.length, params.width, False)))
        colors.append((0.9, 0.2, 0.2) if agent.status.end_reason == "collision" else (0.3, 0.8, 0.3))
        ax.add_collection(PolyCollection(boxes, facecolors=colors, edgecolors="black", linewidths=0.5,
                                      zorder=3))
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()
