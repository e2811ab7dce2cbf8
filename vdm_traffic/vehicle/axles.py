"""The right-hand side with non-linear tires (fiala, pacejka): load transfer, combined slip, local slopes.

Wraps the linear `dynamics.make_rates` closure: it reuses its drive and aero forces and engine speed,
and replaces the lateral forces, the longitudinal balance, the Jacobian and the shift decision for
the vehicles with fiala or pacejka tires (in a mixed batch the others keep the linear values, chosen
with `where`; for one vehicle the choice is made once, in Python, and the tracer prunes the unused
linear expressions from the kernel). Per substep:

1. the longitudinal force of the substep, F_x = F_drive - F_aero - F_brake - F_roll - F_grade
   (computed before any lateral force: no algebraic loop, a_x = F_x / m);
2. axle loads with longitudinal load transfer (flat ground: m g cos(alpha) l_r / L etc.)
       F_zf = m g cos(alpha) l_r / L - m a_x h / L,   F_zr = m g cos(alpha) l_f / L + m a_x h / L;
3. the tire longitudinal force F_x,tire = F_drive - F_brake - F_roll, shared by the axles in
   proportion to their loads (the same friction usage front and rear);
4. the axle lateral forces (`tires.fiala` with F_y,max = mu F_z sqrt(1 - (F_x,tire / mu m g cos)^2),
   the friction ellipse with equal mu; `tires.pacejka_axle`: MF combined slip, whose G_xa also
   lowers the longitudinal force actually delivered, which enters F_x of the balance, weighted by
   the dynamic blend w: in the kinematic region at low speed the slip angles mean nothing and the
   driveline's force is delivered as demanded, as with the other tire models);
5. the lateral Jacobian from the local slopes dF_y/ds (>= 0: fiala's by construction, pacejka's floored,
   and pacejka's taken at the hold block's start, see `held` and docs/vehicle-model.md).
Pacejka's slowly varying part (steps 1-3 and every factor depending on F_z, kappa, lambda_mu) is held
over a block of substeps (at most `integrate.HOLD_TIME`) from the state at its start: `held`.
"""

from __future__ import annotations

from typing import Any, Callable

from vdm_traffic.vehicle.body import blend_weight, body_rates
from vdm_traffic.vehicle.gearbox import next_gear
from vdm_traffic.vehicle.state import V_SLIP_MIN, ModelParams
from vdm_traffic.vehicle.tires import SHARE_MIN, fiala, pacejka_slip, pacejka_step

FZ_MIN = 10.0  # N: floor of an axle load (a wheel lifting off keeps a trace of load; keeps 1/F_z finite)


def nonlinear_rates(mp: ModelParams, k: Any, xp: Any, linear: Callable, start: tuple | None = None) -> Callable:
    """The rates f(vx, vy, r, gear) -> Rates of vehicles with fiala/pacejka tires, from the linear
    closure `linear` of the same parameters mp and step constants k (k.tires set). start: the state
    (vx, vy, r, gear) at the start of the outer step, where pacejka's held part is taken (see
    `held`); None: at each evaluation's own state (one-off evaluations: `derivatives`)."""
    p, t = mp.kernel, k.tires
    lf, lr, cf, cr, inv_m, inv_iz, inv_tau = p.lf, p.lr, p.c_front, p.c_rear, p.inv_mass, p.inv_inertia_z, \
        p.inv_relax_time
    v_blend, inv_blend, resist, bank_acc, rkin_per_v = p.blend_speed, p.inv_blend_width, k.resist, k.bank_accel, \
        k.rkin_per_v
    delta, load_f, load_r, mu, lam, inv_grip, inv_normal, tire_resist = t.delta, t.load_front, t.load_rear, t.mu, \
        t.lam, t.inv_grip, t.inv_normal, t.tire_resist
    h_per_l, pj, code = mp.cog_height / mp.wheelbase, mp.pacejka, mp.tire_code
    is_fiala, is_nonlinear = code == 2.0, code >= 2.0
    mixed = not isinstance(is_nonlinear, bool)  # a batch: choose per vehicle with where
    maximum, minimum, where, tanh, sqrt, abs_ = xp.maximum, xp.minimum, xp.where, xp.tanh, xp.sqrt, xp.abs
    lf2, lr2, neg_inv_m, neg_inv_iz = lf * lf, lr * lr, -inv_m, -inv_iz  # folded by the trace (parameters)

    def slips(vx: Any, vy: Any, r: Any) -> tuple[Any, Any, Any]:
        inv_vs = 1.0 / maximum(vx, V_SLIP_MIN)
        return inv_vs, delta - (vy + lf * r) * inv_vs, (lr * r - vy) * inv_vs  # the linear model's (2.27, 2.28)

    def loads(f_drive: Any, f_aero: Any) -> tuple[Any, Any, Any, Any]:
        f_x = f_drive - f_aero - resist  # m a_x before the lateral forces
        shift = f_x * h_per_l  # m a_x h / L
        return f_x, maximum(load_f - shift, FZ_MIN), maximum(load_r + shift, FZ_MIN), f_drive - tire_resist

    def held(vx: Any, vy: Any, r: Any, gear: Any) -> tuple[Any, Any, Any]:
        """Pacejka's part held over the outer step, from the state at its start: the load transfer's
        a_x, hence F_z, the demanded F_x (hence kappa) and every factor depending on them, and G_yk."""
        lin = linear(vx, vy, r, gear)
        _, s_f, s_r = slips(vx, vy, r)
        _, fz_f, fz_r, f_tire = loads(lin.f_drive, lin.f_aero)
        fx_front = f_tire * fz_f * inv_normal
        return (pacejka_step(s_f, fx_front, fz_f, lam, pj, xp), pacejka_step(s_r, f_tire - fx_front, fz_r, lam, pj, xp),
                f_tire)

    step_held = held(*start) if t.pacejka and start is not None else None

    def rates(vx: Any, vy: Any, r: Any, gear: Any) -> Any:
        lin = linear(vx, vy, r, gear)
        w = blend_weight(vx, v_blend, inv_blend, tanh)
        inv_vs, s_f, s_r = slips(vx, vy, r)
        if t.fiala:  # load transfer and friction ellipse of this substep
            f_x, fz_f, fz_r, f_tire = loads(lin.f_drive, lin.f_aero)
            usage = minimum(abs_(f_tire) * inv_grip, 1.0)
            share = maximum(sqrt(1.0 - usage * usage), SHARE_MIN)
            fy_f, sl_f = fiala(s_f, cf, mu * fz_f * share, xp)
            fy_r, sl_r = fiala(s_r, cr, mu * fz_r * share, xp)
            fx_nl = f_x
        if t.pacejka:
            front, rear, f_tire_p = held(vx, vy, r, gear) if step_held is None else step_held
            pf, xf, qf = pacejka_slip(s_f, front, pj, xp)
            pr, xr, qr = pacejka_slip(s_r, rear, pj, xp)
            fx_p = lin.f_drive - lin.f_aero - resist + w * (xf + xr - f_tire_p)
            if t.fiala:  # a batch with both
                fy_f, fy_r, sl_f, sl_r = (where(is_fiala, a, b) for a, b in ((fy_f, pf), (fy_r, pr), (sl_f, qf),
                                                                             (sl_r, qr)))
                fx_nl = where(is_fiala, fx_nl, fx_p)
            else:
                fy_f, fy_r, sl_f, sl_r, fx_nl = pf, pr, qf, qr, fx_p
        dvx, dvy, dr, relax = body_rates(fy_f, fy_r, fx_nl, vx, vy, r, w, rkin_per_v, k.sin_delta, inv_tau, inv_m, inv_iz,
                                         lf, lr, bank_acc, xp)
        kw = w * inv_vs
        cross = sl_r * lr - sl_f * lf
        j = (kw * (sl_f + sl_r) * neg_inv_m - relax, kw * cross * inv_m - w * vx, kw * cross * inv_iz,
             kw * (sl_f * lf2 + sl_r * lr2) * neg_inv_iz - relax)
        gear1 = next_gear(gear, lin.omega_wheel, dvx, k.omega_up, k.omega_kickdown, p, xp, k.kickdown)
        new = dict(dvx=dvx, dvy=dvy, dr=dr, j11=j[0], j12=j[1], j21=j[2], j22=j[3], next_gear=gear1, f_yf=fy_f,
                   f_yr=fy_r)
        if mixed:
            new = {name: where(is_nonlinear, value, getattr(lin, name)) for name, value in new.items()}
        return lin._replace(**new)

    return rates
