"""Batch-run benchmark: the same matrix with 1 and 2 workers, in one invocation.

    python tools/bench_batch.py [--scenarios urban_grid highway_merge] [--duration S] [--keep DIR]

Prints the wall time of each batch, the 2-vs-1 worker speedup (target >= 1.85 on 2 cores) and
the per-run overhead after the first run of a worker (target <= 50 ms): the time the parent
sees from sending a run to receiving its result, minus Simulation.run() inside the worker
(split into the worker's own part -- load_scenario with the patch, metrics, status.json -- and
the parent's -- pipe, renaming the run directory).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vdm_traffic.batch import run_batch  # noqa: E402


def _matrix(folder: Path, scenarios: list[str], duration: float | None) -> Path:
    paths = ", ".join(f'"{ROOT / "sumo_scenarios" / s / "scenario.toml"}"' for s in scenarios)
    text = (f"scenarios = [{paths}]\nvehicles = [\"midsize-sedan\", \"compact-hatchback\"]\nseeds = [1, 2]\n"
            f"modes = [\"dynamic\", \"kinematic\"]\n")
    if duration is not None:
        text += f"duration = {duration}\n"
    f = folder / "matrix.toml"
    f.write_text(text)
    return f


def _import_time() -> float:
    code = "import time; t = time.perf_counter(); import vdm_traffic.simulation; print(time.perf_counter() - t)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    return float(out.stdout.strip().splitlines()[-1])


_SPIN = "x = 0\nfor i in range(15_000_000): x += i"


def _machine_scaling() -> float:
    """What 2 processes get on this machine now: a pure-Python loop alone vs two at once (the
    ceiling for any 2-worker speedup here; shared or oversubscribed vCPUs give less than 2)."""
    def wall(n: int) -> float:
        t = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", _SPIN]) for _ in range(n)]
        for p in procs:
            p.wait()
        return time.perf_counter() - t

    return 2 * wall(1) / wall(2)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=["urban_grid", "highway_merge"])
    ap.add_argument("--duration", type=float, default=None, help="simulated time per run (default: the scenario's)")
    ap.add_argument("--repeat", type=int, default=2, help="rounds of (1 worker, 2 workers); the best time counts")
    ap.add_argument("--keep", type=Path, default=None, help="write the batches here instead of a temp dir")
    args = ap.parse_args()

    tmp_ctx = tempfile.TemporaryDirectory(prefix="bench-batch-") if args.keep is None else None
    folder = Path(tmp_ctx.name) if tmp_ctx else args.keep
    folder.mkdir(parents=True, exist_ok=True)
    matrix = _matrix(folder, args.scenarios, args.duration)
    print(f"cores: {os.cpu_count()}; import vdm_traffic.simulation in a fresh process: {_import_time() * 1e3:.0f} ms")

    scaling = [_machine_scaling()]
    best: dict[int, tuple[float, object]] = {}
    for rnd in range(args.repeat):
        for workers in (1, 2):
            out = folder / f"r{rnd}-w{workers}"
            t0 = time.perf_counter()
            res = run_batch(matrix, out, workers=workers, progress=False)
            wall = time.perf_counter() - t0
            assert res.failed == 0, f"{res.failed} runs failed"
            sim = sum(r.sim_time_s for r in res.records)
            print(f"round {rnd + 1}, {workers} worker(s): {res.executed} runs in {wall:.2f} s "
                  f"(sum of Simulation.run: {sim:.2f} s)")
            if workers not in best or wall < best[workers][0]:
                best[workers] = (wall, res)
        scaling.append(_machine_scaling())
    (w1, r1), (w2, r2) = best[1], best[2]
    print("machine, 2 CPU-bound processes vs 1 (ceiling for any speedup here): "
          + ", ".join(f"{x:.2f}x" for x in scaling))
    print(f"speedup 2 vs 1 workers (best of {args.repeat}): {w1 / w2:.2f}x (target >= 1.85x on 2 cores)")
    later = [r for res in (r1, r2) for r in res.records if r.worker_run > 1]
    first = [r for res in (r1, r2) for r in res.records if r.worker_run == 1]
    over = [(r.latency_s - r.sim_time_s) * 1e3 for r in later]
    inside = [(r.wall_time_s - r.sim_time_s) * 1e3 for r in later]
    parent = [(r.latency_s - r.wall_time_s) * 1e3 for r in later]
    print(f"per-run overhead after a worker's first run ({len(later)} runs): median {statistics.median(over):.1f} ms, "
          f"mean {statistics.mean(over):.1f} ms, max {max(over):.1f} ms (target <= 50 ms)")
    print(f"  of which in the worker (load + patch, metrics, status.json): median {statistics.median(inside):.1f} ms; "
          f"parent (pipe, rename): median {statistics.median(parent):.1f} ms")
    print(f"first run of a worker (spawn, imports, first SUMO start): median "
          f"{statistics.median((r.latency_s - r.sim_time_s) * 1e3 for r in first):.0f} ms beyond its simulation")
    if tmp_ctx:
        tmp_ctx.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
