"""Tiny SUMO scenarios built at test time with SUMO's own netconvert (no files committed)."""

from __future__ import annotations

import subprocess
import textwrap
from pathlib import Path

from vdm_traffic.sumo.adapter import sumo_binary

NETCONVERT = sumo_binary("netconvert")

EGO_TYPE = '<vType id="ego_type" length="4.70" width="1.85" accel="2.6" decel="6.0" sigma="0" speedDev="0"/>'
CAR_TYPE = '<vType id="car" sigma="0" speedDev="0"/>'


def _netconvert(folder: Path, nodes: str, edges: str, connections: str = "") -> Path:
    """net.net.xml in `folder` from node and edge XML (and optional connections: which lane leads where)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "n.nod.xml").write_text(f"<nodes>\n{textwrap.dedent(nodes)}</nodes>\n")
    (folder / "e.edg.xml").write_text(f"<edges>\n{textwrap.dedent(edges)}</edges>\n")
    args = [NETCONVERT, "-n", str(folder / "n.nod.xml"), "-e", str(folder / "e.edg.xml")]
    if connections:
        (folder / "c.con.xml").write_text(f"<connections>\n{textwrap.dedent(connections)}</connections>\n")
        args += ["-x", str(folder / "c.con.xml")]
    net = folder / "net.net.xml"
    subprocess.run([*args, "-o", str(net), "--no-turnarounds", "true"], check=True, capture_output=True)
    return net


def straight_road(folder: Path, length: float, speed: float, edge: str = "ab") -> Path:
    """One straight single-lane edge `edge` from (0, 0) to (length, 0), limit `speed` m/s."""
    return _netconvert(folder, f"""\
        <node id="a" x="0" y="0"/>
        <node id="b" x="{length}" y="0"/>
        """, f"""\
        <edge id="{edge}" from="a" to="b" numLanes="1" speed="{speed}"/>
        """)


def _scenario(folder: Path, routes: str, duration: float, ego_lines: str = 'id = "ego"') -> Path:
    (folder / "routes.rou.xml").write_text(f"<routes>\n{textwrap.dedent(routes)}</routes>\n")
    toml = folder / "scenario.toml"
    toml.write_text(textwrap.dedent(f"""\
        [sumo]
        net = "net.net.xml"
        routes = ["routes.rou.xml"]
        duration = {duration}
        seed = 1

        [[ego]]
        {ego_lines}
        """))
    return toml


def stop_and_follower(folder: Path) -> Path:
    """A 1.5 km single-lane road; the ego stops at 500 m for 8 s (a SUMO stop), a car follows it."""
    straight_road(folder, 1500, 20)
    return _scenario(folder, f"""\
        {EGO_TYPE}
        {CAR_TYPE}
        <vehicle id="ego" type="ego_type" depart="0" departSpeed="max">
            <route edges="ab"/>
            <stop lane="ab_0" endPos="500" duration="8"/>
        </vehicle>
        <vehicle id="follower" type="car" depart="2" departSpeed="max"><route edges="ab"/></vehicle>
        """, 80.0)


def priority_crossing(folder: Path) -> Path:
    """A priority road (west-east, the ego) crossed by a minor road (south-north, a car that must yield).
    Both reach the junction at about the same time."""
    folder.mkdir(parents=True, exist_ok=True)
    _netconvert(folder, """\
        <node id="w" x="-300" y="0"/>
        <node id="c" x="0" y="0" type="priority"/>
        <node id="e" x="300" y="0"/>
        <node id="s" x="0" y="-300"/>
        <node id="n" x="0" y="300"/>
        """, """\
        <edge id="wc" from="w" to="c" numLanes="1" speed="13.89" priority="3"/>
        <edge id="ce" from="c" to="e" numLanes="1" speed="13.89" priority="3"/>
        <edge id="sc" from="s" to="c" numLanes="1" speed="13.89" priority="1"/>
        <edge id="cn" from="c" to="n" numLanes="1" speed="13.89" priority="1"/>
        """)
    return _scenario(folder, f"""\
        {EGO_TYPE}
        {CAR_TYPE}
        <vehicle id="ego" type="ego_type" depart="0" departSpeed="13.89"><route edges="wc ce"/></vehicle>
        <vehicle id="minor" type="car" depart="0" departSpeed="13.89"><route edges="sc cn"/></vehicle>
        """, 60.0)


def stop_and_go_leader(folder: Path) -> Path:
    """A 1.2 km single-lane road at 16.7 m/s; a leader stops three times for 5 s (SUMO stops) and the
    ego (SUMO's default passenger decel 4.5 m/s^2, no dawdling) follows it 1.5 s behind: stop-and-go."""
    straight_road(folder, 1200, 16.7)
    return _scenario(folder, f"""\
        <vType id="ego_type" length="4.70" width="1.85" accel="2.6" decel="4.5" sigma="0" speedDev="0"/>
        {CAR_TYPE}
        <vehicle id="lead" type="car" depart="0" departSpeed="max">
            <route edges="ab"/>
            <stop lane="ab_0" endPos="250" duration="5"/>
            <stop lane="ab_0" endPos="450" duration="5"/>
            <stop lane="ab_0" endPos="650" duration="5"/>
        </vehicle>
        <vehicle id="ego" type="ego_type" depart="1.5" departSpeed="max"><route edges="ab"/></vehicle>
        """, 90.0)
