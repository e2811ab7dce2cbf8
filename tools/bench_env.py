"""Speed of vdm_traffic/Sumo-v0 against highway-env's highway-v0, side by side.

    python tools/bench_env.py [--seconds 600] [--overhead-steps 1500]

1. Simulated seconds per wall second of env steps (resets not counted, reported apart) and the
   vehicles around (SUMO's vehicle count, highway-env's road.vehicles), both envs with their
   default config (DiscreteMetaAction at 1 Hz, Kinematics), the IDLE action; SumoEnv on the shipped
   highway scenario (sumo_scenarios/highway_merge, the agent departs at 60 s: reset runs to it).
2. What an env step adds over the co-simulation's own step: SumoEnv at policy_frequency = SUMO's
   step (one SUMO step per env step) against the same episode stepped without the env (SUMO step,
   the plug-in's driver drives), per action type, default Kinematics features. Run it on an
   otherwise idle machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SCENARIO = str(ROOT / "sumo_scenarios" / "highway_merge" / "scenario.toml")


def bench_sumo_env(seconds: float) -> dict:
    import gymnasium

    import vdm_traffic.env  # noqa: F401

    env = gymnasium.make("vdm_traffic/Sumo-v0", scenario=SCENARIO, config={"duration": 240})
    u = env.unwrapped
    sim_s = wall = resets = 0.0
    counts, n_resets, seed = [], 0, 0
    while sim_s < seconds:
        t0 = time.perf_counter()
        env.reset(seed=seed)
        resets += time.perf_counter() - t0
        n_resets += 1
        seed += 1
        done = False
        while not done and sim_s < seconds:
            t_before = u._sumo.time
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(1)
            wall += time.perf_counter() - t0
            sim_s += u._sumo.time - t_before
            counts.append(u._sumo._sim.vehicle.getIDCount())
            done = terminated or truncated
    env.close()
    return {"sim_s": sim_s, "wall_s": wall, "rate": sim_s / wall, "vehicles": statistics.mean(counts),
            "vehicles_max": max(counts), "reset_s": resets / n_resets}


def bench_highway_env(seconds: float) -> dict:
    import gymnasium
    import highway_env  # noqa: F401

    env = gymnasium.make("highway-v0")
    u = env.unwrapped
    sim_s = wall = 0.0
    counts, seed = [], 0
    while sim_s < seconds:
        env.reset(seed=seed)
        seed += 1
        done = False
        while not done and sim_s < seconds:
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(1)
            wall += time.perf_counter() - t0
            sim_s += 1.0 / u.config["policy_frequency"]
            counts.append(len(u.road.vehicles))
            done = terminated or truncated
    env.close()
    return {"sim_s": sim_s, "wall_s": wall, "rate": sim_s / wall, "vehicles": statistics.mean(counts),
            "sim_hz": u.config["simulation_frequency"]}


def lane_keeping(obs: np.ndarray) -> np.ndarray:
    """A scripted ContinuousAction policy on the default features: light throttle, steer back to the
    lane centre (the ego row's y is 4 m per lane from the leftmost lane's centre, + right)."""
    y = float(obs[0][2]) * 16.0  # m (y range +-4 m x 4 lanes on highway_merge)
    vx, vy = float(obs[0][3]) * 80.0, float(obs[0][4]) * 80.0
    offset = y - 4.0 * round(y / 4.0)  # m right of the nearest lane centre (SUMO's lanes are narrower: a bias)
    heading = np.arctan2(vy, max(vx, 1.0))  # rad to the lane, + right
    return np.array([0.15, np.clip(-0.05 * offset - 1.5 * heading, -1, 1)], dtype=np.float32)


def bench_overhead(steps: int, kind: str, seed: int = 5) -> dict:
    """Mean wall time of an env step (one SUMO step each), of the co-simulation step inside it (SUMO's
    step with the plug-in as its listener), and of the bare co-simulation stepped without the env."""
    import gymnasium

    import vdm_traffic.env  # noqa: F401

    env = gymnasium.make("vdm_traffic/Sumo-v0", scenario=SCENARIO, config={
        "policy_frequency": 10, "duration": 300, "action": {"type": kind}})
    u = env.unwrapped

    def env_run() -> tuple[list[float], float]:
        obs, _ = env.reset(seed=seed)
        sumo = u._sumo
        inner = [0.0]
        step = sumo.step

        def timed_step() -> None:
            t0 = time.perf_counter()
            step()
            inner[0] += time.perf_counter() - t0

        sumo.step = timed_step
        out = []
        for _ in range(steps):
            action = lane_keeping(obs) if kind == "ContinuousAction" else 1
            t0 = time.perf_counter()
            obs, _, terminated, truncated, _ = env.step(action)
            out.append(time.perf_counter() - t0)
            if terminated or truncated:
                break
        del sumo.step
        return out, inner[0] / len(out)

    def bare_run() -> list[float]:
        env.reset(seed=seed)
        sumo, agent = u._sumo, u.agent
        if kind == "DiscreteMetaAction":  # what IDLE asks, once: the same drive as the env's
            u.plugin.command(u.ego, lane_change=0, max_speed=u.action_type.target_speed)
        out = []
        for _ in range(steps):
            t0 = time.perf_counter()
            sumo.step()
            out.append(time.perf_counter() - t0)
            if agent.status.phase != "active":
                break
        return out

    env_runs, bare_runs = [], []
    for _ in range(3):  # alternate, keep each side's best: other load on the machine only adds
        env_runs.append(env_run())
        bare_runs.append(bare_run())
    env.close()
    best = min(env_runs, key=lambda r: statistics.mean(r[0]))
    env_us, inner_us = statistics.mean(best[0]) * 1e6, best[1] * 1e6
    bare_us = min(statistics.mean(t) for t in bare_runs) * 1e6
    return {"steps": len(best[0]), "env_us": env_us, "inner_us": inner_us, "bare_us": bare_us,
            "bare_steps": min(len(t) for t in bare_runs)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=600.0, help="simulated seconds per env")
    ap.add_argument("--overhead-steps", type=int, default=1500, help="env steps per overhead run")
    args = ap.parse_args()
    ours = bench_sumo_env(args.seconds)
    theirs = bench_highway_env(min(args.seconds, 200.0))
    print(f"{'env':<38} {'sim-s / wall-s':>15} {'vehicles (mean)':>16}")
    print(f"{'vdm_traffic/Sumo-v0 (highway_merge)':<38} {ours['rate']:>15.1f} {ours['vehicles']:>16.0f}"
          f"   (max {ours['vehicles_max']}, SUMO step 0.1 s, {ours['sim_s']:.0f} s simulated; "
          f"reset {ours['reset_s'] * 1e3:.0f} ms: 60 s of traffic before the agent departs)")
    print(f"{'highway-env highway-v0':<38} {theirs['rate']:>15.1f} {theirs['vehicles']:>16.0f}"
          f"   ({theirs['sim_hz']} Hz, {theirs['sim_s']:.0f} s simulated)")
    print(f"ratio: {ours['rate'] / theirs['rate']:.1f}x the simulated seconds per wall second, with "
          f"{ours['vehicles'] / theirs['vehicles']:.1f}x the vehicles")
    print()
    print("per env step (1 SUMO step each), us: the env step; the co-simulation step inside it (SUMO + plug-in);")
    print("the env's own part (the difference); the bare co-simulation step of the same episode without the env")
    print(f"{'action type':<22} {'env step':>9} {'co-sim inside':>14} {'env part':>9} {'bare co-sim':>12}")
    for kind in ("DiscreteMetaAction", "ContinuousAction"):
        o = bench_overhead(args.overhead_steps, kind)
        print(f"{kind:<22} {o['env_us']:>9.0f} {o['inner_us']:>14.0f} {o['env_us'] - o['inner_us']:>9.0f} "
              f"{o['bare_us']:>12.0f}   ({o['steps']} env steps, {o['bare_steps']} bare)")


if __name__ == "__main__":
    main()
