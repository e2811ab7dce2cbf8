"""`vdm-traffic maneuver NAME`: the standard and limit manoeuvres, their options and checks.

Bad input: one line (`InputError`), exit code 2, nothing written (`cli.main` prints it).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any, Sequence

from vdm_traffic._toml import tomllib
from vdm_traffic.errors import InputError, check_writable

STANDARD = ("step-steer", "steady-circle", "sine-steer", "accel", "brake", "coastdown")
LIMIT = ("ramp-steer", "double-lane-change", "brake-in-turn")
NAMES = STANDARD + LIMIT
# manoeuvre options: (low, high) of each (inclusive; the _POSITIVE ones exclude 0)
_RANGES = {"speed": (0.0, 100.0), "steer": (-1.0, 1.0), "frequency": (0.0, 10.0), "radius": (5.0, 1e4),
           "to": (0.0, 100.0), "duration": (0.0, 3600.0), "steer_rate": (0.0, 20.0), "lateral_accel": (0.0, 20.0),
           "decel": (0.0, 20.0), "brake": (0.0, 1.0), "dt": (1e-4, 0.1), "grade": (-60.0, 60.0),
           "bank": (-28.0, 28.0), "mu": (0.0, 2.0)}
_POSITIVE = ("speed", "frequency", "duration", "mu", "steer_rate", "lateral_accel", "decel", "brake")
_UNITS = {"grade": " %", "bank": " degrees", "steer_rate": " deg/s", "lateral_accel": " m/s^2", "decel": " m/s^2"}
_COMMON = ("dt", "grade", "bank", "mu")
_OPTIONS = {"step-steer": ("speed", "steer", "duration"), "sine-steer": ("speed", "steer", "frequency"),
            "steady-circle": ("radius",), "accel": ("duration",), "brake": ("speed",), "coastdown": ("speed", "to"),
            "ramp-steer": ("speed", "steer_rate"), "double-lane-change": ("speed",),
            "brake-in-turn": ("radius", "lateral_accel", "decel", "brake")}
_NEEDS = {"step-steer": ("speed", "steer"), "sine-steer": ("speed", "steer", "frequency"),
          "steady-circle": ("radius",), "brake": ("speed",), "coastdown": ("speed",), "accel": (),
          "ramp-steer": ("speed",), "double-lane-change": (), "brake-in-turn": ()}


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def parse_overrides(pairs: Sequence[str]) -> dict[str, Any]:
    """--set key=value pairs; values parsed as TOML (numbers, lists, strings)."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--set expects key=value, got {pair!r}")
        try:
            out[key.strip()] = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = raw
    return out


def vehicle_of(args: argparse.Namespace):
    """The `VehicleParams` of --preset / --params with the --set overrides."""
    from vdm_traffic.vehicle.params import resolve_vehicle, with_overrides

    params = resolve_vehicle(args.preset, args.params)
    return with_overrides(params, parse_overrides(args.set), source="--set")


def add_vehicle_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--preset", metavar="NAME", help="a shipped vehicle preset (see `vdm-traffic presets`)")
    g.add_argument("--params", metavar="FILE.toml", help="a vehicle parameter file")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                   help="override one parameter, e.g. --set mass=1700 (repeatable)")


def print_summary(name: str, summary: dict[str, Any]) -> None:
    print(f"{name}:")
    for key, value in summary.items():
        if isinstance(value, float):
            print(f"  {key}: {value:.6g}")
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            print(f"  {key}:")
            for item in value:
                print("    " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in item.items()))
        elif isinstance(value, list) and value and isinstance(value[0], float):
            print(f"  {key}: [{', '.join(f'{v:.6g}' for v in value)}]")
        else:
            print(f"  {key}: {value}")


def check_args(args: argparse.Namespace) -> None:
    own = _OPTIONS[args.name]
    for name in _RANGES:
        value = getattr(args, name)
        if value is None:
            continue
        if name not in own and name not in _COMMON:
            raise InputError(f"maneuver {args.name}: {_flag(name)} does not apply (its options: "
                             f"{', '.join(_flag(o) for o in own) or 'none'}, --dt, --grade, --bank, --mu)")
        low, high = _RANGES[name]
        if not (math.isfinite(value) and low <= value <= high) or (name in _POSITIVE and value == 0):
            raise InputError(f"maneuver {args.name}: {_flag(name)} must be a finite number in "
                             f"{'(' if name in _POSITIVE else '['}{low:g}, {high:g}]{_UNITS.get(name, '')}, got {value}")
    if args.in_gear and args.name != "coastdown":
        raise InputError(f"maneuver {args.name}: --in-gear does not apply (coastdown only)")
    for name in _NEEDS[args.name]:
        if getattr(args, name) is None:
            raise InputError(f"maneuver {args.name} needs {_flag(name)}")
    if args.decel is not None and args.brake is not None:
        raise InputError(f"maneuver {args.name}: give --decel or --brake, not both")


def _check_outputs(args: argparse.Namespace) -> tuple[Path, Path | None]:
    out = Path(args.out)
    if out.suffix not in (".csv", ".parquet"):
        raise InputError(f"--out {out}: name must end in .csv or .parquet")
    if out.is_dir():
        raise InputError(f"--out {out}: is a directory; give a file name ending in .csv or .parquet")
    check_writable(out, "--out")
    plot = Path(args.plot) if args.plot is not None else None
    if plot is not None:
        if plot.suffix.lower() != ".png":
            raise InputError(f"--plot {plot}: name must end in .png")
        if plot.is_dir():
            raise InputError(f"--plot {plot}: is a directory; give a file name ending in .png")
        check_writable(plot, "--plot")
    return out, plot


def _run(args: argparse.Namespace, mp, params, road):
    from vdm_traffic import lane_change, limit_maneuvers, maneuvers

    common = {"dt": args.dt, "road": road}
    name = args.name
    if name == "step-steer":
        return maneuvers.step_steer(mp, args.speed, args.steer, duration=args.duration or 6.0, **common)
    if name == "sine-steer":
        return maneuvers.sine_steer(mp, args.speed, args.steer, args.frequency, **common)
    if name == "steady-circle":
        return maneuvers.steady_circle(mp, args.radius, **common)
    if name == "accel":
        return maneuvers.accel(mp, duration=args.duration or 60.0, **common)
    if name == "brake":
        return maneuvers.brake(mp, args.speed, **common)
    if name == "coastdown":
        return maneuvers.coastdown(mp, args.speed, to_speed=args.to or 0.0, in_gear=args.in_gear, **common)
    if name == "ramp-steer":
        return limit_maneuvers.ramp_steer(mp, args.speed, steer_rate_deg=args.steer_rate or 1.0, **common)
    if name == "brake-in-turn":
        decel = args.decel if args.decel is not None or args.brake is not None else 4.0
        return limit_maneuvers.brake_in_turn(mp, radius=args.radius or 100.0, lateral_accel=args.lateral_accel or 5.0,
                                             decel=decel, brake=args.brake, **common)
    body = lane_change.body_of(params.length, params.width, params.lf + params.front_overhang)
    return lane_change.double_lane_change(mp, body, speed=args.speed, **common)


def cmd_maneuver(args: argparse.Namespace) -> int:
    from vdm_traffic.recording import write_table
    from vdm_traffic.vehicle.state import Road, compile_params

    out, plot = _check_outputs(args)
    check_args(args)
    params = vehicle_of(args)
    mp = compile_params(params)
    road = Road(grade=math.atan(args.grade / 100.0), bank=math.radians(args.bank), mu=args.mu or 0.0)
    res = _run(args, mp, params, road)
    write_table(res.table, out)
    print_summary(res.name, res.summary)
    print(f"wrote {len(res.table['t'])} rows to {out}")
    if plot is not None:
        from vdm_traffic.maneuver_plot import plot_maneuver

        plot_maneuver(res, plot)
        print(f"wrote {plot}")
    return 0


def add_parser(sub: Any) -> None:
    """The `maneuver` subcommand on the subparsers `sub`."""
    p = sub.add_parser("maneuver", help="run a standard or limit manoeuvre (no SUMO) and write its table")
    p.add_argument("name", choices=list(NAMES))
    add_vehicle_args(p)
    p.add_argument("--speed", type=float, help="m/s (step-steer, sine-steer, brake, coastdown, ramp-steer; "
                   "double-lane-change: the entry speed, without it the highest passed is searched)")
    p.add_argument("--steer", type=float, help="normalised steer in [-1, 1] (road wheel = max_steer_angle * steer)")
    p.add_argument("--frequency", type=float, help="Hz (sine-steer)")
    p.add_argument("--radius", type=float, help="m (steady-circle; brake-in-turn, default 100)")
    p.add_argument("--to", type=float, help="m/s, coast-down end speed (default: stop)")
    p.add_argument("--in-gear", action="store_true", help="coastdown in gear, with the engine's drag (default: "
                   "in neutral, road load only)")
    p.add_argument("--duration", type=float, help="s (step-steer default 6, accel default 60)")
    p.add_argument("--steer-rate", type=float, help="road-wheel deg/s (ramp-steer, default 1)")
    p.add_argument("--lateral-accel", type=float, help="m/s^2, the steady circle's (brake-in-turn, default 5)")
    p.add_argument("--decel", type=float, help="m/s^2, brake pedal giving this at brake onset (brake-in-turn, "
                   "default 4)")
    p.add_argument("--brake", type=float, help="brake pedal in (0, 1] instead of --decel (brake-in-turn)")
    p.add_argument("--dt", type=float, default=0.01, help="output/driver step, s (default 0.01)")
    p.add_argument("--grade", type=float, default=0.0, help="road grade, percent, + uphill (within +-60)")
    p.add_argument("--bank", type=float, default=0.0, help="road bank, degrees, + pushes the car left (within +-28)")
    p.add_argument("--mu", type=float, help="tire-road friction (default: the vehicle's)")
    p.add_argument("--out", required=True, help="output table, .csv or .parquet")
    p.add_argument("--plot", metavar="FILE.png", help="also write a PNG of the run")
    p.set_defaults(func=cmd_maneuver)
