"""The Gymnasium environment vdm_traffic/Sumo-v0 (real SUMO; libsumo is one SUMO per process, so
every test that creates an env runs it in its own subprocess)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from cosim_helpers import ROOT
from sumo_nets import EGO_TYPE, _netconvert, _scenario

pytest.importorskip("gymnasium")
pytestmark = pytest.mark.sumo

HIGHWAY = str(ROOT / "sumo_scenarios" / "highway_merge" / "scenario.toml")
PRELUDE = """
import json, sys, warnings
import numpy as np
import gymnasium
import vdm_traffic.env
def make(scenario, **config):
    return gymnasium.make("vdm_traffic/Sumo-v0", scenario=scenario, config=config)
def out(obj):
    print("RESULT " + json.dumps(obj, default=float))
"""


def run(code: str, *args: str, timeout: float = 240) -> dict:
    proc = subprocess.run([sys.executable, "-c", PRELUDE + textwrap.dedent(code), *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    return json.loads(lines[-1][len("RESULT "):])


def straight_road(folder: Path, vehicles: str, length: float = 1500.0, lanes: int = 4, speed: float = 33.0,
                  duration: float = 60.0, ego_depart_pos: float = 100.0, ego_lane: int = 2,
                  ego_speed: float = 25.0, ego_depart: float = 0.0) -> Path:
    """A straight road of `lanes` 4 m lanes (highway-env's width) with `vehicles` (departing no later than
    the ego) and the ego (a route-file vehicle)."""
    folder.mkdir(parents=True, exist_ok=True)
    _netconvert(folder, f"""\
        <node id="a" x="0" y="0"/>
        <node id="b" x="{length}" y="0"/>
        """, f"""\
        <edge id="ab" from="a" to="b" numLanes="{lanes}" speed="{speed}" width="4"/>
        """)
    return _scenario(folder, "\n".join([
        EGO_TYPE,
        '<vType id="car" sigma="0" speedDev="0" maxSpeed="25"/>',
        '<vType id="slow" sigma="0" speedDev="0" maxSpeed="20"/>',
        '<route id="r" edges="ab"/>',
        textwrap.dedent(vehicles),
        f'<vehicle id="ego" type="ego_type" route="r" depart="{ego_depart}" departPos="{ego_depart_pos}" '
        f'departLane="{ego_lane}" departSpeed="{ego_speed}"/>',
    ]) + "\n", duration)


# -- config ------------------------------------------------------------------------------------

@pytest.mark.parametrize("config, key", [
    ({"polcy_frequency": 5}, "polcy_frequency"),
    ({"policy_frequency": 3}, "policy_frequency"),  # 1/3 s is no multiple of SUMO's 0.1 s step
    ({"duration": -1}, "duration"),
    ({"observation": {"type": "Kinematics", "features": ["x", "speed"]}}, "features"),
    ({"observation": {"type": "OccupancyGrid"}}, "observation"),
    ({"observation": {"type": "Kinematics", "vehicles_count": 0}}, "vehicles_count"),
    ({"action": {"type": "ContinuousAction", "lateral": False, "longitudinal": False}}, "action"),
    ({"action": {"type": "DiscreteMetaAction", "target_speeds": [30, 20]}}, "target_speeds"),
    ({"action": {"type": "ContinuousAction", "acceleration_range": [-5, 5]}}, "acceleration_range"),
    ({"reward_speed_range": [30]}, "reward_speed_range"),
    ({"offroad_terminal": "yes"}, "offroad_terminal"),
    ({"vehicles_count": 50}, "vehicles_count"),  # highway-env's traffic key: the scenario has the traffic
])
def test_bad_config_is_one_line_naming_the_key(config, key):
    import gymnasium

    import vdm_traffic.env  # noqa: F401 - registers the env

    with pytest.raises(vdm_traffic.env.ConfigError) as err:  # no SUMO starts: checked at construction
        gymnasium.make("vdm_traffic/Sumo-v0", scenario=HIGHWAY, config=config)
    message = str(err.value)
    assert "\n" not in message and repr(key) in message, message


def test_missing_scenario_is_one_line():
    import gymnasium

    import vdm_traffic.env

    with pytest.raises(vdm_traffic.env.ConfigError, match="scenario") as err:
        gymnasium.make("vdm_traffic/Sumo-v0", scenario="nope/scenario.toml")
    assert "\n" not in str(err.value)


# -- gymnasium's checker, seeding, reproducibility ------------------------------------------------

CHECK = """
from gymnasium.utils.env_checker import check_env
res = {}
for kind in ("ContinuousAction", "DiscreteMetaAction"):
    env = make(sys.argv[1], action={"type": kind}, policy_frequency=5)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    o1, _ = env.reset(seed=7)
    env.action_space.seed(3)
    actions = [env.action_space.sample() for _ in range(15)]
    run1 = [env.step(a) for a in actions]
    o2, _ = env.reset(seed=7)
    run2 = [env.step(a) for a in actions]
    o3, _ = env.reset(seed=8)
    same = all(np.array_equal(a[0], b[0]) and a[1] == b[1] and a[2:4] == b[2:4] for a, b in zip(run1, run2))
    res[kind] = {"reset_same": bool(np.array_equal(o1, o2)), "steps_same": bool(same),
                 "other_seed_differs": not np.array_equal(o1, o3), "shape": list(o1.shape),
                 "space": str(env.action_space), "warnings": [str(w.message) for w in caught]}
    env.close()
out(res)
"""


def test_check_env_seeded_resets_and_fixed_actions_reproduce():
    res = run(CHECK, HIGHWAY)
    for kind, r in res.items():
        assert r["reset_same"] and r["steps_same"] and r["other_seed_differs"], (kind, r)
        assert r["shape"] == [5, 5]
        # gymnasium warns only about highway-env's own unbounded observation space
        assert all("infinity" in w for w in r["warnings"]), r["warnings"]
    assert res["ContinuousAction"]["space"].startswith("Box(-1.0, 1.0, (2,)")
    assert res["DiscreteMetaAction"]["space"] == "Discrete(5)"


# -- the observation against highway-env's own ---------------------------------------------------

# around the ego (SUMO lane 2 = highway-env lane 1 of 4), front bumpers at 0.3 s (the ego's first
# observation), 25 m/s: a: left lane +30 m; b: own lane +70 m at 20 m/s; c: right lane 5 m behind;
# d: rightmost +120 m; e: own lane 60 m behind (left out: more than two ego lengths behind). SUMO
# inserts one vehicle per lane and step: b departs at 0 s (moves 4 m by 0.3 s), e at 0.1 s (2.5 m).
LAYOUT = """
<vehicle id="b" type="slow" route="r" depart="0" departPos="166" departLane="2" departSpeed="20"/>
<vehicle id="e" type="car" route="r" depart="0.1" departPos="37.5" departLane="2" departSpeed="25"/>
<vehicle id="a" type="car" route="r" depart="0.2" departPos="130" departLane="3" departSpeed="25"/>
<vehicle id="c" type="car" route="r" depart="0.2" departPos="95" departLane="1" departSpeed="25"/>
<vehicle id="d" type="car" route="r" depart="0.2" departPos="220" departLane="0" departSpeed="25"/>
"""
COMPARE = """
import highway_env  # noqa: F401 - registers highway-v0
from highway_env.vehicle.kinematics import Vehicle
features = ["presence", "x", "y", "vx", "vy", "heading", "cos_h", "sin_h"]
env = make(sys.argv[1], observation={"type": "Kinematics", "features": features})
ours, info = env.reset(seed=1)
ego = env.unwrapped.agent
cog_to_front = ego.mp.cog_to_front
env.close()
# highway-env: the same layout, positions of vehicle centres relative to the ego's CoG
he = gymnasium.make("highway-v0", config={"observation": {"type": "Kinematics", "features": features}})
he.reset(seed=0)
u = he.unwrapped
road = u.road
me = u.vehicle
me.position, me.heading, me.speed = np.array([0.0, 4.0]), 0.0, 25.0
def at(front, lane_from_left, speed, length=5.0):
    return Vehicle(road, [front - length / 2 - (100.0 - cog_to_front), 4.0 * lane_from_left], 0.0, speed)
road.vehicles = [me, at(130, 0, 25), at(170, 1, 20), at(95, 2, 25), at(220, 3, 25), at(40, 1, 25)]
theirs = u.observation_type.observe()
he.close()
out({"ours": ours.tolist(), "theirs": theirs.tolist()})
"""


def test_kinematics_layout_matches_highway_env(tmp_path):
    pytest.importorskip("highway_env")
    res = run(COMPARE, str(straight_road(tmp_path / "net", LAYOUT, ego_depart=0.2)))
    ours, theirs = res["ours"], res["theirs"]
    # ego: lane 1 of 4 (y 4 m of +-16), 25 m/s; then c (5 m behind, right), a (left), b (ahead), d (rightmost)
    assert ours[0][:5] == pytest.approx([1.0, 0.0, 0.25, 25 / 80, 0.0], abs=1e-3)
    for row_ours, row_theirs in zip(ours, theirs):
        assert row_ours == pytest.approx(row_theirs, abs=5e-3), (ours, theirs)


# -- episode ends ------------------------------------------------------------------------------------

EPISODE = """
kind = sys.argv[2]
config = json.loads(sys.argv[3])
env = make(sys.argv[1], **config)
obs, info = env.reset(seed=1)
action = json.loads(sys.argv[4])
steps = []
for i in range(int(sys.argv[5])):
    if kind == "remove" and i == 3:
        import libsumo
        libsumo.vehicle.remove("ego")
    obs, reward, terminated, truncated, info = env.step(np.array(action) if isinstance(action, list) else action)
    steps.append({"terminated": terminated, "truncated": truncated, "reward": reward, "time": info["time"],
                  "end_reason": info["end_reason"], "crashed": info["crashed"], "speed": info["speed"],
                  "rewards": info["rewards"], "y": float(obs[0][2]), "obs_finite": bool(np.all(np.isfinite(obs))),
                  "wanted": info["sumo_wanted_speed"], "ax": info["forces"]["ax"]})
    if terminated or truncated:
        break
try:
    env.step(action)
    stepped_after_end = True
except RuntimeError:
    stepped_after_end = False
env.close()
out({"steps": steps, "stepped_after_end": stepped_after_end})
"""


def episode(scenario: Path, kind: str, config: dict, action, max_steps: int = 200) -> dict:
    return run(EPISODE, str(scenario), kind, json.dumps(config), json.dumps(action), str(max_steps))


def test_collision_terminates(tmp_path):
    # a car stands 120 m ahead in the ego's lane (a long stop); full throttle into it
    scn = straight_road(tmp_path / "net", """\
        <vehicle id="wall" type="car" route="r" depart="0" departPos="220" departLane="2" departSpeed="0">
            <stop lane="ab_2" endPos="222" duration="1000"/>
        </vehicle>
        """)
    res = episode(scn, "collision", {"action": {"type": "ContinuousAction"}, "policy_frequency": 10}, [1.0, 0.0])
    last = res["steps"][-1]
    assert last["terminated"] and not last["truncated"] and last["crashed"] and last["end_reason"] == "collision"
    rw = last["rewards"]
    assert rw["collision_reward"] == 1.0  # highway-v0's weights, normalised over [-1, 0.4 + 0.1]
    assert last["reward"] == pytest.approx((-1 + 0.4 * rw["high_speed_reward"] + 0.1 * rw["right_lane_reward"] + 1) / 1.5)
    assert 3.0 < last["time"] < 8.0 and last["obs_finite"]
    assert not any(s["terminated"] for s in res["steps"][:-1])
    assert not res["stepped_after_end"]


def test_removal_terminates(tmp_path):
    res = episode(straight_road(tmp_path / "net", ""), "remove", {"policy_frequency": 5}, 1)
    last = res["steps"][-1]
    assert len(res["steps"]) == 4 and last["terminated"] and not last["truncated"]
    assert last["end_reason"] == "removed" and not last["crashed"]


def test_arrival_truncates(tmp_path):
    res = episode(straight_road(tmp_path / "net", "", length=300.0), "arrive", {"duration": 100}, 1)
    last = res["steps"][-1]
    assert last["truncated"] and not last["terminated"] and last["end_reason"] == "arrived"
    assert 6.0 < last["time"] < 10.0  # ~200 m at ~25 m/s


def test_duration_truncates_at_policy_steps(tmp_path):
    res = episode(straight_road(tmp_path / "net", ""), "duration", {"duration": 3, "policy_frequency": 2}, 1)
    assert [s["time"] for s in res["steps"]] == pytest.approx([0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
    assert [s["truncated"] for s in res["steps"]] == [False] * 5 + [True]
    assert not any(s["terminated"] for s in res["steps"]) and res["steps"][-1]["end_reason"] is None
    # info carries SUMO's wanted speed and the model's forces
    assert all(s["wanted"] > 20 for s in res["steps"]) and all(abs(s["ax"]) < 3 for s in res["steps"])


def test_offroad_terminal(tmp_path):
    cfg = {"action": {"type": "ContinuousAction"}, "policy_frequency": 10, "offroad_terminal": True}
    scn = straight_road(tmp_path / "net", "", lanes=2, ego_lane=0)
    res = episode(scn, "offroad", cfg, [0.0, 0.3])  # steer right from the right lane: off the road
    last = res["steps"][-1]
    assert last["terminated"] and last["rewards"]["on_road_reward"] == 0.0 and last["reward"] == 0.0
    assert last["end_reason"] is None and last["time"] < 10.0
    ys = [s["y"] for s in res["steps"]]
    assert ys[-1] > ys[0]  # positive lateral action moves the ego to the right (highway-env's y)


# -- the action types as highway-env documents them --------------------------------------------------

META = """
env = make(sys.argv[1], duration=60, policy_frequency=1)
obs, info = env.reset(seed=1)
lanes, speeds, targets = [], [], []
u = env.unwrapped
plan = [1, 4, 1, 1, 1, 1, 0, 1, 1, 1, 1, 2, 1, 1, 1, 1, 3, 3, 1, 1, 1, 1, 3, 1, 1, 1, 1, 1, 1,
        2, 1, 1, 1, 2, 1, 1, 1, 1, 2, 1, 1, 1]
for a in plan:
    obs, r, te, tr, info = env.step(a)
    lanes.append(round(float(obs[0][2]) * 16 / 4))  # ego row y: 4 m per lane, +-16 m normalised
    speeds.append(info["speed"])
    targets.append(u.action_type.target_speed)
env.close()
out({"lanes": lanes, "speeds": speeds, "targets": targets})
"""


def test_discrete_meta_actions(tmp_path):
    # the ego starts in lane 1 of 4 (from the left) at 25 m/s: speed index 1 of [20, 25, 30]
    res = run(META, str(straight_road(tmp_path / "net", "", length=3000.0, duration=120.0, ego_lane=2)))
    lanes, speeds, targets = res["lanes"], res["speeds"], res["targets"]
    assert targets[0] == 25.0 and targets[1] == 20.0  # IDLE keeps it, SLOWER: one index down
    assert speeds[5] == pytest.approx(20.0, abs=0.7)
    assert lanes[5] == 1 and lanes[10] == 0  # LANE_LEFT at step 6: lane 0
    assert lanes[16] == 1  # LANE_RIGHT at step 11 (started once 3 s passed since the last change)
    # FASTER: the present speed's index + 1 (highway-env's MDPVehicle): 20 -> 25, at ~21 m/s again 25
    assert targets[16] == 25.0 and targets[17] == 25.0
    assert speeds[21] == pytest.approx(25.0, abs=0.7) and targets[22] == 30.0
    assert speeds[28] == pytest.approx(30.0, abs=1.0)
    # two more LANE_RIGHTs: lane 2, then 3 (each change takes ~3-4 s at 30 m/s: the driver keeps its lateral
    # acceleration <= 1.5 m/s^2), and a third asks for a lane that is not there: still 3
    assert 2 in lanes[30:37] and lanes[-1] == 3 and max(lanes) == 3


CONTINUOUS = """
env = make(sys.argv[1], action={"type": "ContinuousAction"}, policy_frequency=10, duration=20)
res = {}
for name, action in (("throttle", [1.0, 0.0]), ("brake", [-1.0, 0.0]), ("right", [0.3, 0.05]), ("left", [0.3, -0.05])):
    obs0, info0 = env.reset(seed=1)
    for _ in range(10):
        obs, r, te, tr, info = env.step(np.array(action, dtype=np.float32))
    res[name] = {"dv": info["speed"] - info0["speed"], "dy": float(obs[0][2] - obs0[0][2])}
env.close()
lon = make(sys.argv[1], action={"type": "ContinuousAction", "lateral": False}, policy_frequency=10)
res["lon_space"] = str(lon.action_space)
obs0, _ = lon.reset(seed=1)
for _ in range(30):
    obs, r, te, tr, info = lon.step(np.array([0.5], dtype=np.float32))
res["lon_only"] = {"dy": float(obs[0][2] - obs0[0][2]), "speed": info["speed"]}
lon.close()
out(res)
"""


def test_continuous_actions(tmp_path):
    res = run(CONTINUOUS, str(straight_road(tmp_path / "net", "", length=3000.0)))
    assert res["throttle"]["dv"] > 0.5 and res["brake"]["dv"] < -5.0
    assert res["right"]["dy"] > 0.0 > res["left"]["dy"]  # + steers right, toward +y (highway-env)
    assert res["lon_space"].startswith("Box(-1.0, 1.0, (1,)")
    assert abs(res["lon_only"]["dy"]) < 0.01  # lateral = False: the driver keeps the lane


# -- vector envs, rendering -------------------------------------------------------------------------

VECTOR = """
from gymnasium.vector import AsyncVectorEnv
def factory(i):
    def make_one():
        return gymnasium.make("vdm_traffic.env:vdm_traffic/Sumo-v0", scenario=sys.argv[1],
                              config={"policy_frequency": 5})
    return make_one
if __name__ == "__main__":
    envs = AsyncVectorEnv([factory(0), factory(1)], context="spawn")
    obs, info = envs.reset(seed=[3, 3])
    same_seed_same_obs = bool(np.array_equal(obs[0], obs[1]))
    obs, info = envs.reset(seed=[3, 4])
    rewards = []
    for _ in range(4):
        obs, r, te, tr, info = envs.step(np.array([1, 3]))
        rewards.append(r.tolist())
    envs.close()
    out({"shape": list(obs.shape), "same": same_seed_same_obs, "rewards": rewards})
"""


def test_async_vector_env_spawn(tmp_path):
    script = tmp_path / "vector.py"
    script.write_text(PRELUDE + textwrap.dedent(VECTOR))
    proc = subprocess.run([sys.executable, str(script), HIGHWAY], capture_output=True, text=True, timeout=240,
                          cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads([ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1][7:])
    assert res["shape"] == [2, 5, 5] and res["same"] and len(res["rewards"]) == 4


RENDER = """
env = gymnasium.make("vdm_traffic/Sumo-v0", scenario=sys.argv[1], render_mode="rgb_array",
                     config={"screen_width": 300, "screen_height": 100})
env.reset(seed=1)
env.step(1)
img = env.render()
env.close()
ego = (img[:, :, 1] > 180) & (img[:, :, 0] < 120)
traffic = (img[:, :, 0] > 180) & (img[:, :, 1] > 180) & (img[:, :, 2] < 60)
out({"shape": list(img.shape), "dtype": str(img.dtype), "ego": int(ego.sum()), "traffic": int(traffic.sum())})
"""


def test_render_rgb_array():
    res = run(RENDER, HIGHWAY)
    assert res["shape"] == [100, 300, 3] and res["dtype"] == "uint8"
    assert res["ego"] > 50 and res["traffic"] > 50


# -- docs/env.md -------------------------------------------------------------------------------------

DOC_EXAMPLES = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "env.md").read_text(), re.S)


@pytest.mark.parametrize("index", range(len(DOC_EXAMPLES)))
def test_docs_env_example_runs(tmp_path, index):
    code = DOC_EXAMPLES[index]
    if "stable_baselines3" in code:
        pytest.importorskip("stable_baselines3")
    (tmp_path / "sumo_scenarios").symlink_to(ROOT / "sumo_scenarios")  # the examples' relative paths
    script = tmp_path / "example.py"  # a file: AsyncVectorEnv's spawned workers import the main module
    script.write_text(code)
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, cwd=tmp_path, timeout=300,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip(), "an example prints what it shows"
