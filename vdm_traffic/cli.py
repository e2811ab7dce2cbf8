"""`vdm-traffic` command line. Bad input: one line on stderr, exit code 2, nothing written."""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from pathlib import Path
from typing import Any, Sequence

from vdm_traffic._version import __version__
from vdm_traffic.cli_maneuver import add_parser as add_maneuver_parser
from vdm_traffic.console import progress_bar, sumo_messages_to_log_only
from vdm_traffic.errors import InputError, OutputError, check_out_dir, check_writable

EXIT_BAD_INPUT = 2
_CHOICE = re.compile(r"argument (\S+): invalid choice: '?(.*?)'? \(choose from (.*)\)$")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage first by default)
        m = _CHOICE.match(message)
        if m:  # "argument name: invalid choice: 'x' (choose from 'a', 'b')" in our words
            what = m.group(1).split("/")[-1].lstrip("-")
            what = {"name": "manoeuvre", "what": "schema", "command": "command"}.get(what, what)
            choices = m.group(3).replace("'", "")
            raise InputError(f"{self.prog}: unknown {what} {m.group(2)!r}; choose one of: {choices}")
        message = re.sub(r"^argument (\S+): ", lambda g: g.group(1).split("/")[-1] + ": ", message)
        raise InputError(f"{self.prog}: {message} (see {self.prog} --help)")


def _cmd_presets(args: argparse.Namespace) -> int:
    from vdm_traffic.vehicle.params import load_preset, preset_names

    if args.action is None:
        for name in preset_names():
            p = load_preset(name)
            print(f"{name:<22} {p.mass:6.0f} kg  {len(p.gear_ratios)} gear(s)  max {p.max_rpm:.0f} rpm  "
                  f"tires {p.tire_model}")
        return 0
    if args.name is None:
        raise InputError("presets show needs a preset NAME")
    data = load_preset(args.name).resolved()
    if args.format == "json":
        print(json.dumps(data, indent=2))
    else:
        for key, value in data.items():
            print(f"{key} = {json.dumps(value) if not isinstance(value, dict) else _inline_table(value)}")
    return 0


def _inline_table(d: dict[str, Any]) -> str:
    return "{ " + ", ".join(f"{k} = {json.dumps(v)}" for k, v in d.items()) + " }"


def _one_line(summary: dict[str, Any], out: Path) -> str:
    parts = []
    for ego, m in summary["egos"].items():
        def fmt(key: str, unit: str, digits: int = 2) -> str:
            v = m.get(key)
            return "n/a" if v is None else f"{v:.{digits}f} {unit}"
        parts.append(f"{ego}: {m['end_reason']}, {fmt('travel_time_s', 's', 1)}, {fmt('distance_m', 'm', 0)}, "
                     f"lane offset rms {fmt('lateral_offset_rms_m', 'm', 3)}, speed error rms "
                     f"{fmt('speed_error_rms_mps', 'm/s')}, {m['collisions']} collisions")
    return f"{summary['mode']} run: " + "; ".join(parts) + f"; wall {summary['wall_time_s']:.1f} s -> {out}"


def default_run_dir(scenario: Path, mode: str) -> Path:
    """runs/<scenario's folder>[-<file stem>]-<mode>: shipped scenarios are all scenario.toml."""
    name = scenario.parent.name if scenario.stem == "scenario" else f"{scenario.parent.name}-{scenario.stem}"
    return Path("runs") / f"{name}-{mode}"


def _cmd_run(args: argparse.Namespace) -> int:
    from vdm_traffic.recording import CLEAN_END_REASONS
    from vdm_traffic.scenario import load_scenario
    from vdm_traffic.simulation import Simulation

    from vdm_traffic.scenario import check_with_sumo

    scn = load_scenario(args.scenario, duration=args.duration, mode=args.mode, seed=args.seed)
    out = Path(args.out) if args.out else default_run_dir(scn.path, scn.spec.driver.mode)
    check_out_dir(out, "run", force=bool(args.out) or args.force)
    if args.gui and not os.environ.get("DISPLAY") and sys.platform.startswith("linux"):
        raise InputError("--gui needs a display (DISPLAY is not set); run headless without --gui")
    check_with_sumo(scn)
    with sumo_messages_to_log_only() as console:
        update, close = progress_bar(not args.quiet, console)
        try:
            result = Simulation(scn, out, gui=args.gui, progress=update).run()
        except KeyboardInterrupt as err:
            close()
            print(f"vdm-traffic: interrupted; what was recorded is in {out}", file=console)
            return getattr(err, "exit_code", 130)
        finally:
            close()
    print(_one_line(result.summary, out))
    ok = all(m["end_reason"] in CLEAN_END_REASONS for m in result.summary["egos"].values())
    return 0 if ok else 1


def _cmd_compare(args: argparse.Namespace) -> int:
    from vdm_traffic.compare import compare

    try:
        result = compare(Path(args.scenario), Path(args.out), duration=args.duration, progress=not args.quiet,
                         record_traffic=args.record_traffic, check_sumo=True, seed=args.seed)
    except RuntimeError as err:  # a child run crashed: its reason, one line
        print(f"vdm-traffic: compare failed: {str(err).splitlines()[0] if str(err) else err!r}", file=sys.stderr)
        return 1
    print(f"compare: {'ok' if result.ok else 'a run did not finish cleanly'} -> {result.report}")
    return 0 if result.ok else 1


def _cmd_report(args: argparse.Namespace) -> int:
    from vdm_traffic.report import write_report

    d = Path(args.dir)
    if d.is_dir():
        check_writable(d, "report")
    print(f"wrote {write_report(d)}")
    return 0


def _cmd_batch(args: argparse.Namespace) -> int:
    from vdm_traffic.batch import describe, run_batch

    if args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    try:
        result = run_batch(Path(args.matrix), Path(args.out), workers=args.workers, executor=args.executor,
                           address=args.address, resume=args.resume, progress=not args.quiet, check_sumo=True)
    except KeyboardInterrupt as err:
        print(f"vdm-traffic: batch interrupted; finish it with: vdm-traffic batch {args.matrix} --out {args.out} "
              "--resume (complete runs are kept)", file=sys.stderr)
        return getattr(err, "exit_code", 130)
    print(describe(result))
    return 0 if result.failed == 0 else 1


def _cmd_schema(args: argparse.Namespace) -> int:
    if args.what == "trajectory":
        from vdm_traffic.schema import markdown_table

        print(markdown_table())
    elif args.what == "scenario":
        from vdm_traffic.scenario import scenario_schema

        print(json.dumps(scenario_schema(), indent=2))
    else:
        from vdm_traffic.vehicle.params import VehicleParams

        print(json.dumps(VehicleParams.model_json_schema(), indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="vdm-traffic", description="Dynamic-bicycle-model ego vehicles in SUMO traffic.")
    parser.add_argument("--version", action="version", version=f"vdm-traffic {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("presets", help="list the shipped vehicle presets, or show one")
    p.add_argument("action", nargs="?", choices=["show"])
    p.add_argument("name", nargs="?")
    p.add_argument("--format", choices=["json", "toml"], default="json")
    p.set_defaults(func=_cmd_presets)

    add_maneuver_parser(sub)

    p = sub.add_parser("run", help="run a scenario: dynamic (or kinematic) egos in SUMO traffic")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--mode", choices=["dynamic", "kinematic"], help="override the scenario's driver mode")
    p.add_argument("--out", help="output directory (default runs/<scenario folder>-<mode>)")
    p.add_argument("--force", action="store_true",
                   help="replace an earlier run in the default output directory (an explicit --out of a run is "
                        "replaced anyway)")
    p.add_argument("--duration", type=float, help="simulated seconds (overrides the scenario)")
    p.add_argument("--seed", type=int, help="SUMO's random seed (overrides the scenario's [sumo] seed)")
    p.add_argument("--gui", action="store_true", help="watch in sumo-gui (socket TraCI; slower)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("compare", help="run a scenario kinematic then dynamic on identical traffic; metrics, "
                                       "plots, report.md")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--out", required=True, help="output directory (new, empty, or an earlier compare's)")
    p.add_argument("--duration", type=float, help="simulated seconds (overrides the scenario)")
    p.add_argument("--seed", type=int, help="SUMO's random seed for both runs (overrides the scenario's)")
    p.add_argument("--quiet", action="store_true", help="no progress")
    p.add_argument("--record-traffic", action="store_true",
                   help="also write all vehicles' FCD (traffic_fcd.xml) to check the traffic is identical")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("batch", help="run a matrix: scenarios x vehicles x seeds x modes x sweeps, in worker "
                                     "processes (or on Ray); results.parquet/.csv")
    p.add_argument("matrix", metavar="MATRIX.toml", help="matrix file (docs/batch.md)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2; not for sequential)")
    p.add_argument("--executor", choices=["process", "ray", "sequential"], default="process",
                   help="local processes (default), a Ray cluster (pip install 'vdm-traffic[cluster]'), or "
                        "sequential: every run in this process, one after another (debugging, pdb)")
    p.add_argument("--address", default=None, metavar="ADDR", help="Ray cluster address (default: local Ray)")
    p.add_argument("--resume", action="store_true", help="skip runs already complete, redo missing or failed ones")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_batch)

    p = sub.add_parser("report", help="report.md with tables and PNGs for a batch, compare or run directory")
    p.add_argument("dir", help="a batch, compare or run output directory")
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser("schema", help="print the JSON schema of a file format, or the trajectory columns")
    p.add_argument("what", choices=["scenario", "vehicle", "trajectory"])
    p.set_defaults(func=_cmd_schema)

    from vdm_traffic.carla_import import add_parser as add_import_carla  # a vehicle file from a CARLA dump
    add_import_carla(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except InputError as err:
        print(f"vdm-traffic: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as err:
        print("vdm-traffic: interrupted", file=sys.stderr)
        return getattr(err, "exit_code", 130)
    except OutputError as err:
        print(f"vdm-traffic: error: {err}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # `... | head`: the reader has gone; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (PermissionError, NotADirectoryError, FileExistsError, IsADirectoryError) as err:  # a path the
        print(f"vdm-traffic: error: cannot write {err.filename}: {err.strerror}", file=sys.stderr)  # checks missed
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
