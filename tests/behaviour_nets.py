"""Small SUMO scenarios for the driver's behaviours (tests/test_driver_behaviours.py), built at test
time with netconvert (no files committed), and a probe that runs one in a subprocess (libsumo is one
SUMO per process) recording, per step, the driver's lane-change state next to SUMO's view of it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from cosim_helpers import ROOT
from geometry_nets import _single_edge, arc_points
from sumo_nets import _netconvert, _scenario, straight_road

LANE_WIDTH = 3.2  # m, netconvert's default
EGO_VTYPE = ('<vType id="ego_type" length="4.70" width="1.85" accel="2.6" decel="6.0" sigma="{sigma}" '
             'speedDev="0"/>')


def lane_drop(folder: Path, length: float, speed: float) -> Path:
    """Edge `a` of two lanes, `length` m, then edge `b` of one lane (400 m): only the left lane a_1
    leads on (a_0 ends at the junction; a vehicle routed a b must change left)."""
    return _netconvert(folder, f"""\
        <node id="n0" x="0" y="0"/>
        <node id="n1" x="{length:.1f}" y="0" type="priority"/>
        <node id="n2" x="{length + 400.0:.1f}" y="0"/>
        """, f"""\
        <edge id="a" from="n0" to="n1" numLanes="2" speed="{speed}"/>
        <edge id="b" from="n1" to="n2" numLanes="1" speed="{speed}"/>
        """, """\
        <connection from="a" to="b" fromLane="1" toLane="0"/>
        """)


# argv: scenario, out dir, duration, watched vehicle ids (comma separated). Prints one JSON line:
# {"steps": [[t, ego lane, lane_pos, vx, blocked, wish, lane change (0/1), the lane the reference
#   follows at the ego (the change's target), the change's initial offset], ...],
#  "others": {id: [[t, lane, lane_pos, x, y], ...]}}
PROBE = """
import json, sys
from pathlib import Path
from vdm_traffic.scenario import load_scenario
from vdm_traffic.simulation import Simulation
from vdm_traffic.sumo.adapter import StepListener
scenario, out, duration, watch = sys.argv[1], Path(sys.argv[2]), float(sys.argv[3]), sys.argv[4].split(",")
sim = Simulation(load_scenario(scenario, duration=duration), out)
sim.start()
steps, others = [], {}
class Probe(StepListener):  # after the plug-in's: the plan for the coming step is made
    def step(self, t=0):
        now = sim.sumo.time
        ego = sim.plugin.agents["ego"]
        r = ego.reading
        if ego.status.phase == "active" and r is not None and ego.path is not None:
            lc, m = ego.memory.lane_change, ego.memory
            steps.append([now, r.lane, r.lane_pos, ego.state.vx, r.blocked, r.lane_change_wish, int(lc is not None),
                          ego.path.lane_at(m.s), lc.initial_offset if lc is not None else 0.0])
        for vid in watch:
            if vid and vid in sim.sumo.vehicle_ids():
                o = sim.sumo.read(vid)
                others.setdefault(vid, []).append([now, o.lane, o.lane_pos, o.x_front, o.y_front])
        return True
sim.sumo.add_listener(Probe())
sim.run()
print(json.dumps({"steps": steps, "others": others}))
"""


def probe(scenario: Path, out: Path, duration: float, watch: tuple[str, ...] = ()) -> dict:
    """Run `scenario` for `duration` s in a subprocess with the probe (see PROBE); outputs in `out`."""
    proc = subprocess.run([sys.executable, "-c", PROBE, str(scenario), str(out), repr(duration), ",".join(watch)],
                          capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _lane_length(net: Path, lane: str) -> float:
    import sumolib  # noqa: PLC0415 - only the builders that need a lane's length read the net
    return float(sumolib.net.readNet(str(net)).getLane(lane).getLength())


EGO = 'id = "ego"\npreset = "midsize-sedan"'
FAST_TYPE = '<vType id="fast_type" length="5.0" sigma="0" speedDev="0" speedFactor="2" maxSpeed="30"/>'
FAST_LENGTH = 5.0  # m


def blocked_change(folder: Path, fast_pos: float) -> Path:
    """The ego (15 m/s, the limit) on the right lane of `a` (500 m) 300 m before its end, routed on
    to `b`: SUMO wants a strategic change left at once. A car at 28-30 m/s on the left lane, `fast_pos` m
    along `a` (the ego's front is at 200 m), closes in: SUMO reports the change blocked (its secure
    gap, ~110 m) a moment after the change began, until the car has passed."""
    lane_drop(folder, 500.0, 15.0)
    return _scenario(folder, f"""\
        {EGO_VTYPE.format(sigma=0)}
        {FAST_TYPE}
        <vehicle id="ego" type="ego_type" depart="0" departLane="0" departPos="200" departSpeed="15">
            <route edges="a b"/></vehicle>
        <vehicle id="fast" type="fast_type" depart="0" departLane="1" departPos="{fast_pos:.1f}" departSpeed="28">
            <route edges="a b"/></vehicle>
        """, 30.0, EGO)


def lane_end_wait(folder: Path, stop: float = 12.0) -> tuple[Path, float]:
    """The ego on the right lane of `a` (120 m, which ends), a 60 m long vehicle standing on the left
    lane at its end for `stop` s: the ego cannot change, SUMO stops it at the end of its lane, and
    once the long vehicle has left it wants the change at standstill. Returns (scenario, a_0's length)."""
    net = lane_drop(folder, 120.0, 13.89)
    end = _lane_length(net, "a_0")
    toml = _scenario(folder, f"""\
        {EGO_VTYPE.format(sigma=0)}
        <vType id="long" length="60" sigma="0" speedDev="0"/>
        <vehicle id="ego" type="ego_type" depart="0" departLane="0" departPos="20" departSpeed="10">
            <route edges="a b"/></vehicle>
        <vehicle id="long" type="long" depart="0" departLane="1" departPos="{end - 1.0:.2f}" departSpeed="0">
            <route edges="a b"/><stop lane="a_1" endPos="{end - 1.0:.2f}" duration="{stop}"/></vehicle>
        """, 60.0, EGO)
    return toml, end


def corner(folder: Path, lead: float, speed: float, radius: float = 20.0) -> Path:
    """A 90 degree left corner of `radius` `lead` m after the start of a one-lane road whose limit is
    `speed` (the straight after it is `lead` m long too); the ego is inserted at its start at that
    speed (departSpeed max)."""
    return _single_edge(folder, arc_points(radius, 90.0, 2.0, lead=lead), speed, 10.0 + lead / 4.0)


def free_road(folder: Path, sigma: float, speed: float = 20.0) -> Path:
    """A straight one-lane road of 800 m, limit `speed`; the ego (accel 2.6, Krauss `sigma`) departs at standstill."""
    straight_road(folder, 800, speed, edge="r")
    return _scenario(folder, f"""\
        {EGO_VTYPE.format(sigma=sigma)}
        <vehicle id="ego" type="ego_type" depart="0" departSpeed="0"><route edges="r"/></vehicle>
        """, 25.0, EGO)
