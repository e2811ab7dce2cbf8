"""Scenario files: a pydantic-validated TOML format, paths relative to the file.

Everything that can be checked before SUMO starts is checked here (files, ids, edges,
route connectivity, vehicle parameters), so bad input fails with one line and nothing
written. See docs/scenario-format.md; `vdm-traffic schema scenario` prints the JSON schema.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from vdm_traffic.driver.driver import DriverConfig
from vdm_traffic.errors import InputError, describe_validation_error, read_toml
from vdm_traffic.vehicle.params import VehicleParams, load_params, load_preset, with_overrides


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class SumoSection(_Frozen):
    """How to start SUMO."""

    config: str | None = Field(None, description="a .sumocfg file (relative to the scenario file)")
    net: str | None = Field(None, description="a .net.xml(.gz) file, instead of config")
    routes: list[str] = Field(default_factory=list, description="route files, with net")
    additional: list[str] = Field(default_factory=list, description="additional files")
    step_length: float = Field(0.1, gt=0, le=1.0, description="SUMO step, s")
    begin: float | None = Field(None, description="simulation begin, s (default: the config's, else 0)")
    duration: float = Field(gt=0, description="simulated time to run, s")
    seed: int = Field(42, ge=0, description="SUMO random seed")
    extra_args: list[str] = Field(default_factory=list, description="further sumo command-line arguments")

    @model_validator(mode="after")
    def _one_source(self) -> "SumoSection":
        if (self.config is None) == (self.net is None):
            raise ValueError("give exactly one of config or net")
        if self.config is not None and self.routes:
            raise ValueError("routes go in the config file when config is given")
        if "--random" in self.extra_args:
            raise ValueError("--random makes runs irreproducible; use seed")
        return self


class EgoSpec(_Frozen):
    """One ego: an existing vehicle of the route files (id only), or one inserted here."""

    id: str = Field(min_length=1, description="vehicle id")
    route: list[str] | None = Field(None, min_length=1, description="edges of an inserted ego")
    from_edge: str | None = Field(None, description="inserted ego: first edge (routed to to_edge)")
    to_edge: str | None = Field(None, description="inserted ego: last edge")
    depart: float | None = Field(None, ge=0, description="inserted ego: departure time, s")
    depart_lane: str = Field("best", description="inserted ego: SUMO departLane")
    depart_speed: str = Field("max", description="inserted ego: SUMO departSpeed")
    vtype: str | None = Field(None, description="inserted ego: an existing vType (default: SUMO's, sigma 0)")
    preset: str | None = Field(None, description="vehicle preset (default midsize-sedan)")
    params: str | None = Field(None, description="vehicle parameter TOML file, instead of preset")
    overrides: dict[str, Any] = Field(default_factory=dict, description="vehicle parameter overrides")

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
    grade_filter_time: float = Field(0.5, ge=0, description="low-pass time constant on SUMO's slope, s")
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

    @property
    def end(self) -> float:
        return self.begin + self.spec.sumo.duration

    def config_hash(self) -> str:
        text = json.dumps(self.resolved, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def sumo_args(self, log_file: Path | None = None) -> list[str]:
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
        raise InputError(f"{cfg}: not a valid SUMO config: {err}") from None
    out: dict[str, list[str]] = {}
    for el in root.iter():
        value = el.get("value")
        if value is not None:
            out[el.tag] = [v.strip() for v in value.split(",") if v.strip()]
    return out


def _open_xml(path: Path):
    return gzip.open(path) if path.suffix == ".gz" else open(path, "rb")


def _vehicle_ids(route_files: tuple[Path, ...]) -> set[str]:
    ids: set[str] = set()
    for f in route_files:
        try:
            with _open_xml(f) as fh:
                for _, el in ET.iterparse(fh):
                    if el.tag in ("vehicle", "trip"):
                        ids.add(el.get("id", ""))
                    el.clear()
        except (ET.ParseError, OSError) as err:
            raise InputError(f"{f}: cannot read route file: {err}") from None
    return ids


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


def load_scenario(path: str | Path, duration: float | None = None, mode: str | None = None,
                  patch: Callable[[dict[str, Any]], dict[str, Any]] | None = None) -> Scenario:
    """Read and check a scenario file; `duration` and `mode` override the file's values, `patch`
    may change the raw TOML data before validation (batch runs: seed, vehicle, overrides)."""
    path = Path(path).resolve()
    raw = read_toml(path, "scenario file")
    if duration is not None:
        if not duration > 0:
            raise InputError(f"--duration must be > 0, got {duration}")
        raw.setdefault("sumo", {})["duration"] = duration
    if mode is not None:
        raw.setdefault("driver", {})["mode"] = mode
    if patch is not None:
        raw = patch(raw)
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
        net_file = _file(cbase, nets[0], "net-file", config)
        routes = tuple(_file(cbase, r, "route file", config) for r in cfg.get("route-files", []))
        additional = tuple(_file(cbase, a, "additional file", config) for a in cfg.get("additional-files", []))
        additional += tuple(_file(base, a, "additional file", path) for a in s.additional)
        if begin is None and cfg.get("begin"):
            begin = float(cfg["begin"][0])
    else:
        net_file = _file(base, s.net, "net", path)  # type: ignore[arg-type]
        routes = tuple(_file(base, r, "route file", path) for r in s.routes)
        additional = tuple(_file(base, a, "additional file", path) for a in s.additional)
    begin = 0.0 if begin is None else begin

    known = _vehicle_ids(routes)
    net = None
    egos = []
    for e in spec.ego:
        vehicle = _vehicle_for(e, base, path)
        if e.inserted:
            if e.id in known:
                raise InputError(f"{path}: ego {e.id!r} is inserted but a vehicle with this id is in the route files")
            if e.depart is not None and e.depart < begin:
                raise InputError(f"{path}: ego {e.id!r}: depart {e.depart} is before the begin {begin}")
            if net is None:
                import sumolib

                net = sumolib.net.readNet(str(net_file), withInternal=False, withPrograms=False)
            egos.append(Ego(e, vehicle, _check_route(net, e, path)))
        else:
            if e.id not in known:
                raise InputError(f"{path}: ego {e.id!r} is not a vehicle in the route files "
                                 f"({', '.join(p.name for p in routes) or 'none given'})")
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


def scenario_schema() -> dict[str, Any]:
    return ScenarioSpec.model_json_schema()
