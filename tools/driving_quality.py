"""Driving quality of the dynamic ego against SUMO's own (kinematic) ego, per scenario.

Runs the shipped scenarios (sumo_scenarios/*/scenario.toml) and, where ../shared/scenarios is
present, the real maps of tests/test_shared_scenarios.py, each in both modes through the CLI
(`vdm-traffic run --mode dynamic|kinematic`, one process per run), and prints per scenario and ego:

  tt_ratio    travel time dynamic / kinematic (or distance-normalised mean speeds when an ego
              does not arrive in both modes: kinematic mean speed / dynamic mean speed)
  curve%      share of the dynamic ego's time it drives below SUMO's wish for a curve
  ay_p99      p99 |ay|, m/s^2
  ay_excess   p99 of (realised |ay| - planned v^2 |kappa_path|) where |ay| > 1 m/s^2, outside lane changes
              and not within 1 s of full steering lock
  lc_ay       largest |ay| during lane changes, m/s^2
  hard_brk    rows with ax < -6 m/s^2 not asked for by SUMO (its wanted speed asked < 4.5 m/s^2 within 0.3 s)
              and braked: the pedals and the road load, (F_drive - F_brake - F_aero - F_roll - F_grade) / m,
              give < -6 m/s^2 too (the tires' cornering drag -F_yf sin(delta) is in ax, not braking)
  jerk_rms    longitudinal jerk RMS (d ax / dt), m/s^3
  pedal/min   throttle <-> brake switches per minute (coasting in between does not reset one)
  rpm         median engine rpm while cruising (|ax| < 0.2, vx > 25 m/s)
  lc / rev    lane changes (same-edge lane index changes) / A->B->A reversals within 30 s
  off_rms/max lateral offset from SUMO's lane centre (summary metrics: outside lane changes and junctions)

After the table: per bounded column (BOUNDS, issue 8's "Done when") the mean and largest value over
the runs and the runs outside the bound; with --against OLD.json (the --json of an earlier
invocation) the same before -> after over the runs both have, and per run the bounded figures that
moved. One run's pedal switches and travel time move by a switch per minute and more with the
moment the ego meets a light (every later light and queue moves with it): judge a change on the
counts over seeds, not on one run.

Usage: python tools/driving_quality.py [--only NAME ...] [--no-shared] [--unseen] [--seeds N ...] [--keep DIR]
       [--json FILE] [--against OLD.json]
(--seeds: each scenario once per SUMO seed, instead of its own; the figures move with the traffic's
draws, so a change is judged over several.)
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "sumo_scenarios"
SHARED = ROOT.parent / "shared" / "scenarios"
# as in tests/test_shared_scenarios.py: (config, ego, simulated seconds)
SHARED_CASES = {
    "bologna": ("bologna_acosta/acosta.sumocfg", "Togliatti_10_7", 400.0),
    "hamburg": ("hamburg_tavf/hamburg.sumocfg", "PKW208", 400.0),
    "ingolstadt": ("resco_ingolstadt21/ingolstadt21.sumocfg", "randUni10474:1", 450.0),
    "monaco": ("most_monaco_3d/most3d.sumocfg", "veh150", 450.0),
}
# `--unseen`: three more passenger cars per real map nobody tuned the driver on, picked by tools/pick_egos.py
# (departing 60-250 s, route >= 1.2 km: the first, middle and last by departure); simulated seconds =
# departure + route / 8 m/s + 120 (docs/cosim.md, "Twelve egos nobody tuned on")
UNSEEN_EGOS = {  # map: ((ego, simulated seconds), ...)
    "bologna": (("Costa_12_23", 334.9), ("Vittorio_Veneto_2_34", 461.8), ("Costa_70_96", 599.1)),
    "hamburg": (("PKW336", 348.1), ("PKW856", 455.4), ("PKW1394", 627.4)),
    "ingolstadt": (("carIn12858:1", 377.5), ("carIn53503:1", 442.7), ("carIn92360:1", 604.1)),
    "monaco": (("veh120", 497.8), ("veh312", 658.1), ("veh500", 673.2)),
}
UNSEEN_CASES = {f"{m}-{i}": (SHARED_CASES[m][0], ego, duration)  # as SHARED_CASES: name -> (config, ego, s)
                for m, egos in UNSEEN_EGOS.items() for i, (ego, duration) in enumerate(egos)}


# issue 8's bounds on the dynamic ego (docs/cosim.md, "Measured"): JSON key -> largest value within it
BOUNDS = {"tt_ratio": 1.05, "hard_brk_dyn": 0, "ay_p99_dyn": 4.0, "ay_excess_dyn": 0.5, "jerk_rms_dyn": 5.0,
          "pedal/min_dyn": 10.0, "off_rms": 0.25, "off_max": 0.8, "collisions": 0}


def _value(row: dict, key: str) -> float | None:
    v = row.get(key)
    return float(v) if isinstance(v, (int, float)) and v == v else None  # (None and nan: not measured)


def bound_summary(rows: list[dict]) -> list[str]:
    """Per BOUNDS key: mean and largest over the rows that have it, and the runs outside the bound; then the
    runs whose dynamic ego did not arrive."""
    lines = []
    for key, bound in BOUNDS.items():
        values = [(r["scenario"], v) for r in rows if (v := _value(r, key)) is not None]
        if not values:
            continue
        over = [f"{name} {v:.3g}" for name, v in values if v > bound + 1e-9]
        mean = sum(v for _, v in values) / len(values)
        lines.append(f"{key} (<= {bound:g}): mean {mean:.3f}, max {max(v for _, v in values):.3f}; "
                     f"outside {len(over)} of {len(values)}" + (f": {', '.join(over)}" if over else ""))
    stuck = [f"{r['scenario']} {r.get('end')}" for r in rows if not str(r.get("end", "")).startswith("arrived")]
    lines.append(f"not arrived (dynamic): {len(stuck)} of {len(rows)}" + (f": {', '.join(stuck)}" if stuck else ""))
    return lines


def compare(old: list[dict], new: list[dict]) -> list[str]:
    """Before -> after over the runs (scenario names, seeds included) both lists have: per BOUNDS key the
    mean and the count outside the bound, then per run the bounded figures that moved by more than 1 %."""
    before = {r["scenario"]: r for r in old}
    common = [r for r in new if r["scenario"] in before]
    lines = [f"against the earlier rows: {len(common)} runs in both"]
    for key, bound in BOUNDS.items():
        pairs = [(a, b) for r in common
                 if (a := _value(before[r["scenario"]], key)) is not None and (b := _value(r, key)) is not None]
        if pairs:
            mean_a, mean_b = (sum(p[i] for p in pairs) / len(pairs) for i in (0, 1))
            out_a, out_b = (sum(p[i] > bound + 1e-9 for p in pairs) for i in (0, 1))
            lines.append(f"{key}: mean {mean_a:.3f} -> {mean_b:.3f}, outside the bound {out_a} -> {out_b}")
    for r in common:
        o = before[r["scenario"]]
        moved = [f"{key} {a:.3g} -> {b:.3g}" for key in BOUNDS
                 if (a := _value(o, key)) is not None and (b := _value(r, key)) is not None
                 and abs(b - a) > 0.01 * max(abs(a), 1e-9)]
        if o.get("end") != r.get("end"):
            moved.append(f"end {o.get('end')} -> {r.get('end')}")
        if moved:
            lines.append(f"  {r['scenario']}: {', '.join(moved)}")
    return lines


def scenarios(only: list[str] | None, shared: bool, work: Path, unseen: bool = False) -> dict[str, Path]:
    found = {p.parent.name: p for p in sorted(SHIPPED.glob("*/scenario.toml"))}
    if shared and SHARED.is_dir():
        for name, (config, ego, duration) in {**SHARED_CASES, **(UNSEEN_CASES if unseen else {})}.items():
            toml = work / f"{name}.toml"
            toml.write_text(f'[sumo]\nconfig = "{(SHARED / config).as_posix()}"\nduration = {duration}\n'
                            f'[[ego]]\nid = "{ego}"\npreset = "midsize-sedan"\n')
            found[name] = toml
    return {k: v for k, v in found.items() if not only or k in only}


def run(scenario: Path, mode: str, out: Path, seed: int | None = None) -> dict:
    proc = subprocess.run([sys.executable, "-m", "vdm_traffic.cli", "run", str(scenario), "--mode", mode,
                           "--out", str(out), "--quiet", *(("--seed", str(seed)) if seed is not None else ())],
                          capture_output=True, text=True, cwd=ROOT)
    if not (out / "summary.json").is_file():
        raise RuntimeError(f"{scenario} ({mode}) wrote no summary: {proc.stderr.strip()[-400:]}")
    return json.loads((out / "summary.json").read_text())


def trajectory(out: Path, ego: str) -> dict[str, np.ndarray]:
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))  # run as a script from anywhere: the package of this checkout
    from vdm_traffic.recording import rows_of, table_columns
    import pyarrow.parquet as pq
    return rows_of(table_columns(pq.read_table(out / "trajectory.parquet")), ego)


FLICKER = 1.0  # s: a lane change undone this fast is SUMO's mapping flickering at a boundary, not a change


def lane_changes(c: dict[str, np.ndarray], window: float = 30.0) -> tuple[int, int]:
    """(changes, reversals): same-edge lane index changes, and changes back to the lane left
    less than `window` s before. While the front bumper runs along a lane boundary at mid-change
    SUMO's lane flickers (Monaco, seed 3, 303.7-304.1 s: _1, _2, _1, _2 in one change of the driver's,
    counted as three changes and two reversals): a change undone within FLICKER s is none (a change
    of the driver's takes lane_change_time, >= 3 s, and a reversal two of them)."""
    lanes, edges, t = c["lane"], c["edge"], c["t"]
    changes: list[tuple[float, str, str]] = []
    for i in range(1, len(t)):
        if edges[i] == edges[i - 1] and lanes[i] != lanes[i - 1] and not str(edges[i]).startswith(":"):
            if changes and str(lanes[i]) == changes[-1][1] and t[i] - changes[-1][0] < FLICKER:
                changes.pop()  # back within FLICKER s: neither was a change
            else:
                changes.append((t[i], str(lanes[i - 1]), str(lanes[i])))
    rev = sum(1 for a, b in zip(changes, changes[1:]) if b[2] == a[1] and b[0] - a[0] <= window)
    return len(changes), rev


def pedal_switches(throttle: np.ndarray, brake: np.ndarray, threshold: float = 0.02) -> int:
    state, n = 0, 0
    for th, br in zip(throttle, brake):
        s = 1 if th > threshold else (-1 if br > threshold else 0)
        if s and state and s != state:
            n += 1
        if s:
            state = s
    return n


def near_full_lock(c: dict[str, np.ndarray], dt: float, window: float = 1.0) -> np.ndarray:
    """Rows within `window` s of full steering lock: there the lane turns tighter than the car can
    (Monaco's junctions), and the path's curvature says nothing about what the car can realise
    (as the summary's lane-offset metric, see docs/cosim.md)."""
    lock = np.abs(c["steer"]) >= 0.999
    k = int(round(window / dt))
    near = lock.copy()
    for j in range(1, k + 1):
        near[j:] |= lock[:-j]
        near[:-j] |= lock[j:]
    return near


def quality(c: dict[str, np.ndarray], dt: float, mass: float) -> dict[str, float]:
    """The figures of one ego's trajectory `c` (recorded every dt s; mass: the vehicle's, kg)."""
    t, vx, ax, ay = c["t"], c["vx"], c["ax"], c["ay"]
    minutes = max((t[-1] - t[0]) / 60.0, 1e-9) if len(t) else 1e-9
    q: dict[str, float] = {}
    q["curve%"] = 100.0 * float(np.mean(c["curve_limited"])) if len(t) else float("nan")
    q["ay_p99"] = float(np.percentile(np.abs(ay), 99)) if len(t) else float("nan")
    if "path_curvature" in c and len(t):
        planned = vx * vx * np.abs(c["path_curvature"])
        m = (np.abs(ay) > 1.0) & np.isfinite(planned) & ~c["lane_change"].astype(bool) & ~near_full_lock(c, dt)
        q["ay_excess"] = float(np.percentile(np.abs(ay[m]) - planned[m], 99)) if m.any() else 0.0
    else:
        q["ay_excess"] = float("nan")
    # SUMO's own wish for the coming step, as a deceleration from the speed it planned with (the last row's)
    asked = np.concatenate([[0.0], (vx[:-1] - c["v_desired"][1:]) / dt]) if len(t) else vx
    # the ego answers SUMO's wish through its actuators (brake rate, jerk limit): SUMO's ask counts for 0.3 s
    recent = asked.copy()
    for j in range(1, 4):
        recent[j:] = np.maximum(recent[j:], asked[:-j])
    braked = (c["f_drive"] - c["f_brake"] - c["f_aero"] - c["f_roll"] - c["f_grade"]) / mass  # m/s^2
    q["hard_brk"] = int(np.sum((ax < -6.0) & (braked < -6.0) & (recent < 4.5)))
    q["jerk_rms"] = float(np.sqrt(np.mean((np.diff(ax) / dt) ** 2))) if len(t) > 1 else float("nan")
    q["pedal/min"] = pedal_switches(c["throttle"], c["brake"]) / minutes
    cruise = (np.abs(ax) < 0.2) & (vx > 25.0)
    q["rpm"] = float(np.median(c["rpm"][cruise])) if cruise.any() else float("nan")
    q["lc"], q["rev"] = lane_changes(c)
    lc = c["lane_change"].astype(bool)
    q["lc_ay"] = float(np.max(np.abs(ay[lc]))) if lc.any() else 0.0
    q["ax_min"] = float(np.min(ax)) if len(t) else float("nan")
    return q


def measure(name: str, scenario: Path, work: Path, keep: Path | None, seed: int | None = None) -> list[dict]:
    base = keep or work
    if seed is not None:
        name = f"{name}-seed{seed}"
    summaries = {mode: run(scenario, mode, base / f"{name}-{mode}", seed) for mode in ("dynamic", "kinematic")}
    rows = []
    for ego, dyn in summaries["dynamic"]["egos"].items():
        kin = summaries["kinematic"]["egos"].get(ego, {})
        row = {"scenario": name, "ego": ego, "seed": summaries["dynamic"]["seed"]}
        for mode, s in summaries.items():
            c = trajectory(base / f"{name}-{mode}", ego)
            mass = next(e["vehicle"]["mass"] for e in s["config"]["ego"] if e["id"] == ego)
            q = quality(c, s["step_length"], mass)
            row.update({f"{k}_{mode[:3]}": v for k, v in q.items()})
        tt_d, tt_k = dyn.get("travel_time_s"), kin.get("travel_time_s")
        if dyn.get("end_reason") == "arrived" and kin.get("end_reason") == "arrived" and tt_d and tt_k:
            row["tt_ratio"] = tt_d / tt_k
        elif dyn.get("mean_speed_mps") and kin.get("mean_speed_mps"):
            row["tt_ratio"] = kin["mean_speed_mps"] / dyn["mean_speed_mps"]
        else:
            row["tt_ratio"] = float("nan")
        row["off_rms"], row["off_max"] = dyn.get("lateral_offset_rms_m"), dyn.get("lateral_offset_max_m")
        row["end"] = f"{dyn.get('end_reason')}/{kin.get('end_reason')}"
        row["collisions"], row["teleports"] = dyn.get("collisions"), dyn.get("teleports")
        rows.append(row)
    return rows


def fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if v != v else f"{v:.0f}" if abs(v) >= 100 else f"{v:.2f}"
    return str(v)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="*", help="scenario names (folder names; bologna, hamburg, ingolstadt, monaco)")
    ap.add_argument("--no-shared", action="store_true", help="skip the real maps of ../shared/scenarios")
    ap.add_argument("--unseen", action="store_true", help="also the twelve egos of UNSEEN_CASES on the real maps")
    ap.add_argument("--seeds", nargs="+", type=int, help="run each scenario with each of these SUMO seeds")
    ap.add_argument("--keep", type=Path, help="keep the runs in this directory")
    ap.add_argument("--json", type=Path, help="also write the rows as JSON")
    ap.add_argument("--against", type=Path, help="the --json of an earlier invocation: print before -> after")
    args = ap.parse_args(argv)
    earlier = None
    if args.against:  # read first: a bad file fails before an hour of runs, not after
        try:
            earlier = json.loads(args.against.read_text())
            if not (isinstance(earlier, list) and all(isinstance(r, dict) and "scenario" in r for r in earlier)):
                raise ValueError("not a list of driving-quality rows")
        except (OSError, ValueError) as err:
            print(f"error: --against {args.against}: {err}", file=sys.stderr)
            return 2
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if args.keep:
            args.keep.mkdir(parents=True, exist_ok=True)
        rows = []
        for name, scenario in scenarios(args.only, not args.no_shared, work, args.unseen).items():
            for seed in args.seeds or [None]:
                rows.extend(measure(name, scenario, work, args.keep, seed))
    head = ["scenario", "ego", "tt_ratio", "curve%", "ay_p99", "ay_excess", "hard_brk", "jerk_rms", "pedal/min",
            "rpm", "lc", "rev", "lc_ay", "off_rms", "off_max", "ax_min", "end"]
    print("dynamic ego (kinematic = SUMO's own ego in brackets)")
    print(" | ".join(head))
    for r in rows:
        cells = []
        for h in head:
            if f"{h}_dyn" in r:
                cells.append(f"{fmt(r[f'{h}_dyn'])} ({fmt(r[f'{h}_kin'])})" if h not in ("curve%", "ay_excess", "lc_ay")
                             else fmt(r[f"{h}_dyn"]))
            else:
                cells.append(fmt(r.get(h)))
        print(" | ".join(cells))
    print("\n".join(bound_summary(rows)))
    if earlier is not None:
        print("\n".join(compare(earlier, rows)))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
