"""Vehicle parameters: the public TOML format, its validation, presets and overrides.

All quantities SI unless the field says otherwise (engine speeds are in rpm in the file
because that is how torque curves are published; the model converts to rad/s).
"""

from __future__ import annotations

import os

import math
from vdm_traffic._toml import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Literal, Mapping, NamedTuple

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from vdm_traffic.errors import InputError, describe_validation_error, read_toml
from vdm_traffic.vehicle.tire_params import PacejkaCoefficients, check_friction_consistency, \
    magic_formula_linear_range

GRAVITY = 9.80665  # m/s^2, standard gravity (state.GRAVITY is this one)

RPM_TO_RAD_S = 2.0 * math.pi / 60.0


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False)


# physical ranges [low, high] of the numeric fields (SI; rpm): outside them it is not a road vehicle
# the model can drive (also refuses values that make the integration blow up, e.g. inertia_z 1e-12)
PHYSICAL_RANGES = {
    "mass": (50.0, 1e5), "inertia_z": (10.0, 1e7), "lf": (0.1, 10.0), "lr": (0.1, 10.0), "length": (0.5, 30.0),
    "width": (0.3, 5.0), "height": (0.3, 6.0), "front_overhang": (0.0, 5.0), "wheel_radius": (0.1, 2.0),
    "brake_torque": (10.0, 1e6), "drag_coefficient": (0.0, 3.0), "frontal_area": (0.05, 30.0),
    "cornering_stiffness_front": (1e3, 1e7), "cornering_stiffness_rear": (1e3, 1e7), "final_drive": (0.1, 50.0),
    "idle_rpm": (0.0, 5000.0), "max_rpm": (500.0, 50000.0), "air_density": (0.1, 3.0),
    "upshift_rpm": (1.0, 50000.0), "downshift_rpm": (1.0, 50000.0), "low_speed_blend": (0.01, 20.0),
    "low_speed_blend_width": (0.01, 20.0), "kinematic_relaxation_time": (1e-3, 10.0),
    "gear_ratios": (0.05, 30.0), "torque": (0.0, 1e5), "rpm": (0.0, 50000.0), "cog_height": (0.1, 3.0),
    "track_width": (0.3, 5.0),
}
COG_HEIGHT_SHARE = 0.38  # default h / overall height (sedans 0.50-0.58 m at 1.40-1.50 m height: 0.35-0.40)
TRACK_SHARE = 0.85  # default track / overall width (1.57 m at 1.85 m for a mid-size sedan)


def _check_ranges(model: BaseModel, names) -> None:
    for name in names:
        value = getattr(model, name, None)
        for v in value if isinstance(value, list) else [] if value is None else [value]:
            low, high = PHYSICAL_RANGES[name]
            if not low <= v <= high:
                raise ValueError(f"{name} = {v:g} is outside the physical range [{low:g}, {high:g}]")


class TorqueCurve(_Frozen):
    """An engine torque over engine speed (the full-load curve, or the closed-throttle drag): a table
    of points or a quadratic in engine speed.

    Table: ``rpm`` strictly increasing, ``torque`` in N m, linear in between, held
    constant outside. Quadratic: ``poly = [T0, T1, T2]`` with
    T_e(omega) = T0 + T1 omega + T2 omega^2, omega in rad/s (the design note's form).
    """

    rpm: list[float] | None = Field(None, description="engine speed points, rpm")
    torque: list[float] | None = Field(None, description="torque at those points, N m")
    poly: list[float] | None = Field(None, description="[T0, T1, T2]: N m, N m s/rad, N m s^2/rad^2")

    @model_validator(mode="after")
    def _one_form(self) -> "TorqueCurve":
        if self.poly is not None:
            if self.rpm is not None or self.torque is not None:
                raise ValueError("give either rpm/torque or poly, not both")
            if not 1 <= len(self.poly) <= 3:
                raise ValueError("poly needs 1 to 3 coefficients [T0, T1, T2]")
            return self
        if self.rpm is None or self.torque is None:
            raise ValueError("needs rpm and torque lists (or poly)")
        if len(self.rpm) < 2:
            raise ValueError("needs at least 2 points")
        if len(self.rpm) != len(self.torque):
            raise ValueError(f"rpm has {len(self.rpm)} points but torque has {len(self.torque)}")
        if any(b <= a for a, b in zip(self.rpm, self.rpm[1:])):
            raise ValueError("rpm must be strictly increasing")
        if any(t < 0 for t in self.torque) or any(r < 0 for r in self.rpm):
            raise ValueError("rpm and torque must be >= 0")
        _check_ranges(self, ("rpm", "torque"))
        return self

    def at_rad_s(self, omega: float) -> float:
        """Full-load torque [N m] at engine speed omega [rad/s] (reference evaluation)."""
        if self.poly is not None:
            c = list(self.poly) + [0.0] * (3 - len(self.poly))
            return c[0] + c[1] * omega + c[2] * omega * omega
        ws = [r * RPM_TO_RAD_S for r in self.rpm]  # type: ignore[union-attr]
        ts = self.torque  # type: ignore[assignment]
        if omega <= ws[0]:
            return ts[0]
        for (w0, t0), (w1, t1) in zip(zip(ws, ts), zip(ws[1:], ts[1:])):
            if omega <= w1:
                return t0 + (t1 - t0) * (omega - w0) / (w1 - w0)
        return ts[-1]


class ShiftSchedule(NamedTuple):
    """The automatic gearbox's schedule (rpm; throttles dimensionless), as `VehicleParams` fields."""

    upshift_rpm_light: float
    upshift_rpm: float
    downshift_rpm_light: float
    downshift_rpm: float
    shift_load_throttle: float
    kickdown_throttle: float


def _check_schedule(s: ShiftSchedule, idle: float, max_rpm: float, step: float) -> None:
    """Ordered thresholds, and hysteresis wider than the largest ratio step at both ends of the
    throttle range: after a shift at a held throttle the other threshold is out of reach (no hunting)."""
    if not idle <= s.downshift_rpm_light <= s.downshift_rpm:
        raise ValueError(f"need idle_rpm <= downshift_rpm_light ({s.downshift_rpm_light:.0f}) <= downshift_rpm "
                         f"({s.downshift_rpm:.0f})")
    if not s.upshift_rpm_light <= s.upshift_rpm <= max_rpm:
        raise ValueError(f"need upshift_rpm_light ({s.upshift_rpm_light:.0f}) <= upshift_rpm ({s.upshift_rpm:.0f}) "
                         f"<= max_rpm")
    for load, down, up in (("light", s.downshift_rpm_light, s.upshift_rpm_light), ("full", s.downshift_rpm, s.upshift_rpm)):
        if down * step >= up:
            suffix = "_light" if load == "light" else ""
            raise ValueError(
                f"downshift_rpm{suffix} ({down:.0f}) x largest ratio step ({step:.2f}) must stay below "
                f"upshift_rpm{suffix} ({up:.0f}), else the gearbox hunts")
    if s.kickdown_throttle < s.shift_load_throttle:
        raise ValueError(f"kickdown_throttle ({s.kickdown_throttle}) must be >= shift_load_throttle "
                         f"({s.shift_load_throttle}): a kickdown below full-load upshifts could hunt")


class VehicleParams(_Frozen):
    """One vehicle. Field names are the public TOML format (see docs/vehicle-model.md)."""

    name: str = Field(description="preset or vehicle name")
    mass: float = Field(gt=0, description="kg")
    inertia_z: float = Field(gt=0, description="yaw moment of inertia, kg m^2")
    lf: float = Field(gt=0, description="CoG to front axle, m")
    lr: float = Field(gt=0, description="CoG to rear axle, m")
    length: float = Field(gt=0, description="overall length L_x, m")
    width: float = Field(gt=0, description="overall width L_y, m")
    height: float = Field(gt=0, description="overall height L_z, m")
    front_overhang: float = Field(ge=0, description="front axle to front bumper, m")
    wheel_radius: float = Field(gt=0, description="dynamic rolling radius r_w, m")
    max_steer_angle: float = Field(gt=0, le=1.2, description="road-wheel angle at steer = 1 (C_delta), rad")
    brake_torque: float = Field(gt=0, description="total brake torque at full brake, N m")
    drag_coefficient: float = Field(ge=0, description="C_d, dimensionless")
    frontal_area: float | None = Field(None, gt=0, description="m^2; default 0.8 * width * height")
    cornering_stiffness_front: float = Field(gt=0, description="C_af, per tire, N/rad")
    cornering_stiffness_rear: float = Field(gt=0, description="C_ar, per tire, N/rad")
    friction_coefficient: float = Field(gt=0, le=2.0, description="tire-road friction mu")
    rolling_resistance: float = Field(ge=0, le=0.1, description="rolling-resistance coefficient f_r")
    drivetrain_efficiency: float = Field(gt=0, le=1.0, description="eta, engine to wheels")
    gear_ratios: list[float] = Field(min_length=1, description="gearbox ratios, first to top; one entry = single ratio")
    final_drive: float = Field(gt=0, description="final drive ratio")
    idle_rpm: float = Field(ge=0, description="engine idle speed, rpm; below it the clutch slips (0 for an electric motor)")
    max_rpm: float = Field(gt=0, description="engine speed limit, rpm (fuel cut above)")
    torque_curve: TorqueCurve = Field(description="full-load engine torque")
    engine_drag: TorqueCurve | None = Field(
        None, description="closed-throttle (fuel cut) torque the engine takes from the driveline, N m over rpm, the "
        "same forms as torque_curve (engine braking; docs/vehicle-model.md, Engine); default none: with the throttle "
        "closed the driveline is disengaged")
    air_density: float = Field(1.225, gt=0, description="rho, kg/m^3")
    upshift_rpm: float | None = Field(
        None, gt=0, description="automatic upshift above this rpm at full load (throttle >= shift_load_throttle), "
        "rpm; default 0.92 * max_rpm")
    downshift_rpm: float | None = Field(
        None, gt=0, description="kickdown: at full throttle, while the car loses speed, downshift below this rpm; "
        "default 0.8 * upshift_rpm / largest ratio step, at least idle_rpm")
    upshift_rpm_light: float | None = Field(
        None, gt=0, description="economy upshift rpm at light throttle (-> 0), rpm; default idle_rpm + 0.25 * "
        "(max_rpm - idle_rpm), at most upshift_rpm")
    downshift_rpm_light: float | None = Field(
        None, gt=0, description="downshift below this rpm (the lugging limit), rpm; default "
        "0.8 * upshift_rpm_light / largest ratio step, at least idle_rpm, at most downshift_rpm")
    shift_load_throttle: float = Field(
        0.5, gt=0, le=1, description="throttle from which upshifts are at upshift_rpm; below it the upshift rpm falls "
        "with (throttle / shift_load_throttle)^2 to upshift_rpm_light, dimensionless")
    kickdown_throttle: float = Field(
        0.9, ge=0, lt=1, description="above this throttle, while the car loses speed, the downshift rpm rises "
        "linearly from downshift_rpm_light to downshift_rpm at full throttle (kickdown), dimensionless")
    tire_model: Literal["linear", "saturating", "fiala", "pacejka"] = Field(
        "linear",
        description="linear: the design note's linear tires; saturating: axle forces capped at mu F_z "
        "(friction circle with the longitudinal force); fiala: brush model from the cornering stiffness and mu; "
        "pacejka: Magic Formula 5.2 from the [pacejka] table (both with load transfer and combined slip)",
    )
    cog_height: float | None = Field(
        None, gt=0, description="centre of gravity above ground, m (load transfer of fiala/pacejka); "
        "default 0.38 * height")
    pacejka: PacejkaCoefficients | None = Field(None, description="MF 5.2 coefficients (tire_model = pacejka)")
    steering: Literal["parallel", "ackermann"] = Field(
        "parallel", description="parallel: both road wheels at delta; ackermann: inner/outer angles pointing at "
        "the turn centre, the bicycle uses their mean")
    track_width: float | None = Field(None, gt=0, description="front track, m (ackermann); default 0.85 * width")
    low_speed_blend: float = Field(1.5, gt=0, description="speed of the 50/50 dynamic-kinematic blend, m/s")
    low_speed_blend_width: float = Field(0.5, gt=0, description="width of the tanh blend, m/s")
    kinematic_relaxation_time: float = Field(
        0.05, gt=0, description="time constant pulling v_y, r to the kinematic values at low speed, s"
    )

    @model_validator(mode="after")
    def _geometry_and_powertrain(self) -> "VehicleParams":
        _check_ranges(self, [n for n in PHYSICAL_RANGES if n in VehicleParams.model_fields])
        peak = max(self.torque_curve.at_rad_s(r * RPM_TO_RAD_S) for r in range(0, int(self.max_rpm) + 100, 100))
        if not 0 < peak <= PHYSICAL_RANGES["torque"][1]:
            raise ValueError(f"torque_curve: peak torque {peak:g} N m over 0..max_rpm must be in "
                             f"(0, {PHYSICAL_RANGES['torque'][1]:g}]")
        if self.lf + self.lr + self.front_overhang > self.length:
            raise ValueError(
                f"lf + lr + front_overhang = {self.lf + self.lr + self.front_overhang:.3f} m exceeds length = {self.length} m"
            )
        if self.max_rpm <= self.idle_rpm:
            raise ValueError(f"max_rpm ({self.max_rpm}) must exceed idle_rpm ({self.idle_rpm})")
        if any(g <= 0 for g in self.gear_ratios):
            raise ValueError("gear_ratios must be > 0")
        if any(b >= a for a, b in zip(self.gear_ratios, self.gear_ratios[1:])):
            raise ValueError("gear_ratios must be strictly decreasing (first gear first)")
        _check_schedule(self.shift_schedule(), self.idle_rpm, self.max_rpm, self.ratio_step())
        if self.tire_model == "pacejka" and self.pacejka is None:
            raise ValueError("tire_model = \"pacejka\" needs a [pacejka] table of Magic Formula coefficients")
        if self.track_width_m > self.width:
            raise ValueError(f"track_width ({self.track_width_m:g} m) exceeds width ({self.width:g} m)")
        return self

    @property
    def cog_height_m(self) -> float:
        """h [m]: as given, else COG_HEIGHT_SHARE x height (a documented estimate)."""
        return self.cog_height if self.cog_height is not None else COG_HEIGHT_SHARE * self.height

    @property
    def track_width_m(self) -> float:
        """w [m]: as given, else TRACK_SHARE x width."""
        return self.track_width if self.track_width is not None else TRACK_SHARE * self.width

    def static_tire_loads(self) -> tuple[float, float]:
        """Static load of one front and one rear tire on the flat, N: m g l_r / (2 L), m g l_f / (2 L)."""
        w = 0.5 * self.mass * GRAVITY / (self.lf + self.lr)
        return w * self.lr, w * self.lf

    @property
    def area(self) -> float:
        """Frontal area A [m^2]: as given, else 0.8 L_y L_z (design note)."""
        return self.frontal_area if self.frontal_area is not None else 0.8 * self.width * self.height

    def ratio_step(self) -> float:
        """The largest ratio between consecutive gears (1 for a single ratio)."""
        return max((a / b for a, b in zip(self.gear_ratios, self.gear_ratios[1:])), default=1.0)

    def shift_schedule(self) -> ShiftSchedule:
        """The automatic's schedule, defaults filled in (see the field descriptions)."""
        step, idle = self.ratio_step(), self.idle_rpm
        up = self.upshift_rpm if self.upshift_rpm is not None else 0.92 * self.max_rpm
        up_light = self.upshift_rpm_light
        if up_light is None:
            up_light = min(up, idle + 0.25 * (self.max_rpm - idle))
        down = self.downshift_rpm if self.downshift_rpm is not None else max(idle, 0.8 * up / step)
        down_light = self.downshift_rpm_light
        if down_light is None:
            down_light = min(down, max(idle, 0.8 * up_light / step))
        return ShiftSchedule(up_light, up, down_light, down, self.shift_load_throttle, self.kickdown_throttle)

    def resolved(self) -> dict[str, Any]:
        """All fields with defaults filled in (what `presets show` prints, what runs record)."""
        data = self.model_dump(exclude_none=True)
        data.update(frontal_area=self.area, cog_height=self.cog_height_m, track_width=self.track_width_m,
                    **self.shift_schedule()._asdict())
        data["torque_curve"] = self.torque_curve.model_dump(exclude_none=True)
        if self.engine_drag is not None:
            data["engine_drag"] = self.engine_drag.model_dump(exclude_none=True)
        return data


def _validated(data: Mapping[str, Any], source: str) -> VehicleParams:
    try:
        params = VehicleParams.model_validate(dict(data))
    except ValidationError as err:
        raise InputError(describe_validation_error(source, err)) from None
    loads = params.static_tire_loads()
    if params.tire_model != "linear":  # the linear tires ignore mu laterally: nothing to be consistent with
        check_friction_consistency(source, (params.friction_coefficient,) * 2, loads,
                                   (params.cornering_stiffness_front, params.cornering_stiffness_rear))
    if params.tire_model == "pacejka" and params.pacejka is not None:  # the MF set's own K_y and mu_y
        (kf, muf), (kr, mur) = (magic_formula_linear_range(params.pacejka.numbers(), fz) for fz in loads)
        check_friction_consistency(f"{source} [pacejka]", (muf, mur), loads, (kf, kr), ("mu_y", "|K_y|"))
    return params


def load_params(path: str | Path) -> VehicleParams:
    """Read and validate a vehicle parameter TOML file."""
    path = Path(path)
    return _validated(read_toml(path, "parameter file"), str(path))


def preset_names() -> list[str]:
    """Names of the presets shipped with the package."""
    folder = resources.files("vdm_traffic.vehicle") / "presets"
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_preset(name: str) -> VehicleParams:
    """A shipped preset by name."""
    if name not in preset_names():
        raise InputError(f"unknown preset {name!r}; available: {', '.join(preset_names())}")
    text = (resources.files("vdm_traffic.vehicle") / "presets" / f"{name}.toml").read_text()
    return _validated(tomllib.loads(text), f"preset {name}")


def with_overrides(params: VehicleParams, overrides: Mapping[str, Any], source: str = "overrides") -> VehicleParams:
    """A copy with some fields replaced, validated as a whole (derived defaults recomputed)."""
    if not overrides:
        return params
    data = params.model_dump(exclude_none=True)
    data.update(overrides)
    return _validated(data, source)


def names_a_file(vehicle: str | Path) -> bool:
    """A vehicle given by name: a parameter file (a path or *.toml), else a preset name."""
    text = str(vehicle)
    return isinstance(vehicle, Path) or text.endswith(".toml") or "/" in text or os.sep in text


def resolve_vehicle(preset: str | None = None, params_file: str | Path | None = None) -> VehicleParams:
    """The vehicle named by exactly one of a preset name or a parameter file."""
    if (preset is None) == (params_file is None):
        raise InputError("give exactly one of --preset NAME or --params FILE.toml")
    return load_preset(preset) if preset is not None else load_params(params_file)  # type: ignore[arg-type]
