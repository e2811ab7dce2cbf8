"""Pure right-hand side of the dynamic bicycle model (design note, corrected).

Lateral: Rajamani, *Vehicle Dynamics and Control*, 2nd ed., ch. 2, linear tires, two tires
per axle lumped into axle stiffnesses C_f = 2 C_af, C_r = 2 C_ar:
    theta_f = (v_y + l_f r)/v_x,  theta_r = (v_y - l_r r)/v_x                 (2.27, 2.28)
    F_yf = C_f (delta - theta_f),  F_yr = -C_r theta_r                          (2.23, 2.24)
    m (v_y' + r v_x) = F_yf + F_yr + m g sin(phi)                               (2.21 + bank)
    I_z r' = l_f F_yf - l_r F_yr                                                (2.22)
Longitudinal: Jazar, *Vehicle Dynamics*, with the design note's eq. 17 corrected, plus the front
lateral force's component along the body (the front wheels are steered by delta; the planar
single-track model's x balance, e.g. Pacejka, *Tire and Vehicle Dynamics*, ch. 1):
    m (v_x' - r v_y) = F_drive - F_brake - F_aero - F_roll - F_grade - F_yf sin(delta)
Without that cornering drag the tires drove the car (their power F_yf v_x theta_f > 0 while
0 < theta_f < delta): coasting through a junction turn it gained ~0.2 m/s^2 (`body.py`).
    F_drive = u_t eta G / r_w T_e(omega_e),  omega_e = max(G v_x / r_w, omega_idle)
    F_brake = u_b T_b / r_w,  F_aero = 0.5 rho A C_d v_x^2,
    F_roll = f_r m g cos(alpha)  (f_r, not mu),  F_grade = m g sin(alpha)
Drive and brake forces are capped at mu m g cos(alpha); brake and rolling resistance only
oppose motion (at rest they hold the car: no roll-back, no creep). G follows the automatic's
load-dependent shift schedule (`gearbox.py`), one gear per substep.

Low speed: the slip angles divide by v_x, so the lateral derivatives are blended with a
kinematic bicycle (r = v_x tan(delta)/L, v_y = l_r r, reached through a first-order
relaxation) with CommonRoad's weight w = 0.5 (tanh((v_x - v_b)/w_b) + 1).

The physics is split into `step_constants` (what is fixed over an outer step: controls,
road, parameters) and `make_rates` (per substep), so the integrator can run fast; both work
on floats or arrays with a leading vehicle axis (see `backend.py`), and one vehicle runs the
straight-line kernel `codegen.py` generates from them. Conditionals are `xp.where`, never
`if` on a state value, so the same code traces.
"""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

import numpy as np

from vdm_traffic.vehicle.backend import ArrayOps, FloatOps, ops_for
from vdm_traffic.vehicle.gearbox import next_gear, shift_thresholds
from vdm_traffic.vehicle.axles import nonlinear_rates
from vdm_traffic.vehicle.body import blend_weight, body_rates
from vdm_traffic.vehicle.tires import ackermann_angles
from vdm_traffic.vehicle.state import GRAVITY, V_SLIP_MIN, Controls, Forces, ModelParams, Road, VehicleState

RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)

Ops = type[FloatOps] | type[ArrayOps]


class StateDerivative(NamedTuple):
    x: Any
    y: Any
    yaw: Any
    vx: Any
    vy: Any
    yaw_rate: Any


def full_load_torque(omega: Any, mp: ModelParams, xp: Ops) -> Any:
    """T_e(omega) [N m] at full throttle; the table holds T(idle) below idle (clutch slip) and the fuel cut."""
    return xp.interp(omega, mp.torque_omega, mp.torque_table, mp.torque_slope)


def max_drive_force(vx: Any, gear: Any, mp: ModelParams, xp: Ops) -> Any:
    """Wheel force at full throttle [N], before the friction limit: eta G / r_w T_e(G v_x / r_w)."""
    ratio = xp.take(mp.ratios, gear)
    return mp.efficiency * ratio / mp.wheel_radius * full_load_torque(ratio * vx / mp.wheel_radius, mp, xp)


def engine_drag_force(vx: Any, gear: Any, mp: ModelParams, xp: Ops) -> Any:
    """Wheel force [N, >= 0] the closed-throttle engine brakes with: G T_drag(G v_x / r_w) / (eta r_w)
    (power flows from the wheels to the engine, so the driveline's losses add to the drag); 0 in a
    freewheeling first gear (`ModelParams.drag_ratios`)."""
    ratio = xp.take(mp.ratios, gear)
    return xp.take(mp.drag_ratios, gear) / (mp.efficiency * mp.wheel_radius) * xp.interp(
        ratio * vx / mp.wheel_radius, mp.drag_omega, mp.drag_table, mp.drag_slope)


class StepConstants(NamedTuple):
    """What `make_rates` needs that is fixed while controls and road are held (one outer step)."""

    drive_gain: Any  # u_t eta / r_w: F_drive = drive_gain * G * T_e, 1/m
    drag_gain: Any  # (1 - u_t) / (eta r_w): the closed-throttle share of the drag, F = -drag_gain * G * T_drag, 1/m
    engine_drag: bool  # some vehicle has an engine drag curve
    drag_grip: Any  # mu m g cos(alpha) - F_brake, N: what the friction limit leaves to engine braking
    grip: Any  # mu m g cos(alpha), N: the friction limit of the longitudinal force
    resist: Any  # F_brake + F_roll + F_grade, N
    cf_delta: Any  # C_f delta, N
    bank_accel: Any  # g sin(phi), m/s^2
    rkin_per_v: Any  # tan(delta) / L: kinematic yaw rate per m/s, 1/m
    sin_delta: Any  # sin(delta): the front lateral force's share along the body's x axis (its cornering drag)
    kinematic: bool  # the kinematic bicycle (blend weight 0)
    saturating: bool  # some vehicle has friction-limited tires
    grip_front: Any  # mu F_z of the front axle (static load m g cos(alpha) l_r / L), N
    grip_rear: Any  # mu F_z of the rear axle, N
    f_brake: Any  # N, for the force breakdown
    f_roll: Any
    f_grade: Any
    omega_up: Any  # rad/s, the upshift engine speed at this throttle (`gearbox.shift_thresholds`)
    omega_kickdown: Any  # rad/s, the downshift engine speed while losing speed
    kickdown: bool  # some vehicle has a kickdown (downshift_rpm above downshift_rpm_light)
    tires: Any = None  # TireConstants when some vehicle has fiala or pacejka tires (and not kinematic)


class TireConstants(NamedTuple):
    """What the non-linear tires (`tires.py`) need that is fixed over an outer step."""

    delta: Any  # road-wheel angle of the bicycle, rad
    load_front: Any  # static axle loads m g cos(alpha) l_r / L, l_f / L, N
    load_rear: Any
    mu: Any  # tire-road friction in use (the road's, else the vehicle's)
    lam: Any  # lambda_mu = mu / friction_coefficient (Magic Formula friction scaling)
    inv_grip: Any  # 1 / (mu m g cos(alpha)), 1/N
    inv_normal: Any  # 1 / (m g cos(alpha)), 1/N
    tire_resist: Any  # F_brake + F_roll: the demanded tire force is F_drive - this, N
    fiala: bool  # some vehicle has fiala tires
    pacejka: bool  # some vehicle has pacejka tires


class Rates(NamedTuple):
    """One evaluation of the right-hand side (`make_rates`) at (v_x, v_y, r, gear)."""

    dvx: Any  # m/s^2
    dvy: Any  # m/s^2
    dr: Any  # rad/s^2
    j11: Any  # J = d(v_y', r')/d(v_y, r) of the linear tires, for the implicit integrator
    j12: Any
    j21: Any
    j22: Any
    next_gear: Any  # the gear after the automatic's shift decision
    f_drive: Any  # N
    f_aero: Any  # N
    f_yf: Any  # N, front axle lateral force
    f_yr: Any  # N
    omega_wheel: Any  # G v_x / r_w, rad/s: the engine speed with the clutch closed


def step_constants(c: Controls, mp: ModelParams, road: Road, xp: Ops, kinematic: bool) -> StepConstants:
    """The `StepConstants` of controls c on road for the vehicle mp."""
    delta = mp.max_steer * c.steer
    if _any(mp.ackermann):  # the bicycle steers with the mean of the inner and outer wheel angles
        inner, outer = ackermann_angles(delta, mp.wheelbase, mp.track_width, xp)
        delta = _pick(mp.ackermann > 0.0, 0.5 * (inner + outer), delta, xp)
    mu = xp.where(road.mu > 0.0, road.mu, mp.mu)
    weight = mp.mass * GRAVITY
    normal = weight * xp.cos(road.grade)
    grip = mu * normal
    f_brake = xp.minimum(c.brake * mp.brake_force, grip)
    f_roll = mp.rolling * normal
    f_grade = weight * xp.sin(road.grade)
    saturating = mp.saturating > 0.0 if xp is FloatOps else bool(np.any(np.asarray(mp.saturating) > 0.0))
    omega_up, omega_kickdown = shift_thresholds(c.throttle, mp, xp)
    kickdown = mp.omega_down > mp.omega_down_light if xp is FloatOps else bool(
        np.any(np.asarray(mp.omega_down) > np.asarray(mp.omega_down_light)))
    return StepConstants(
        drive_gain=c.throttle * mp.efficiency / mp.wheel_radius,
        drag_gain=(1.0 - c.throttle) / (mp.efficiency * mp.wheel_radius), engine_drag=_any(mp.drag_table),
        drag_grip=grip - f_brake, grip=grip, resist=f_brake + f_roll + f_grade,
        cf_delta=mp.c_front * delta, bank_accel=GRAVITY * xp.sin(road.bank), rkin_per_v=xp.tan(delta) / mp.wheelbase,
        sin_delta=xp.sin(delta),
        kinematic=kinematic, saturating=saturating, grip_front=grip * mp.lr / mp.wheelbase,
        grip_rear=grip * mp.lf / mp.wheelbase, f_brake=f_brake, f_roll=f_roll, f_grade=f_grade, omega_up=omega_up,
        omega_kickdown=omega_kickdown, kickdown=kickdown,
        tires=None if kinematic or not _any(mp.tire_code >= 2.0) else TireConstants(
            delta=delta, load_front=normal * mp.lr / mp.wheelbase, load_rear=normal * mp.lf / mp.wheelbase, mu=mu,
            lam=mu / mp.mu, inv_grip=1.0 / grip, inv_normal=1.0 / normal, tire_resist=f_brake + f_roll,
            fiala=_any(mp.tire_code == 2.0), pacejka=_any(mp.tire_code == 3.0)),
    )


def _any(values: Any) -> bool:
    """Some vehicle (a float or an array of them) has this property: a parameter, never a state value."""
    return bool(np.any(np.asarray(values)))


def _pick(flag: Any, a: Any, b: Any, xp: Ops) -> Any:
    """a where the per-vehicle parameter test `flag` holds, else b (a Python choice for one vehicle)."""
    if isinstance(flag, (bool, np.bool_)):
        return a if flag else b
    return xp.where(flag, a, b)


def make_rates(mp: ModelParams, k: StepConstants, xp: Ops, start: tuple | None = None
               ) -> Callable[[Any, Any, Any, Any], Rates]:
    """The per-substep right-hand side f(vx, vy, r, gear) -> Rates for parameters mp and the
    constants k of one outer step. A closure, so the substep loop pays no per-call lookups.
    start: (vx, vy, r, gear) at the start of the outer step, where pacejka tires take their held
    part (`axles.nonlinear_rates`); None: each evaluation at its own state."""
    p = mp.kernel
    ratios, inv_rw, aero, v_blend, inv_blend = p.ratios, p.inv_wheel_radius, p.aero, p.blend_speed, p.inv_blend_width
    tq_w, tq_t, tq_s = p.torque_omega, p.torque_table, p.torque_slope
    dr_w, dr_t, dr_s, dr_g, drag, engine_drag, drag_grip = p.drag_omega, p.drag_table, p.drag_slope, p.drag_ratios, \
        k.drag_gain, k.engine_drag, k.drag_grip
    cf, cr, lf, lr, inv_m, inv_iz, inv_tau = p.c_front, p.c_rear, p.lf, p.lr, p.inv_mass, p.inv_inertia_z, p.inv_relax_time
    cfr_m, cross_m, cross_iz, rot_iz = p.cornering_per_mass, p.cross_per_mass, p.cross_per_inertia, p.rotation_per_inertia
    sat_mask, w_up, w_kick, kickdown = p.saturating, k.omega_up, k.omega_kickdown, k.kickdown
    thr, grip, resist, cf_delta, bank_acc = k.drive_gain, k.grip, k.resist, k.cf_delta, k.bank_accel
    rkin_per_v, kinematic, saturating, grip_f, grip_r = k.rkin_per_v, k.kinematic, k.saturating, k.grip_front, k.grip_rear
    take, maximum, minimum, interp, tanh = xp.take, xp.maximum, xp.minimum, xp.interp, xp.tanh

    def rates(vx: Any, vy: Any, r: Any, gear: Any) -> Rates:
        ratio = take(ratios, gear)
        omega = ratio * vx * inv_rw  # engine speed if the clutch is closed; below idle the table gives T(idle)
        if engine_drag:  # part load affine in the throttle, between the full-load and the closed-throttle curve;
            # brake and engine braking together stay within the friction limit
            f_drive = maximum(minimum(thr * ratio * interp(omega, tq_w, tq_t, tq_s)
                                      - drag * take(dr_g, gear) * interp(omega, dr_w, dr_t, dr_s), grip), -drag_grip)
        else:
            f_drive = minimum(thr * ratio * interp(omega, tq_w, tq_t, tq_s), grip)
        f_aero = aero * vx * vx
        f_x = f_drive - f_aero - resist

        w = 0.0 if kinematic else blend_weight(vx, v_blend, inv_blend, tanh)
        inv_vs = 1.0 / maximum(vx, V_SLIP_MIN)
        f_yf = cf_delta - cf * (vy + lf * r) * inv_vs  # C_f (delta - theta_f)
        f_yr = -cr * (vy - lr * r) * inv_vs  # -C_r theta_r
        if saturating:  # |F_y| <= mu F_z sqrt(1 - (F_x / mu m g)^2) per axle
            usage = minimum(xp.abs(f_x) / grip, 1.0)
            share = xp.sqrt(1.0 - usage * usage)
            cap_f = sat_mask * grip_f * share + (1.0 - sat_mask) * 1e30
            cap_r = sat_mask * grip_r * share + (1.0 - sat_mask) * 1e30
            f_yf = minimum(maximum(f_yf, -cap_f), cap_f)
            f_yr = minimum(maximum(f_yr, -cap_r), cap_r)

        dvx, dvy, dr, relax = body_rates(f_yf, f_yr, f_x, vx, vy, r, w, rkin_per_v, k.sin_delta, inv_tau, inv_m, inv_iz,
                                         lf, lr, bank_acc, xp)
        kw = w * inv_vs
        return Rates(dvx, dvy, dr, -kw * cfr_m - relax, kw * cross_m - w * vx, kw * cross_iz, -kw * rot_iz - relax,
                     next_gear(gear, omega, dvx, w_up, w_kick, p, xp, kickdown), f_drive, f_aero, f_yf, f_yr, omega)

    return rates if k.tires is None else nonlinear_rates(mp, k, xp, rates, start)


def engine_rpm(omega_wheel: Any, mp: ModelParams, xp: Ops) -> Any:
    """Engine speed [rpm] for the wheel-side speed G v_x / r_w [rad/s]: never below idle (clutch slip)."""
    return xp.maximum(omega_wheel, mp.omega_idle) * RAD_S_TO_RPM


def forces_of(out: Rates, k: StepConstants, mp: ModelParams, yaw_rate: Any, vx: Any, vy: Any, xp: Ops) -> Forces:
    """The force breakdown of one `rates` evaluation `out` at (yaw_rate, vx, vy)."""
    return Forces(drive=out.f_drive, brake=k.f_brake, aero=out.f_aero, roll=k.f_roll, grade=k.f_grade,
                  lateral_front=out.f_yf, lateral_rear=out.f_yr, engine_rpm=engine_rpm(out.omega_wheel, mp, xp),
                  ax=out.dvx - yaw_rate * vy, ay=out.dvy + yaw_rate * vx)


def _derivatives(s: VehicleState, c: Controls, mp: ModelParams, road: Road, kinematic: bool):
    xp = ops_for(s.vx)
    k = step_constants(c, mp, road, xp, kinematic)
    out = make_rates(mp, k, xp)(s.vx, s.vy, s.yaw_rate, s.gear)
    cy, sy = xp.cos(s.yaw), xp.sin(s.yaw)
    dx, dy = s.vx * cy - s.vy * sy, s.vx * sy + s.vy * cy
    return StateDerivative(dx, dy, s.yaw_rate, out.dvx, out.dvy, out.dr), forces_of(out, k, mp, s.yaw_rate, s.vx, s.vy, xp)


def derivatives(
    state: VehicleState, controls: Controls, params: ModelParams, road: Road = Road()
) -> tuple[StateDerivative, Forces]:
    """Time derivative of the dynamic bicycle state (blended to kinematic below blend_speed)."""
    return _derivatives(state, controls, params, road, kinematic=False)


def kinematic_derivatives(
    state: VehicleState, controls: Controls, params: ModelParams, road: Road = Road()
) -> tuple[StateDerivative, Forces]:
    """Same interface, kinematic bicycle: v_y, r relax to l_r v_x tan(delta)/L, v_x tan(delta)/L."""
    return _derivatives(state, controls, params, road, kinematic=True)


def lateral_jacobian(
    state: VehicleState, controls: Controls, params: ModelParams, road: Road = Road()
) -> tuple[Any, Any, Any, Any]:
    """Analytic d(v_y', r')/d(v_y, r) used by the implicit integrator (linear tires; with fiala/pacejka
    the local slopes of the axle curves, floored at 0, see `axles.py`)."""
    xp = ops_for(state.vx)
    out = make_rates(params, step_constants(controls, params, road, xp, False), xp)(state.vx, state.vy, state.yaw_rate, state.gear)
    return out.j11, out.j12, out.j21, out.j22
