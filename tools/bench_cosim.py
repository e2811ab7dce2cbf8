"""Benchmark of the co-simulation on the shipped highway scenario (>= 150 vehicles, dt 0.1 s, recording on).

Prints, measured in this one invocation (shared, noisy machines: read the ratios):
- wall time of a run with one dynamic ego / the same run in kinematic mode (target <= 1.10);
- the per-ego cost per SUMO step with 1 and with 20 dynamic egos (inserted on the mainline).
Each run is its own process (libsumo is one SUMO per process).
Usage: python tools/bench_cosim.py [--duration 200] [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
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
t0 = time.perf_counter()
res = Simulation(scn, Path(sys.argv[4])).run()
wall = time.perf_counter() - t0
ego_steps = sum(e["rows"] or 0 for e in res.summary["egos"].values())
print(json.dumps({"wall": wall, "steps": res.summary["steps"], "ego_steps": ego_steps,
                  "reasons": sorted({e["end_reason"] for e in res.summary["egos"].values()})}))
"""


def run(scenario: Path, duration: float, mode: str) -> dict:
    with tempfile.TemporaryDirectory() as out:
        proc = subprocess.run([sys.executable, "-c", RUN, str(scenario), str(duration), mode, out],
                              capture_output=True, text=True, check=True)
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
    args = ap.parse_args()

    best: dict[str, float] = {}
    steps: dict[str, int] = {}
    for _ in range(args.repeat):  # interleaved, best of n: the machine is shared
        for mode in ("kinematic", "dynamic"):
            r = run(SCENARIO, args.duration, mode)
            best[mode], steps[mode] = min(best.get(mode, float("inf")), r["wall"]), r["steps"]
    print(f"highway_merge, {args.duration:.0f} s simulated, one ego: kinematic {best['kinematic']:.2f} s "
          f"({steps['kinematic']} steps), dynamic {best['dynamic']:.2f} s ({steps['dynamic']} steps), "
          f"ratio dynamic/kinematic = {best['dynamic'] / best['kinematic']:.3f}")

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


if __name__ == "__main__":
    main()
