"""The matrix file: its schema (MatrixSpec), its expansion into runs (RunSpec, load_matrix) and
the patch that turns a scenario file into one run's scenario (apply_patch). See docs/batch.md."""

from __future__ import annotations

import difflib
import functools
import hashlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from vdm_traffic.batch.results import COORDINATE_COLUMNS
from vdm_traffic.errors import InputError, check_finite, describe_validation_error, read_toml

# scenario fields swept by other matrix tables (or not sweepable): [fields] may not set them
_RESERVED_FIELDS = ("ego", "driver", "sumo.seed")


# -- the matrix file ---------------------------------------------------------------------------
_Values = Annotated[list[Any], Field(min_length=1)]


class MatrixSpec(BaseModel):
    """A matrix file (TOML, paths relative to it). Every list is crossed with every other."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False)

    scenarios: list[str] = Field(min_length=1, description="scenario files")
    vehicles: list[str] = Field(["midsize-sedan"], min_length=1,
                                description="vehicle preset names or vehicle parameter .toml files (all egos)")
    seeds: list[Annotated[int, Field(ge=0, le=2**31 - 1)]] = Field([42], min_length=1,
                                                                   description="SUMO seeds (0 to 2^31 - 1)")
    modes: list[Literal["dynamic", "kinematic"]] = Field(["dynamic"], min_length=1, description="driver modes")
    overrides: dict[str, _Values] = Field(default_factory=dict,
                                          description="vehicle parameter -> values (all egos), each key crossed")
    driver: dict[str, _Values] = Field(default_factory=dict,
                                       description="driver field -> values ('lateral.k' for gains), each key crossed")
    fields: dict[str, _Values] = Field(default_factory=dict,
                                       description="other scenario field by dotted path ('road.max_grade') -> values")
    duration: float | None = Field(None, gt=0, le=1e7, description="simulated time of every run, s (default: the scenario's)")
    timeout: float = Field(600.0, gt=0, le=1e6, description="wall-clock limit per run, s")

    @model_validator(mode="after")
    def _no_duplicates(self) -> "MatrixSpec":
        lists: dict[str, list] = {"scenarios": self.scenarios, "vehicles": self.vehicles, "seeds": self.seeds,
                                  "modes": self.modes}
        for table in ("overrides", "driver", "fields"):
            lists.update({f"{table}.{k}": v for k, v in getattr(self, table).items()})
        for name, values in lists.items():
            seen: list[str] = []
            for v in values:
                key = json.dumps(v, sort_keys=True, default=str)
                if key in seen:
                    raise ValueError(f"{name}: duplicate value {v!r}; give each value once")
                seen.append(key)
        return self


@dataclass(frozen=True)
class RunSpec:
    """One run of the matrix: its coordinates (as written in the matrix) and what to patch."""

    run_id: str
    coordinates: dict[str, Any]
    scenario: str  # absolute path of the scenario file
    vehicle: tuple[str, str]  # ("preset", name) or ("params", absolute path)
    seed: int
    mode: str
    overrides: dict[str, Any]
    driver: dict[str, Any]
    fields: dict[str, Any]
    duration: float | None
    timeout: float
    egos: tuple[str, ...]

    def task(self) -> dict[str, Any]:
        """What a worker needs (plain data: picklable, and the same for Ray)."""
        return {"run_id": self.run_id, "coordinates": self.coordinates, "scenario": self.scenario,
                "vehicle": list(self.vehicle), "seed": self.seed, "mode": self.mode, "overrides": self.overrides,
                "driver": self.driver, "fields": self.fields, "duration": self.duration, "egos": list(self.egos)}


def _set_dotted(data: dict[str, Any], dotted: str, value: Any) -> None:
    *parents, last = dotted.split(".")
    for p in parents:
        child = data.get(p)
        if not isinstance(child, dict):
            child = data[p] = {}
        data = child
    data[last] = value


def apply_patch(raw: dict[str, Any], task: dict[str, Any]) -> dict[str, Any]:
    """The scenario TOML data of one run: seed, mode, vehicle and overrides of every ego, driver and fields."""
    raw.setdefault("sumo", {})["seed"] = task["seed"]
    raw.setdefault("driver", {})["mode"] = task["mode"]
    kind, value = task["vehicle"]
    egos = raw.get("ego")
    if isinstance(egos, list):
        for ego in egos:
            if not isinstance(ego, dict):
                continue
            ego.pop("preset", None)
            ego.pop("params", None)
            ego[kind] = value
            if task["overrides"]:
                ego["overrides"] = {**(ego.get("overrides") or {}), **task["overrides"]}
    for key, value in task["driver"].items():
        _set_dotted(raw["driver"], key, value)
    for key, value in task["fields"].items():
        _set_dotted(raw, key, value)
    return raw


def load_run_scenario(task: dict[str, Any]):
    """The Scenario of one run (a task of RunSpec.task(), or the same keys)."""
    from vdm_traffic.scenario import load_scenario

    return load_scenario(task["scenario"], duration=task["duration"], patch=functools.partial(apply_patch, task=task))


def _run_id(config_hash: str, coordinates: dict[str, Any]) -> str:
    text = json.dumps({"config": config_hash, "coordinates": coordinates}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _check_keys(source: str, table: str, keys, model: type[BaseModel], forbidden: tuple[str, ...] = ()) -> None:
    for key in keys:
        parts = key.split(".")
        if table == "overrides" and len(parts) > 1:  # vehicle parameters are set whole
            parts = [key]
        m: Any = model
        for i, part in enumerate(parts):
            fields = getattr(m, "model_fields", None)
            if fields is None or part not in fields or ".".join(parts[: i + 1]) in forbidden:
                what = "a vehicle parameter" if table == "overrides" else "a driver field"
                close = difflib.get_close_matches(part, list(fields or ()), n=1, cutoff=0.6)
                raise InputError(f"{source}: {table}: {key!r} is not {what}"
                                 + (" (use modes)" if key == "mode" else f" (did you mean {close[0]!r}?)" if close
                                    else ""))
            m = fields[part].annotation


def load_matrix(path: str | Path) -> tuple[MatrixSpec, list[RunSpec]]:
    """Read and check a matrix file and every run it makes (each resolved scenario is loaded).
    Raises InputError (one line) on any problem; writes nothing."""
    from vdm_traffic.driver.driver import DriverConfig
    from vdm_traffic.vehicle.params import VehicleParams, load_params, load_preset, names_a_file

    path = Path(path)
    source = str(path)
    raw = read_toml(path, "matrix file")
    check_finite(raw, source)
    try:
        spec = MatrixSpec.model_validate(raw)
    except ValidationError as err:
        raise InputError(describe_validation_error(source, err)) from None
    base = path.resolve().parent

    scenarios = []
    for s in spec.scenarios:
        p = (base / s).resolve()
        if not p.is_file():
            raise InputError(f"{source}: scenarios: {s!r} not found ({p})")
        scenarios.append((s, str(p)))
    vehicles = []
    for v in spec.vehicles:
        if names_a_file(v):
            p = (base / v).resolve()
            if not p.is_file():
                raise InputError(f"{source}: vehicles: parameter file {v!r} not found ({p})")
            try:
                load_params(p)
            except InputError as err:
                raise InputError(f"{source}: vehicles: {err}") from None
            vehicles.append((v, ("params", str(p))))
        else:
            try:
                load_preset(v)
            except InputError as err:
                raise InputError(f"{source}: vehicles: {err}") from None
            vehicles.append((v, ("preset", v)))
    _check_keys(source, "overrides", spec.overrides, VehicleParams, forbidden=("name",))
    _check_keys(source, "driver", spec.driver, DriverConfig, forbidden=("mode",))
    for key in spec.fields:
        if not all(key.split(".")) or "." not in key:
            raise InputError(f"{source}: fields: {key!r} is not a dotted scenario field like 'road.max_grade'")
        if any(key == r or key.startswith(r + ".") for r in _RESERVED_FIELDS):
            raise InputError(f"{source}: fields: {key!r} is set by the matrix's own tables "
                             "(vehicles, overrides, driver, seeds)")

    o_keys, d_keys, f_keys = list(spec.overrides), list(spec.driver), list(spec.fields)
    runs: list[RunSpec] = []
    seen: dict[str, dict] = {}  # resolved configuration hash -> coordinates: one run per configuration
    for (s_name, s_path), (v_name, vehicle), seed, mode, o_vals, d_vals, f_vals in itertools.product(
            scenarios, vehicles, spec.seeds, spec.modes, itertools.product(*spec.overrides.values()),
            itertools.product(*spec.driver.values()), itertools.product(*spec.fields.values())):
        coords: dict[str, Any] = dict(zip(COORDINATE_COLUMNS, (s_name, v_name, seed, mode)))
        coords.update(zip(o_keys, o_vals))
        coords.update({f"driver.{k}": v for k, v in zip(d_keys, d_vals)})
        coords.update(zip(f_keys, f_vals))
        task = {"scenario": s_path, "vehicle": list(vehicle), "seed": seed, "mode": mode,
                "overrides": dict(zip(o_keys, o_vals)), "driver": dict(zip(d_keys, d_vals)),
                "fields": dict(zip(f_keys, f_vals)), "duration": spec.duration}
        try:
            scn = load_run_scenario(task)
        except InputError as err:
            where = ", ".join(f"{k}={v}" for k, v in coords.items())
            raise InputError(f"{source}: run ({where}): {err}") from None
        config = scn.config_hash()
        if config in seen:  # e.g. one scenario named by two paths
            raise InputError(f"{source}: two matrix entries make the same run ({seen[config]} and {coords})")
        seen[config] = coords
        run_id = _run_id(config, coords)
        runs.append(RunSpec(run_id, coords, s_path, vehicle, seed, mode, task["overrides"], task["driver"],
                            task["fields"], spec.duration, spec.timeout, tuple(e.spec.id for e in scn.egos)))
    return spec, runs


def check_runs_with_sumo(source: str | Path, runs: list[RunSpec]) -> None:
    """Start SUMO's pre-check (vdm_traffic.scenario.check_with_sumo) once per distinct SUMO setup of
    the runs (scenario file and [fields]; seeds, vehicles, modes and driver do not change what SUMO
    loads). InputError naming the run on the first refusal."""
    from vdm_traffic.scenario import check_with_sumo

    done: set[str] = set()
    for run in runs:
        key = json.dumps([run.scenario, run.fields, run.duration], sort_keys=True, default=str)
        if key in done:
            continue
        done.add(key)
        try:
            check_with_sumo(load_run_scenario(run.task()))
        except InputError as err:
            where = ", ".join(f"{k}={v}" for k, v in run.coordinates.items())
            raise InputError(f"{source}: run ({where}): {err}") from None
