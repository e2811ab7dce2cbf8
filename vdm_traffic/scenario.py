"""Scenario files: a pydantic-validated TOML format, paths relative to the file.

Everything that can be checked before SUMO starts is checked here (files, ids, edges,
route connectivity, vehicle parameters), so bad input fails with one line and nothing
written. See docs/scenario-format.md; `vdm-traffic schema scenario` prints the JSON schema.
"""

from __future__ import annotations

import hashlib
import json
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from vdm_traffic.driver.driver import DriverConfig
from vdm_traffic.errors import InputError, check_finite, describe_validation_error, read_toml
from vdm_traffic.sumo_inputs import (SUMO_OUTPUTS, check_config_options, check_sumo_args, precheck, read_demand,
                                     read_net)
from vdm_traffic.vehicle.params import VehicleParams, load_params, load_preset, preset_names, with_overrides

MAX_TIME = 1e7  # s (115 days): SUMO's times are milliseconds in 64 bits, runs are far shorter
MAX_SEED = 2**31 - 1  # SUMO's --seed is a signed 32-bit int
SUMO_TYPES = {"DEFAULT_VEHTYPE", "DEFAULT_PEDTYPE", "DEFAULT_BIKETYPE", "DEFAULT_CONTAINERTYPE", "DEFAULT_TAXITYPE",
              "DEFAULT_RAILTYPE"}  # vTypes SUMO always knows
DEPART_LANE = r"^(random|free|allowed|best|first|[0-9]+)$"
DEPART_SPEED = r"^(random|max|desired|speedLimit|last|avg|[0-9]+(\.[0-9]*)?)$"


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False)


class SumoSection(_Frozen):
    """How to start SUMO."""

    config: str | None = Field(None, description="a .sumocfg file (relative to the scenario file)")
    net: str | None = Field(None, description="a .net.xml(.gz) file, instead of config")
    routes: list[str] = Field(default_factory=list, description="route files, with net")
    additional: list[str] = Field(default_factory=list, description="additional files")
    step_length: float = Field(0.1, ge=0.001, le=1.0, description="SUMO step, s (SUMO's minimum: 0.001)")
    begin: float | None = Field(None, ge=0, le=MAX_TIME,
                                description="simulation begin, s (default: the config's, else 0)")
    duration: float = Field(gt=0, le=MAX_TIME, description="simulated time to run, s")
    seed: int = Field(42, ge=0, le=MAX_SEED, description="SUMO random seed (0 to 2^31 - 1)")
    extra_args: list[str] = Field(default_factory=list,
                                  description="further sumo command-line arguments: options that change the "
                                              "simulation (no file outputs, no randomness, nothing set here)")

    @model_validator(mode="after")
    def _one_source(self) -> "SumoSection":
        if (self.config is None) == (self.net is None):
            raise ValueError("give exactly one of config or net")
        if self.config is not None and self.routes:
            raise ValueError("routes go in the config file when config is given")
        check_sumo_args(self.extra_args)
        return self


class EgoSpec(_Frozen):
    """One ego: an existing vehicle of the route files (id only), or one inserted here."""

    id: str = Field(min_length=1, description="vehicle id")
    route: list[str] | None = Field(None, min_length=1, description="edges of an inserted ego")
    from_edge: str | None = Field(None, description="inserted ego: first edge (routed to to_edge)")
    to_edge: str | None = Field(None, description="inserted ego: last edge")
    depart: float | None = Field(None, ge=0, le=MAX_TIME, description="inserted ego: departure time, s")
    depart_lane: str = Field("best", pattern=DEPART_LANE,
                             description="inserted ego: SUMO departLane (random, free, allowed, best, first or "
                                         "a lane index)")
    depart_speed: str = Field("max", pattern=DEPART_SPEED,
                              description="inserted ego: SUMO departSpeed (random, max, desired, speedLimit, last, "
                                          "avg or m/s)")
    vtype: str | None = Field(None, description="inserted ego: an existing vType (default: SUMO's, sigma 0)")
    preset: str | None = Field(None, description="vehicle preset (default midsize-sedan)")
    params: str | None = Field(None, description="vehicle parameter TOML file, instead of preset")
    overrides: dict[str, Any] = Field(default_factory=dict, description="vehicle parameter overrides")

    @field_validator("preset")
    @classmethod
    def _known_preset(cls, name: str | None) -> str | None:
        if name is not None and name not in preset_names():
            raise ValueError(f"unknown preset {name!r}; available: {', '.join(preset_names())}")
        return name

    @model_validator(mode="after")
    def _consistent(self) -> "EgoSpec":
        if self.preset is not None and self.params is not None:
            raise ValueError("give preset or params, not both")
        if self.route is not None and (self.from_edge or self.to_edge):
            raise ValueError("give route or from_edge/to_edge, not both")
        if (self.from_edge is None) != (self.to_edge is None):
            raise ValueError("from_edge and to_edge go together")
        inserted = self.inserted
        if inserted and self.depart is None:
            raise ValueError("an inserted ego needs depart")
        if not inserted and (self.depart is not None or self.vtype is not None):
            raise ValueError("depart/vtype only apply to an inserted ego (give route or from_edge/to_edge)")
        return self

    @property
    def inserted(self) -> bool:
        return self.route is not None or self.from_edge is not None


class RoadSection(_Frozen):
    """What SUMO's network does not carry."""

    bank: dict[str, float] = Field(default_factory=dict, description="bank angle per edge id, rad (+ pushes left)")
    friction: dict[str, float] = Field(default_factory=dict, description="tire-road friction per edge id")
    grade_filter_time: float = Field(0.5, ge=0, le=60.0, description="low-pass time constant on SUMO's slope, s")
    max_grade: float = Field(0.35, gt=0, le=1.0, description="clamp on the filtered grade, rad")

    @model_validator(mode="after")
    def _ranges(self) -> "RoadSection":
        for edge, mu in self.friction.items():
            if not 0.0 < mu <= 2.0:
                raise ValueError(f"friction of edge {edge!r} must be in (0, 2], got {mu}")
        for edge, phi in self.bank.items():
            if abs(phi) > 0.5:
                raise ValueError(f"bank of edge {edge!r} is in rad and must be within +-0.5, got {phi}")
        return self


class OutputSection(_Frozen):
    fcd: bool = Field(True, description="write fcd.xml (the egos in SUMO's FCD format)")
    sumo_log: bool = Field(True, description="write SUMO's messages to sumo.log")
    sumo: list[Literal[tuple(SUMO_OUTPUTS)]] = Field(  # type: ignore[valid-type]
        default_factory=list, description="SUMO outputs written as <name>.xml in the run directory: "
                                          + ", ".join(SUMO_OUTPUTS))


class ScenarioSpec(_Frozen):
    """A scenario file."""

    sumo: SumoSection
    ego: list[EgoSpec] = Field(min_length=1)
    driver: DriverConfig = DriverConfig()
    road: RoadSection = RoadSection()
    output: OutputSection = OutputSection()

    @model_validator(mode="after")
    def _unique_egos(self) -> "ScenarioSpec":
        ids = [e.id for e in self.ego]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"duplicate ego id {dup[0]!r}")
        return self


@dataclass(frozen=True)
class Ego:
    spec: EgoSpec
    vehicle: VehicleParams
    edges: tuple[str, ...] | None  # the route of an inserted ego (resolved from from/to)


@dataclass(frozen=True)
class Scenario:
    """A loaded, checked scenario with absolute paths."""

    path: Path
    spec: ScenarioSpec
    config: Path | None
    net: Path
    routes: tuple[Path, ...]
    additional: tuple[Path, ...]
    begin: float
    egos: tuple[Ego, ...]
    resolved: dict[str, Any] = field(default_factory=dict)
    traffic_fcd: Path | None = None  # SUMO also writes all vehicles' FCD here (compare --record-traffic)

    @property
    def end(self) -> float:
        return self.begin + self.spec.sumo.duration

    def config_hash(self) -> str:
        text = json.dumps(self.resolved, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def sumo_args(self, log_file: Path | None = None, out_dir: Path | None = None) -> list[str]:
        """sumo's arguments; with `out_dir`, the [output] sumo files are written there."""
        s = self.spec.sumo
        args = ["-c", str(self.config)] if self.config else ["-n", str(self.net)]
        if not self.config:
            if self.routes:
                args += ["-r", ",".join(str(p) for p in self.routes)]
            if self.additional:
                args += ["-a", ",".join(str(p) for p in self.additional)]
        elif s.additional:
            args += ["-a", ",".join(str(p) for p in self.additional)]
        args += ["--step-length", repr(s.step_length), "--seed", str(s.seed), "--begin", repr(self.begin),
                 "--collision.action", "warn", "--collision.check-junctions", "true", "--no-step-log", "true"]
        if log_file is not None:
            args += ["--log", str(log_file)]
        if self.traffic_fcd is not None:
            args += ["--fcd-output", str(self.traffic_fcd)]
        for name in self.spec.output.sumo if out_dir is not None else ():
            args += [SUMO_OUTPUTS[name], str(Path(out_dir) / f"{name}.xml")]
        return args + list(s.extra_args)


def _file(base: Path, name: str, what: str, source: Path) -> Path:
    p = (base / name).resolve()
    if not p.is_file():
        raise InputError(f"{source}: {what} {name!r} not found ({p})")
    return p


def _read_sumocfg(cfg: Path) -> dict[str, list[str]]:
    try:
        root = ET.parse(cfg).getroot()
    except ET.ParseError as err:
        line, col = err.position
        raise InputError(f"{cfg}: not a valid SUMO config: XML error at line {line}, column {col + 1}") from None
    except OSError as err:
        raise InputError(f"{cfg}: cannot read the SUMO config: {err.strerror}") from None
    out: dict[str, list[str]] = {}
    for el in root.iter():
        value = el.get("value")
        if value is not None:
            out[el.tag] = [v.strip() for v in value.split(",") if v.strip()]
    check_config_options(out, cfg)
    return out


def _config_time(cfg: dict[str, list[str]], name: str, config: Path) -> float | None:
    if not cfg.get(name):
        return None
    text = cfg[name][0]
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{config}: <{name} value={text!r}>: expected a time in seconds (a number)") from None
    if not (math.isfinite(value) and 0 <= value <= MAX_TIME):
        raise InputError(f"{config}: <{name} value={text!r}>: must be a finite time in [0, {MAX_TIME:g}] s")
    return value


def _check_route(net: Any, ego: EgoSpec, source: Path) -> tuple[str, ...]:
    def edge(eid: str):
        if not net.hasEdge(eid):
            raise InputError(f"{source}: ego {ego.id!r}: edge {eid!r} is not in the network")
        return net.getEdge(eid)

    if ego.route is not None:
        edges = [edge(e) for e in ego.route]
        for a, b in zip(edges, edges[1:]):
            if b not in a.getOutgoing():
                raise InputError(f"{source}: ego {ego.id!r}: route is disconnected: no connection from "
                                 f"{a.getID()!r} to {b.getID()!r}")
        return tuple(ego.route)
    path, _ = net.getShortestPath(edge(ego.from_edge), edge(ego.to_edge))
    if not path:
        raise InputError(f"{source}: ego {ego.id!r}: no route from {ego.from_edge!r} to {ego.to_edge!r}")
    return tuple(e.getID() for e in path)


def _vehicle_for(ego: EgoSpec, base: Path, source: Path) -> VehicleParams:
    if ego.params is not None:
        params = load_params(_file(base, ego.params, f"ego {ego.id!r} params file", source))
    else:
        params = load_preset(ego.preset or "midsize-sedan")
    return with_overrides(params, ego.overrides, source=f"{source}: ego {ego.id!r} overrides")


def _read_raw(path: Path) -> dict[str, Any]:
    if path.suffix in (".sumocfg", ".xml", ".gz"):
        raise InputError(f"{path}: is a SUMO file, not a scenario file; a scenario file is TOML naming it: "
                         f"[sumo] config = \"{path.name}\", duration = ... and [[ego]] id = ... "
                         "(see docs/scenario-format.md)")
    return read_toml(path, "scenario file")


def load_scenario(path: str | Path, duration: float | None = None, mode: str | None = None,
                  patch: Callable[[dict[str, Any]], dict[str, Any]] | None = None, seed: int | None = None) -> Scenario:
    """Read and check a scenario file; `duration`, `mode` and `seed` override the file's values, `patch`
    may change the raw TOML data before validation (batch runs: seed, vehicle, overrides)."""
    path = Path(path).resolve()
    raw = _read_raw(path)
    if duration is not None:
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and 0 < duration <= MAX_TIME):
            raise InputError(f"--duration must be a finite number of seconds in (0, {MAX_TIME:g}], got {duration}")
        raw.setdefault("sumo", {})["duration"] = duration
    if mode is not None:
        raw.setdefault("driver", {})["mode"] = mode
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
            raise InputError(f"--seed must be an integer in [0, {MAX_SEED}], got {seed}")
        raw.setdefault("sumo", {})["seed"] = seed
    if patch is not None:
        raw = patch(raw)
    check_finite(raw, str(path))
    try:
        spec = ScenarioSpec.model_validate(raw)
    except ValidationError as err:
        raise InputError(describe_validation_error(str(path), err)) from None

    base = path.parent
    s = spec.sumo
    config = _file(base, s.config, "SUMO config", path) if s.config else None
    begin = s.begin
    if config is not None:
        cfg = _read_sumocfg(config)
        cbase = config.parent
        nets = cfg.get("net-file", [])
        if not nets:
            raise InputError(f"{config}: no net-file in the SUMO config")
        if len(nets) > 1:
            raise InputError(f"{config}: net-file names {len(nets)} files; SUMO loads one network")
        net_file = _file(cbase, nets[0], "net-file", config)
        routes = tuple(_file(cbase, r, "route file", config) for r in cfg.get("route-files", []))
        additional = tuple(_file(cbase, a, "additional file", config) for a in cfg.get("additional-files", []))
        additional += tuple(_file(base, a, "additional file", path) for a in s.additional)
        cfg_begin = _config_time(cfg, "begin", config)
        begin = cfg_begin if begin is None else begin
    else:
        net_file = _file(base, s.net, "net", path)  # type: ignore[arg-type]
        routes = tuple(_file(base, r, "route file", path) for r in s.routes)
        additional = tuple(_file(base, a, "additional file", path) for a in s.additional)
    begin = 0.0 if begin is None else begin
    end = begin + s.duration

    net_info = read_net(net_file)
    for table in ("bank", "friction"):
        for edge in getattr(spec.road, table):
            if edge not in net_info.lanes:
                raise InputError(f"{path}: road.{table}: edge {edge!r} is not in the network {net_file.name}")
    demand = read_demand(routes)
    types = read_demand(additional, "additional file").vtypes | demand.vtypes | SUMO_TYPES
    known = demand.vehicles
    net = None
    egos = []
    for e in spec.ego:
        vehicle = _vehicle_for(e, base, path)
        if e.inserted:
            if e.id in known:
                raise InputError(f"{path}: ego {e.id!r} is inserted but a vehicle with this id is in the route files")
            if e.depart is not None and e.depart < begin:
                raise InputError(f"{path}: ego {e.id!r}: depart {e.depart} is before the begin {begin}")
            if e.depart is not None and e.depart >= end:
                raise InputError(f"{path}: ego {e.id!r}: depart {e.depart} s is not before the end of the run "
                                 f"({end:g} s = begin + duration); depart earlier or run longer")
            if e.vtype is not None and e.vtype not in types:
                raise InputError(f"{path}: ego {e.id!r}: vtype {e.vtype!r} is not defined in the route or "
                                 f"additional files (known: {', '.join(sorted(types - SUMO_TYPES)) or 'none'})")
            if net is None:
                import sumolib

                net = sumolib.net.readNet(str(net_file), withInternal=False, withPrograms=False)
            edges = _check_route(net, e, path)
            if e.depart_lane.isdigit() and int(e.depart_lane) >= net_info.lanes[edges[0]]:
                raise InputError(f"{path}: ego {e.id!r}: depart_lane {e.depart_lane} does not exist: edge "
                                 f"{edges[0]!r} has {net_info.lanes[edges[0]]} lane(s), numbered from 0")
            egos.append(Ego(e, vehicle, edges))
        else:
            if e.id not in known:
                raise InputError(f"{path}: ego {e.id!r} is not a vehicle in the route files "
                                 f"({', '.join(p.name for p in routes) or 'none given'})")
            depart = known[e.id]
            if depart is not None and depart < begin:
                raise InputError(f"{path}: ego {e.id!r} departs at {depart:g} s, before the begin {begin:g} s "
                                 "(SUMO drops it); begin earlier")
            if depart is not None and depart >= end:
                raise InputError(f"{path}: ego {e.id!r} departs at {depart:g} s, not before the end of the run "
                                 f"({end:g} s = begin + duration); run longer")
            egos.append(Ego(e, vehicle, None))

    resolved = {
        "scenario": str(path),
        "sumo": {**spec.sumo.model_dump(), "begin": begin, "config": str(config) if config else None,
                 "net": str(net_file), "routes": [str(r) for r in routes], "additional": [str(a) for a in additional]},
        "ego": [{**e.spec.model_dump(), "route": list(e.edges) if e.edges else None, "vehicle": e.vehicle.resolved()}
                for e in egos],
        "driver": spec.driver.model_dump(),
        "road": spec.road.model_dump(),
        "output": spec.output.model_dump(),
    }
    return Scenario(path, spec, config, net_file, routes, additional, begin, tuple(egos), resolved)


def check_with_sumo(scenario: Scenario) -> None:
    """What only SUMO can judge (its options, its reading of the files): start the `sumo` binary
    with the scenario's arguments, stopping right after loading. InputError with SUMO's message."""
    precheck(scenario.sumo_args(), scenario.begin, scenario.path)


def scenario_schema() -> dict[str, Any]:
    return ScenarioSpec.model_json_schema()
