"""Benchmark of the co-simulation on the shipped highway scenario (>= 150 vehicles, dt 0.1 s, recording on).

Prints, measured in this one invocation (shared, noisy machines: read the ratios):
- wall time of a run with one dynamic ego / the same run in kinematic mode (target <= 1.10): the best
  of n runs per mode, and the median of the n interleaved pairs' ratios; the same again with the run's
  one-off import of pandas (pyarrow's first array from a Python list imports it, ~0.17 s, ~30 % of the
  kinematic run) done before the timed part, which leaves the per-step cost;
- the per-ego cost per SUMO step with 1 and with 20 dynamic egos (inserted on the mainline);
- where one dynamic ego's step goes (read, plan, drive + integrate, move, publish, record);
- the plug-in in a user's own loop through libsumo and through the socket traci client: the
  cost per ego-step it adds to that loop.
Each run is its own process (libsumo is one SUMO per process).
Usage: python tools/bench_cosim.py [--duration 200] [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "sumo_scenarios" / "highway_merge" / "scenario.toml"

RUN = r"""
import json, sys, time
from pathlib import Path
from vdm_traffic.scenario import load_scenario
from vdm_traffic.simulation import Simulation
scn = load_scenario(sys.argv[1], duration=float(sys.argv[2]), mode=sys.argv[3])
if sys.argv[5:] == ["warm"]:
    import pyarrow
    pyarrow.array([0.0])  # its first array from a list imports pandas: here, not in the timed part
t0, c0 = time.perf_counter(), time.process_time()
res = Simulation(scn, Path(sys.argv[4])).run()
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
ego_steps = sum(e["rows"] or 0 for e in res.summary["egos"].values())
print(json.dumps({"wall": wall, "cpu": cpu, "steps": res.summary["steps"], "ego_steps": ego_steps,
                  "reasons": sorted({e["end_reason"] for e in res.summary["egos"].values()})}))
"""


BREAKDOWN = r"""
import json, sys, time
from pathlib import Path
import vdm_traffic.agents as A
import vdm_traffic.plugin as P
from vdm_traffic.sumo.adapter import Sumo
spent = {}
def timed(owner, name, label):
    f = getattr(owner, name)
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return f(*args, **kwargs)
        finally:
            spent[label] = spent.get(label, 0.0) + time.perf_counter() - t0
    setattr(owner, name, wrapper)
for owner, name, label in ((Sumo, "read", "read SUMO"), (A, "plan", "plan"), (Sumo, "move", "moveToXY"),
                           (Sumo, "publish_speed", "setPreviousSpeed"), (A.DynamicEgo, "row", "record row"),
                           (A.DynamicEgo, "act", "drive + integrate + move"), (P.DynamicVehicles, "step", "listener")):
    timed(owner, name, label)
from vdm_traffic.scenario import load_scenario
from vdm_traffic.simulation import Simulation
res = Simulation(load_scenario(sys.argv[1], duration=float(sys.argv[2])), Path(sys.argv[3])).run()
spent["drive + integrate"] = spent.pop("drive + integrate + move") - spent["moveToXY"]
print(json.dumps({"spent": spent, "ego_steps": res.summary["egos"]["ego"]["rows"]}))
"""

USER_LOOP = r"""
import json, sys, time
api, cfg, with_plugin, until = sys.argv[1], sys.argv[2], sys.argv[3] == "1", float(sys.argv[4])
import vdm_traffic
from vdm_traffic.sumo.adapter import sumo_binary
if api == "libsumo":
    import libsumo as traci
else:
    import traci
traci.start([sumo_binary("sumo"), "-c", cfg, "--collision.action", "warn", "--no-warnings", "true"])
if with_plugin:
    plugin = vdm_traffic.DynamicVehicles(traci, {"ego": "midsize-sedan"})
    traci.addStepListener(plugin)
t0 = time.perf_counter()
steps = 0
while traci.simulation.getTime() < until:
    traci.simulationStep()
    steps += 1
wall = time.perf_counter() - t0
rows = len(plugin.recorder.rows) if with_plugin else 0
if with_plugin:
    plugin.finish()
traci.close()
print(json.dumps({"wall": wall, "steps": steps, "ego_steps": rows}))
"""


def _python(code: str, *args: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def breakdown(duration: float, repeat: int) -> None:
    best: dict[str, float] = {}
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as out:
            r = _python(BREAKDOWN, str(SCENARIO), str(duration), out)
        n = r["ego_steps"]
        for k, v in r["spent"].items():
            best[k] = min(best.get(k, float("inf")), v / n * 1e6)
    parts = ("read SUMO", "record row", "plan", "drive + integrate", "moveToXY", "setPreviousSpeed")
    other = best["listener"] - sum(best[k] for k in parts)
    print("one dynamic ego, us per ego-step (best of %d): " % repeat
          + ", ".join(f"{k} {best[k]:.1f}" for k in parts) + f", loop and events {other:.1f}; "
          f"listener total {best['listener']:.1f}")


def user_loop(until: float, repeat: int) -> None:
    cfg = str(SCENARIO.parent / "highway_merge.sumocfg")
    for api in ("libsumo", "traci"):
        walls: dict[bool, float] = {}
        for _ in range(repeat):
            for with_plugin in (False, True):
                r = _python(USER_LOOP, api, cfg, "1" if with_plugin else "0", str(until))
                walls[with_plugin] = min(walls.get(with_plugin, float("inf")), r["wall"])
                if with_plugin:
                    ego_steps = r["ego_steps"]
        extra = (walls[True] - walls[False]) / max(ego_steps, 1) * 1e6
        print(f"user loop through {api}: {until:.0f} s simulated, without the plug-in {walls[False]:.2f} s, with it "
              f"{walls[True]:.2f} s ({ego_steps} ego-steps): {extra:.0f} us per ego-step")


def ratio(duration: float, repeat: int, warm: bool) -> None:
    """The dynamic/kinematic wall-time ratio of the highway run with one ego (see the module doc)."""
    walls: dict[str, list[float]] = {"kinematic": [], "dynamic": []}
    cpu: dict[str, list[float]] = {"kinematic": [], "dynamic": []}
    steps: dict[str, int] = {}
    for _ in range(repeat):  # interleaved: the machine is shared
        for mode in ("kinematic", "dynamic"):
            r = run(SCENARIO, duration, mode, warm)
            walls[mode].append(r["wall"])
            cpu[mode].append(r["cpu"])
            steps[mode] = r["steps"]
    pairs = sorted(d / k for d, k in zip(walls["dynamic"], walls["kinematic"]))
    best = {mode: min(w) for mode, w in walls.items()}
    what = "pandas imported before the timed part" if warm else "one ego"
    print(f"highway_merge, {duration:.0f} s simulated, {what}: kinematic {best['kinematic']:.2f} s "
          f"({steps['kinematic']} steps), dynamic {best['dynamic']:.2f} s ({steps['dynamic']} steps), "
          f"ratio dynamic/kinematic = {best['dynamic'] / best['kinematic']:.3f} (wall, best of {repeat}), "
          f"{min(cpu['dynamic']) / min(cpu['kinematic']):.3f} (CPU time), median of the {repeat} pairs "
          f"{statistics.median(pairs):.3f} (range {pairs[0]:.3f}-{pairs[-1]:.3f})")


def run(scenario: Path, duration: float, mode: str, warm: bool = False) -> dict:
    with tempfile.TemporaryDirectory() as out:
        proc = subprocess.run([sys.executable, "-c", RUN, str(scenario), str(duration), mode, out,
                               *(("warm",) if warm else ())], capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def many_egos(tmp: Path, n: int) -> Path:
    """The highway scenario with n inserted egos on the mainline, departing 2 s apart from t = 40 s."""
    lines = [f'[sumo]\nconfig = "{SCENARIO.parent / "highway_merge.sumocfg"}"\nduration = 300.0\n']
    for i in range(n):
        lines.append(f'[[ego]]\nid = "bench{i}"\nroute = ["hw_in", "hw_merge", "hw_out"]\ndepart = {40.0 + 2.0 * i}\n'
                     f'depart_lane = "random"\n')
    path = tmp / f"highway_{n}.toml"
    path.write_text("\n".join(lines))
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=200.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=5, help="runs per mode; the best is kept (3 gives noisier minima)")
    ap.add_argument("--only", choices=["ratio", "egos", "breakdown", "traci"], help="one part only")
    args = ap.parse_args()
    if args.only == "breakdown":
        return breakdown(args.duration, args.repeat)
    if args.only == "traci":
        return user_loop(args.duration, args.repeat)

    for warm in (False, True):
        ratio(args.duration, args.repeat, warm)
    if args.only == "ratio":
        return
    with tempfile.TemporaryDirectory() as tmp:
        per_ego = {}
        for n in (1, 20):
            scn = many_egos(Path(tmp), n)
            walls, last = {}, {}
            for mode in ("kinematic", "dynamic"):
                results = [run(scn, args.duration, mode) for _ in range(args.repeat)]
                walls[mode], last[mode] = min(r["wall"] for r in results), results[-1]
            # a run ends when its egos arrive, and the dynamic egos' trips differ from SUMO's (lane
            # changes take time): compare at equal step counts, the kinematic wall scaled to the dynamic run
            kin, dyn = last["kinematic"], last["dynamic"]
            kinematic_equal = walls["kinematic"] * dyn["steps"] / kin["steps"]
            per_ego[n] = (walls["dynamic"] - kinematic_equal) / max(dyn["ego_steps"], 1) * 1e6
            print(f"{n:2d} dynamic egos: kinematic {walls['kinematic']:.2f} s ({kin['steps']} steps), dynamic "
                  f"{walls['dynamic']:.2f} s ({dyn['steps']} steps, {dyn['ego_steps']} ego-steps), extra cost "
                  f"{per_ego[n]:.0f} us per ego per step ({dyn['reasons']})")
    if args.only == "egos":
        return
    breakdown(args.duration, args.repeat)
    user_loop(args.duration, args.repeat)


if __name__ == "__main__":
    main()
