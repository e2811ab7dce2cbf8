"""Typed, immutable model state, controls, road and the compiled model constants.

Frames: x, y are the centre of gravity in SUMO's network frame (m, east/north);
yaw is counter-clockwise from +x (rad); vx, vy are body-frame velocities (m/s, x
forward, y left); yaw_rate is counter-clockwise (rad/s). Every field may be a float
(one vehicle) or a numpy array with a leading vehicle axis (a batch).
"""

from __future__ import annotations

from typing import Any, NamedTuple, Sequence

import numpy as np

from vdm_traffic.vehicle.backend import FloatOps, table
from vdm_traffic.vehicle.params import GRAVITY, RPM_TO_RAD_S, VehicleParams
from vdm_traffic.vehicle.tire_params import FILLER, PacejkaParams

NO_DRAG = table((0.0,), (0.0,))  # the drag table of an engine without engine braking (all zero)

V_REST = 1e-6  # m/s: at or below this the vehicle is at rest (resistances can only hold it)
V_SLIP_MIN = 0.1  # m/s: floor of the slip-angle denominator (the blend weight is ~0 there)
TIRE_CODES = {"linear": 0.0, "saturating": 1.0, "fiala": 2.0, "pacejka": 3.0}  # ModelParams.tire_code


class VehicleState(NamedTuple):
    x: Any  # m, CoG, network frame
    y: Any  # m, CoG, network frame
    yaw: Any  # rad, CCW from +x
    vx: Any  # m/s, body frame forward
    vy: Any  # m/s, body frame left
    yaw_rate: Any  # rad/s, CCW
    gear: Any = 0  # index into gear_ratios (0 = first)


class Controls(NamedTuple):
    throttle: Any  # [0, 1]
    brake: Any  # [0, 1]
    steer: Any  # [-1, 1], positive = left; road-wheel angle delta = max_steer_angle * steer


class Road(NamedTuple):
    grade: Any = 0.0  # rad, positive uphill in the direction of travel
    bank: Any = 0.0  # rad, positive when gravity pushes the car to its left (+y)
    mu: Any = 0.0  # tire-road friction; <= 0 means "the vehicle's friction_coefficient"


class Forces(NamedTuple):
    """Force breakdown at the end of a step (N), for recording. Longitudinal terms are magnitudes
    along the body x axis with the sign they act with: drive >= 0, brake/aero/roll resist motion,
    grade > 0 uphill (pulls back)."""

    drive: Any
    brake: Any
    aero: Any
    roll: Any
    grade: Any
    lateral_front: Any  # F_yf, axle (both tires), body y
    lateral_rear: Any  # F_yr
    engine_rpm: Any
    ax: Any  # m/s^2, body-frame acceleration of the CoG: vx' - r vy
    ay: Any  # m/s^2, vy' + r vx


class ModelParams(NamedTuple):
    """Numbers the physics uses, derived once from `VehicleParams` (SI, rad/s).

    Fields are floats for one vehicle or arrays (tables: 2-D, one row per vehicle) for a
    heterogeneous batch, see `stack_params`.
    """

    mass: Any
    inertia_z: Any
    lf: Any
    lr: Any
    wheelbase: Any
    c_front: Any  # axle cornering stiffness 2 C_af, N/rad
    c_rear: Any  # 2 C_ar
    mu: Any
    rolling: Any  # f_r
    aero: Any  # 0.5 rho A C_d, N s^2/m^2
    wheel_radius: Any
    efficiency: Any
    brake_force: Any  # T_b / r_w, N at full brake
    max_steer: Any  # C_delta, rad
    ratios: Any  # total ratio per gear: gear x final drive
    top_gear: Any  # index of the last gear
    omega_idle: Any  # rad/s
    omega_max: Any  # rad/s, fuel cut starts
    omega_up_light: Any  # rad/s, upshift at light throttle (economy)
    omega_up: Any  # rad/s, upshift from shift_load_throttle on (full load)
    omega_down_light: Any  # rad/s, downshift below kickdown_throttle
    omega_down: Any  # rad/s, downshift at full throttle (kickdown)
    shift_load_throttle: Any
    kickdown_throttle: Any
    gear_up: Any  # gear index after an upshift from each gear (the top gear stays)
    gear_down: Any  # after a downshift (first stays)
    torque_omega: Any  # full-load torque table abscissae, rad/s (fuel cut included, sentinels at the ends)
    torque_table: Any  # N m
    torque_slope: Any  # N m s/rad, per table segment
    saturating: Any  # 1.0 for friction-limited tires, 0.0 for linear
    blend_speed: Any
    blend_width: Any
    relax_time: Any
    cog_to_front: Any  # CoG to front bumper, m (lf + front overhang)
    tire_code: Any = 0.0  # TIRE_CODES of tire_model: 0 linear, 1 saturating, 2 fiala, 3 pacejka
    cog_height: Any = 0.55  # h, m (load transfer of fiala and pacejka)
    ackermann: Any = 0.0  # 1.0: Ackermann steering, 0.0: parallel
    track_width: Any = 1.6  # w, m (Ackermann geometry)
    drag_omega: Any = NO_DRAG[0]  # closed-throttle drag torque table abscissae, rad/s (0 up to idle, see `drag_table`)
    drag_table: Any = NO_DRAG[1]  # N m (>= 0: the torque the engine takes from the driveline)
    drag_slope: Any = NO_DRAG[2]  # N m s/rad
    drag_ratios: Any = (0.0,)  # total ratio per gear through which the drag reaches the wheels (0: freewheel)
    drag_share: Any = 0.0  # r = T_drag / (T_full + T_drag) at the economy-upshift rpm: the pedal that cancels the drag
    pacejka: Any = FILLER  # PacejkaParams (a filler set that never acts unless tire_model is pacejka)
    kernel: Any = None  # KernelConstants: parameter-only constants of the substep (see `kernel_constants`)


class KernelConstants(NamedTuple):
    """Parameter-only constants of `dynamics.make_rates`, computed once per vehicle (floats or arrays)."""

    ratios: Any  # total ratio per gear
    inv_wheel_radius: Any  # 1/m
    torque_omega: Any  # full-load torque table (see ModelParams)
    torque_table: Any
    torque_slope: Any
    aero: Any  # 0.5 rho A C_d, N s^2/m^2
    blend_speed: Any  # m/s
    inv_blend_width: Any  # s/m
    c_front: Any  # N/rad, axle
    c_rear: Any
    lf: Any
    lr: Any
    inv_mass: Any  # 1/kg
    inv_inertia_z: Any  # 1/(kg m^2)
    inv_relax_time: Any  # 1/s
    cornering_per_mass: Any  # (C_f + C_r) / m, N/(rad kg)
    cross_per_mass: Any  # (C_r l_r - C_f l_f) / m
    cross_per_inertia: Any  # (C_r l_r - C_f l_f) / I_z
    rotation_per_inertia: Any  # (C_f l_f^2 + C_r l_r^2) / I_z
    gear_up: Any  # gear after an upshift from each gear
    gear_down: Any
    omega_down_light: Any  # rad/s, the lugging limit
    saturating: Any
    drag_omega: Any  # closed-throttle drag table (see ModelParams)
    drag_table: Any
    drag_slope: Any
    drag_ratios: Any


def kernel_constants(mp: ModelParams) -> KernelConstants:
    """The `KernelConstants` of one vehicle (or a stacked batch)."""
    cf, cr, lf, lr, m, iz = mp.c_front, mp.c_rear, mp.lf, mp.lr, mp.mass, mp.inertia_z
    return KernelConstants(
        ratios=mp.ratios, inv_wheel_radius=1.0 / mp.wheel_radius, torque_omega=mp.torque_omega,
        torque_table=mp.torque_table, torque_slope=mp.torque_slope, aero=mp.aero, blend_speed=mp.blend_speed,
        inv_blend_width=1.0 / mp.blend_width, c_front=cf, c_rear=cr, lf=lf, lr=lr, inv_mass=1.0 / m,
        inv_inertia_z=1.0 / iz, inv_relax_time=1.0 / mp.relax_time, cornering_per_mass=(cf + cr) / m,
        cross_per_mass=(cr * lr - cf * lf) / m, cross_per_inertia=(cr * lr - cf * lf) / iz,
        rotation_per_inertia=(cf * lf * lf + cr * lr * lr) / iz, gear_up=mp.gear_up, gear_down=mp.gear_down,
        omega_down_light=mp.omega_down_light, saturating=mp.saturating, drag_omega=mp.drag_omega,
        drag_table=mp.drag_table, drag_slope=mp.drag_slope, drag_ratios=mp.drag_ratios,
    )


FUEL_CUT_BAND = 0.002  # torque fades to zero over 0.2 % above max_rpm (a rev limiter without chatter)
DRAG_COUPLING = 1.5  # engine speed / idle from which the closed-throttle drag reaches the wheels in full
POLY_SAMPLES = 257  # points tabulating a quadratic torque curve (error < 1e-5 of the torque)


def torque_table(p: VehicleParams) -> tuple[tuple[float, ...], ...]:
    """Full-load torque as one piecewise-linear table in rad/s: T(idle) below idle (clutch slip),
    the curve up to max rpm, then the fuel cut.

    A quadratic curve is tabulated between idle and max rpm (the engine never runs outside,
    below idle the clutch slips); its interpolation error is below 1e-5 of the torque.
    """
    curve = p.torque_curve
    w_max = p.max_rpm * RPM_TO_RAD_S
    w_idle = p.idle_rpm * RPM_TO_RAD_S
    if curve.poly is not None:
        ws = [w_idle + (w_max - w_idle) * i / (POLY_SAMPLES - 1) for i in range(POLY_SAMPLES)]
    else:
        inner = [r * RPM_TO_RAD_S for r in curve.rpm]  # type: ignore[union-attr]
        ws = [w_idle] + [w for w in inner if w_idle < w < w_max] + [w_max]
    # below idle the clutch slips and the engine delivers its idle torque: the flat left end
    ts = [max(curve.at_rad_s(w), 0.0) for w in ws]
    return table(tuple(ws) + (w_max * (1.0 + FUEL_CUT_BAND),), tuple(ts) + (0.0,))


def drag_table(p: VehicleParams) -> tuple[tuple[float, ...], ...]:
    """Closed-throttle drag torque as one piecewise-linear table in rad/s: 0 up to idle (the clutch or
    torque converter slips, the engine idles on fuel and holds nothing), rising linearly to the curve
    at DRAG_COUPLING x idle (clutch or converter lock-up closed), then the curve, held constant above
    max rpm (friction does not stop at the fuel cut)."""
    if p.engine_drag is None:
        return NO_DRAG
    w_idle, w_max = p.idle_rpm * RPM_TO_RAD_S, p.max_rpm * RPM_TO_RAD_S
    w_full = DRAG_COUPLING * w_idle
    curve = p.engine_drag
    if curve.poly is not None:
        inner = [w_full + (w_max - w_full) * i / (POLY_SAMPLES - 1) for i in range(POLY_SAMPLES)]
    else:
        inner = [w_full] + [r * RPM_TO_RAD_S for r in curve.rpm if w_full < r * RPM_TO_RAD_S]  # type: ignore[union-attr]
    ws = ([w_idle] if w_full > w_idle else []) + inner
    ts = ([0.0] if w_full > w_idle else []) + [max(curve.at_rad_s(w), 0.0) for w in inner]
    return table(tuple(ws), tuple(ts))


def _drag_share(omega: float, full: tuple, drag: tuple) -> float:
    """T_drag / (T_full + T_drag) at engine speed omega [rad/s] (0 without engine drag)."""
    t_full, t_drag = FloatOps.interp(omega, *full), FloatOps.interp(omega, *drag)
    return t_drag / (t_full + t_drag) if t_drag > 0.0 else 0.0


def without_engine_drag(mp: ModelParams) -> ModelParams:
    """The vehicle in neutral: no engine braking (a coast-down test, SAE J2263)."""
    mp = mp._replace(drag_omega=NO_DRAG[0], drag_table=NO_DRAG[1], drag_slope=NO_DRAG[2], drag_share=0.0)
    return mp._replace(kernel=kernel_constants(mp))


def compile_params(p: VehicleParams) -> ModelParams:
    """Derive the model constants of one vehicle."""
    schedule = p.shift_schedule()
    top = len(p.gear_ratios) - 1
    table_w, table_t, table_s = torque_table(p)
    drag_w, drag_t, drag_s = drag_table(p)
    ratios = tuple(g * p.final_drive for g in p.gear_ratios)
    mp = ModelParams(
        mass=p.mass,
        inertia_z=p.inertia_z,
        lf=p.lf,
        lr=p.lr,
        wheelbase=p.lf + p.lr,
        c_front=2.0 * p.cornering_stiffness_front,
        c_rear=2.0 * p.cornering_stiffness_rear,
        mu=p.friction_coefficient,
        rolling=p.rolling_resistance,
        aero=0.5 * p.air_density * p.area * p.drag_coefficient,
        wheel_radius=p.wheel_radius,
        efficiency=p.drivetrain_efficiency,
        brake_force=p.brake_torque / p.wheel_radius,
        max_steer=p.max_steer_angle,
        ratios=ratios,
        top_gear=top,
        omega_idle=p.idle_rpm * RPM_TO_RAD_S,
        omega_max=p.max_rpm * RPM_TO_RAD_S,
        omega_up_light=schedule.upshift_rpm_light * RPM_TO_RAD_S,
        omega_up=schedule.upshift_rpm * RPM_TO_RAD_S,
        omega_down_light=schedule.downshift_rpm_light * RPM_TO_RAD_S,
        omega_down=schedule.downshift_rpm * RPM_TO_RAD_S,
        shift_load_throttle=schedule.shift_load_throttle,
        kickdown_throttle=schedule.kickdown_throttle,
        gear_up=tuple(min(g + 1, top) for g in range(top + 1)),
        gear_down=tuple(max(g - 1, 0) for g in range(top + 1)),
        torque_omega=table_w,
        torque_table=table_t,
        torque_slope=table_s,
        saturating=1.0 if p.tire_model == "saturating" else 0.0,
        blend_speed=p.low_speed_blend,
        blend_width=p.low_speed_blend_width,
        relax_time=p.kinematic_relaxation_time,
        cog_to_front=p.lf + p.front_overhang,
        tire_code=TIRE_CODES[p.tire_model],
        cog_height=p.cog_height_m,
        ackermann=1.0 if p.steering == "ackermann" else 0.0,
        track_width=p.track_width_m,
        drag_omega=drag_w,
        drag_table=drag_t,
        drag_slope=drag_s,
        # an automatic's first gear freewheels on the overrun (its one-way clutch, the D range)
        drag_ratios=(0.0, *ratios[1:]) if len(ratios) > 1 else ratios,
        drag_share=_drag_share(schedule.upshift_rpm_light * RPM_TO_RAD_S, (table_w, table_t, table_s),
                               (drag_w, drag_t, drag_s)),
        pacejka=p.pacejka.numbers() if p.tire_model == "pacejka" and p.pacejka is not None else FILLER,
    )
    return mp._replace(kernel=kernel_constants(mp))


def _pad_rows(rows: Sequence[tuple[float, ...]], extend_x: bool) -> np.ndarray:
    """Equal-length rows: repeat the last value (x tables keep increasing past the end)."""
    width = max(len(r) for r in rows)
    out = np.empty((len(rows), width))
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
        for k in range(len(r), width):
            out[i, k] = out[i, k - 1] + (1.0 if extend_x else 0.0)
    return out


def stack_params(params: Sequence[ModelParams]) -> ModelParams:
    """One `ModelParams` of per-vehicle arrays from several vehicles (a heterogeneous batch)."""
    fields: dict[str, Any] = {}
    for name in ModelParams._fields[:-1]:
        values = [getattr(p, name) for p in params]
        if name in ("ratios", "torque_table", "torque_slope", "drag_table", "drag_slope", "drag_ratios"):
            fields[name] = _pad_rows(values, extend_x=False)
        elif name in ("torque_omega", "drag_omega"):
            fields[name] = _pad_rows(values, extend_x=True)
        elif name in ("gear_up", "gear_down"):
            fields[name] = _pad_rows(values, extend_x=False).astype(int)
        elif name == "top_gear":
            fields[name] = np.array(values, dtype=int)
        elif name == "pacejka":
            fields[name] = PacejkaParams(*(np.array(col, dtype=float) for col in zip(*values)))
        else:
            fields[name] = np.array(values, dtype=float)
    mp = ModelParams(**fields)
    return mp._replace(kernel=kernel_constants(mp))


def stack_fields(cls: type, items: Sequence[tuple]) -> Any:
    """One record of float arrays (e.g. Controls, Road) from several records of floats."""
    return cls(*(np.array(col, dtype=float) for col in zip(*items)))


def stack_states(states: Sequence[VehicleState]) -> VehicleState:
    """A batch state from single-vehicle states."""
    cols = list(zip(*states))
    return VehicleState(*(np.array(c, dtype=float) for c in cols[:-1]), gear=np.array(cols[-1], dtype=int))


def unstack_state(state: VehicleState, i: int) -> VehicleState:
    """Vehicle i of a batch state, as plain floats."""
    return VehicleState(*(float(v[i]) for v in state[:-1]), gear=int(state.gear[i]))
