"""What SUMO is given, checked before it starts: `extra_args` and config options on an allow-list
(nothing that writes a file, changes the randomness or replaces what the scenario sets), network
and additional files that parse with the structure SUMO needs, and a pre-check that starts the
`sumo` binary with the scenario's arguments and stops right after loading (`precheck`)."""

from __future__ import annotations

import functools
import gzip
import os
import subprocess
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from vdm_traffic.errors import InputError

# option sections of `sumo --save-template` that may be given: they neither write files nor
# change the random numbers; every other section (configuration, input, output, time,
# random_number, report, traci_server, gui_only) is set by the scenario or writes files
_ALLOWED_SECTIONS = {"processing", "routing", "emissions", "communication", "battery", "example_device",
                     "ssm_device", "toc_device", "driver_state_device", "bluelight_device", "fcd_device",
                     "elechybrid_device", "taxi_device", "glosa_device", "tripinfo_device", "vehroutes_device",
                     "friction_device", "fcd_replay_device", "mesoscopic"}
_ALLOWED_REPORT = {"verbose", "no-warnings", "aggregate-warnings", "xml-validation", "xml-validation.net",
                   "xml-validation.routes", "duration-log.disable", "duration-log.statistics", "no-step-log",
                   "step-log.period", "language"}
# what the scenario sets itself, and the fix to name
_SCENARIO_FIELD = {"configuration-file": "sumo.config", "net-file": "sumo.net", "route-files": "sumo.routes",
                   "additional-files": "sumo.additional", "begin": "sumo.begin", "end": "sumo.duration",
                   "step-length": "sumo.step_length", "seed": "sumo.seed", "log": "output.sumo_log",
                   "fcd-output": "output.fcd (the egos' fcd.xml; all vehicles: compare --record-traffic)"}
_SET_BY_US = {"collision.action", "collision.check-junctions", "no-step-log"}  # Scenario.sumo_args
# SUMO outputs a scenario may ask for ([output] sumo = [...]): written as <name>.xml in the run directory
SUMO_OUTPUTS = {"tripinfo": "--tripinfo-output", "summary": "--summary-output", "vehroute": "--vehroute-output",
                "statistics": "--statistic-output", "collisions": "--collision-output",
                "lanechanges": "--lanechange-output", "emissions": "--emission-output", "queues": "--queue-output"}
_BOOL_VALUES = {"true", "false", "on", "off", "yes", "no", "1", "0", "x", "-"}


@dataclass(frozen=True)
class SumoOption:
    name: str
    section: str
    type: str

    @property
    def allowed(self) -> bool:
        if "output" in self.name or self.name.endswith(".file"):
            return False
        if self.section == "gui_only":  # sumo-gui's settings (a settings file is read, never written)
            return True
        if self.type == "FILE":
            return False
        return self.section in _ALLOWED_SECTIONS or (self.section == "report" and self.name in _ALLOWED_REPORT)


@functools.lru_cache(maxsize=1)
def sumo_options() -> dict[str, SumoOption]:
    """Every option of the installed `sumo` by each of its names (long name and synonyms)."""
    from vdm_traffic.sumo.adapter import sumo_binary

    proc = subprocess.run([sumo_binary(), "--save-template", "stdout"], capture_output=True, timeout=60,
                          env=sumo_env())
    root = ET.fromstring(proc.stdout)
    out: dict[str, SumoOption] = {}
    for section in root:
        for el in section:
            opt = SumoOption(el.tag, section.tag, el.get("type", "STR"))
            for name in [el.tag, *(el.get("synonymes") or "").split()]:
                out.setdefault(name, opt)
    return out


def sumo_env() -> dict[str, str]:
    import sumo as _sumo_pkg

    return {**os.environ, "SUMO_HOME": str(_sumo_pkg.SUMO_HOME)}


def _refuse(option: SumoOption, given: str) -> str:
    if option.name in _SET_BY_US:
        return f"{given!r} is set by vdm-traffic itself (SUMO takes an option once); leave it out"
    if option.name in _SCENARIO_FIELD:
        return f"{given!r} is set by the scenario: use {_SCENARIO_FIELD[option.name]}"
    if option.section == "random_number" or option.name == "random":
        return f"{given!r} changes the random numbers (runs would not be reproducible): use sumo.seed"
    if option.type == "FILE" or "output" in option.name or option.name.endswith(".file") or option.name.startswith("save"):
        return f"{given!r} makes SUMO read or write a file outside the run directory; not allowed in extra_args"
    return f"{given!r} is not allowed in extra_args (only options that change the simulation, not its files)"


def check_sumo_args(args: Sequence[str], what: str = "extra_args") -> None:
    """Parse `args` like SUMO does (--name=value, --name value, -x value, bool switches) and raise
    ValueError naming the first option not on the allow-list (options SUMO does not know are left
    to the pre-check, which reports SUMO's own message)."""
    if not args:
        return
    options = sumo_options()
    i = 0
    while i < len(args):
        token = str(args[i])
        i += 1
        if not token.startswith("-") or token in ("-", "--"):
            raise ValueError(f"{what}: {token!r} is a value without an option before it")
        body, eq, value = token.lstrip("-").partition("=")
        names = [body] if token.startswith("--") or len(body) == 1 else list(body)  # -vW: two switches
        for name in names:
            opt = options.get(name)
            if opt is not None and (not opt.allowed or opt.name in _SET_BY_US):
                raise ValueError(f"{what}: {_refuse(opt, token)}")
        opt = options.get(names[-1])
        if opt is None:  # unknown to SUMO: the pre-check gives SUMO's own message; skip its value
            if not eq and i < len(args) and not str(args[i]).startswith("-"):
                i += 1
            continue
        if not eq and i < len(args):
            nxt = str(args[i])
            if opt.type != "BOOL" or nxt.lower() in _BOOL_VALUES:
                if opt.type != "BOOL" and nxt.startswith("--"):
                    raise ValueError(f"{what}: {token!r} needs a value")
                i += 1
        elif not eq and opt.type != "BOOL":
            raise ValueError(f"{what}: {token!r} needs a value")


CONFIG_OWN = {"net-file", "route-files", "additional-files", "begin", "end", "step-length", "seed"}


def check_config_options(options: dict[str, list[str]], cfg: Path) -> None:
    """The options of a .sumocfg: the input files and times the scenario reads, and allowed options."""
    known = sumo_options()
    for name in options:
        opt = known.get(name)
        if opt is None:
            raise InputError(f"{cfg}: <{name}>: SUMO has no option {name!r}")
        if opt.name not in CONFIG_OWN and not opt.allowed:
            raise InputError(f"{cfg}: <{name}>: {_refuse(opt, name).replace('extra_args', 'a scenario config')}")


# -- files --------------------------------------------------------------------------------------

def open_xml(path: Path):
    return gzip.open(path) if path.suffix == ".gz" else open(path, "rb")


def _parse_error(path: Path, what: str, err: Exception) -> InputError:
    if isinstance(err, ET.ParseError):
        line, col = err.position
        return InputError(f"{path}: not a valid {what}: XML error at line {line}, column {col + 1}")
    return InputError(f"{path}: cannot read {what}: {getattr(err, 'strerror', None) or err}")


@dataclass(frozen=True)
class NetInfo:
    lanes: dict[str, int]  # normal edge id -> number of lanes


def read_net(path: Path) -> NetInfo:
    """The edges of a SUMO network after checking what SUMO needs to load it: a <net> root with a
    version, at least one edge, every lane with an id and a shape of two or more points."""
    lanes: dict[str, int] = {}
    root_seen = False
    try:
        with open_xml(path) as fh:
            for event, el in ET.iterparse(fh, events=("start", "end")):
                if event == "start":
                    if not root_seen:
                        root_seen = True
                        if el.tag != "net":
                            raise InputError(f"{path}: not a SUMO network (root element <{el.tag}>, expected <net>)")
                        if not el.get("version"):
                            raise InputError(f"{path}: <net> has no version attribute; rebuild it with netconvert")
                    continue
                if el.tag == "lane":
                    shape = (el.get("shape") or "").split()
                    if not el.get("id") or len(shape) < 2:
                        raise InputError(f"{path}: lane {el.get('id')!r} needs an id and a shape of 2+ points; "
                                         "rebuild the network with netconvert")
                elif el.tag == "edge":
                    n = sum(1 for c in el if c.tag == "lane")
                    if n == 0:
                        raise InputError(f"{path}: edge {el.get('id')!r} has no lanes; rebuild it with netconvert")
                    if el.get("function") != "internal":
                        lanes[el.get("id", "")] = n
                    el.clear()
    except InputError:
        raise
    except (ET.ParseError, OSError, EOFError) as err:
        raise _parse_error(path, "SUMO network", err) from None
    if not lanes:
        raise InputError(f"{path}: the network has no edges")
    return NetInfo(lanes)


# attributes naming a file SUMO writes (detectors, edgeData, saved states...)
_OUTPUT_ATTRS = ("file", "output", "dest")
_READS_FILE = {"rerouter", "variableSpeedSign", "include"}  # `file` = a file it reads


@dataclass(frozen=True)
class DemandInfo:
    vehicles: dict[str, float | None]  # vehicle/trip id -> depart (None when not a number)
    vtypes: set[str]


def read_demand(files: Sequence[Path], what: str = "route file") -> DemandInfo:
    """Vehicle ids (with their depart), vType ids of route/additional files; refuses elements that
    make SUMO write a file (edgeData, detectors... with file=)."""
    vehicles: dict[str, float | None] = {}
    vtypes: set[str] = set()
    for f in files:
        try:
            with open_xml(f) as fh:
                for _, el in ET.iterparse(fh):
                    if el.tag in ("vehicle", "trip"):
                        try:
                            vehicles[el.get("id", "")] = float(el.get("depart", ""))
                        except ValueError:
                            vehicles[el.get("id", "")] = None
                    elif el.tag == "vType":
                        vtypes.add(el.get("id", ""))
                    for attr in _OUTPUT_ATTRS:
                        if el.get(attr) is not None and not (attr == "file" and el.tag in _READS_FILE):
                            raise InputError(f"{f}: <{el.tag} {attr}=...> makes SUMO write a file outside the "
                                             "run directory; remove it (runs write only into their directory)")
                    el.clear()
        except InputError:
            raise
        except (ET.ParseError, OSError, EOFError) as err:
            raise _parse_error(f, what, err) from None
    return DemandInfo(vehicles, vtypes)


# -- the pre-check ------------------------------------------------------------------------------

def precheck(args: Sequence[str], begin: float, source: Path, timeout: float = 120.0) -> None:
    """Start the `sumo` binary with `args` (a scenario's sumo_args, no log) ending at `begin`: it
    parses the options and loads the network and the files, then stops. InputError with SUMO's
    own message when it refuses. Costs about 0.1 s on the shipped scenarios."""
    from vdm_traffic.sumo.adapter import sumo_binary

    cmd = [sumo_binary(), *args, "--end", repr(float(begin))]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=sumo_env(),
                              stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        raise InputError(f"{source}: SUMO did not finish loading the scenario within {timeout:.0f} s") from None
    if proc.returncode != 0:
        errors = [line.removeprefix("Error: ").strip() for line in (proc.stderr or "").splitlines()
                  if line.startswith("Error:") and "Quitting" not in line]
        last = (proc.stderr or "").strip().splitlines()[-1:] or [f"exit code {proc.returncode}"]
        detail = " ".join("; ".join(e.rstrip(".") for e in errors).split()) if errors else last[0]
        raise InputError(f"{source}: SUMO refuses the scenario: {detail}")
