"""Benchmark of the vehicle model: single-vehicle substep cost (floats) and batch throughput (numpy).

One vehicle runs the float kernel generated from the physics (`vehicle/kernels.py`: the C kernel,
or the Python one with VDM_TRAFFIC_KERNEL=python; the line "kernel:" says which); the generic
float code it is traced from is timed beside it. Prints figures measured in this one
run and their ratios (machines are shared and noisy: compare ratios, not absolute numbers
across runs). The per-substep figures include the per-step setup, spread over the substeps.
The tire models (linear, fiala, pacejka) are timed on the same chassis in the same run, with
their ratio to linear. Usage: python tools/bench_vehicle.py [--batch 10000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from vdm_traffic.vehicle.backend import FloatOps
from vdm_traffic.vehicle.integrate import step_generic, substeps
from vdm_traffic.vehicle.model import step
from vdm_traffic.vehicle.params import load_preset, with_overrides
from vdm_traffic.vehicle.state import Controls, Road, VehicleState, compile_params


def kernel_kind() -> str:
    """Which float kernel the single-vehicle figures time (the Python one carries its source)."""
    from vdm_traffic.vehicle.kernels import float_kernel
    return "Python" if hasattr(float_kernel(compile_params(load_preset("midsize-sedan"))), "source") else "C"


def best_of(repeat: int, fn) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--batch", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--dt", type=float, default=0.1, help="outer (SUMO) step, s; substeps of <= 10 ms")
    args = ap.parse_args()
    mp = compile_params(load_preset("midsize-sedan"))
    road = Road()
    n_sub = substeps(args.dt)
    h = args.dt / n_sub

    def generic(s, c, p, r, dt):
        return step_generic(s, c, p, r, n_sub, h, False, FloatOps)

    def per_substep(state: VehicleState, controls: Controls, outer: int, fn=step) -> float:
        """Best-of wall time per substep of `outer` outer steps from `state`, s."""
        def run():
            s = state
            for _ in range(outer):
                s, _ = fn(s, controls, mp, road, args.dt)
        return best_of(args.repeat, run) / (outer * n_sub)

    cruise = VehicleState(0.0, 0.0, 0.0, 20.0, 0.0, 0.0, 3), Controls(0.3, 0.0, 0.05)
    t_single = per_substep(*cruise, 2000)
    t_generic = per_substep(*cruise, 500, generic)
    # the tire models on the same chassis (the pacejka preset; linear and fiala with its cornering stiffness)
    tire_mps = {t: compile_params(with_overrides(load_preset("midsize-sedan-pacejka"), {"tire_model": t}))
                for t in ("linear", "fiala", "pacejka")}
    t_tires = {tires: float("inf") for tires in tire_mps}
    starts = {tires: cruise[0] for tires in tire_mps}
    # interleaved short runs (200 steps, continuing where the last ended), best of many: a busy spell of
    # the shared machine hits all models alike, and the best run of each is one it did not hit
    for _ in range(10 * args.repeat):
        for tires, tmp in tire_mps.items():
            t0, s = time.perf_counter(), starts[tires]
            for _ in range(200):
                s, _ = step(s, cruise[1], tmp, road, args.dt)
            t_tires[tires] = min(t_tires[tires], (time.perf_counter() - t0) / (200 * n_sub))
            starts[tires] = s

    n = args.batch
    rng = np.random.default_rng(0)
    batch = VehicleState(np.zeros(n), np.zeros(n), np.zeros(n), rng.uniform(5, 35, n), np.zeros(n), np.zeros(n),
                         np.full(n, 3))
    bcontrols = Controls(rng.uniform(0, 1, n), np.zeros(n), rng.uniform(-0.1, 0.1, n))
    t_batch = per_substep(batch, bcontrols, 20)
    print(f"outer step {args.dt} s = {n_sub} substeps; kernel: {kernel_kind()}")
    print(f"single vehicle (floats):   {t_single * 1e6:8.2f} us per substep   "
          f"({1 / t_single / 1e6:.3f} M vehicle-substeps/s)")
    print(f"  generic float code:      {t_generic * 1e6:8.2f} us per substep   "
          f"(the kernel is {t_generic / t_single:.2f}x faster)")
    for tires, t_t in t_tires.items():
        print(f"  tire_model {tires:10s} {t_t * 1e6:8.2f} us per substep   ({t_t / t_tires['linear']:.2f}x linear)")
    print(f"batch of {n} (numpy):   {n / t_batch / 1e6:8.2f} M vehicle-substeps/s   "
          f"({t_batch * 1e6 / n:.3f} us per vehicle-substep)")
    print(f"ratio batched/single throughput: {(n / t_batch) * t_single:.1f}x")


if __name__ == "__main__":
    main()
