"""The rigid body's balance, one place for every tire model (linear `dynamics.make_rates`, non-linear
`axles.nonlinear_rates`): given the axle forces of a substep, the state derivatives.

    m (v_y' + r v_x) = F_yf + F_yr + m g sin(phi)          (Rajamani 2.21, with road bank)
    I_z r' = l_f F_yf - l_r F_yr                            (2.22)
    m (v_x' - r v_y) = F_x - F_yf sin(delta)                (Jazar, design note eq. 17 corrected; the
                                                             front lateral force's cornering drag)

blended with weight w towards the kinematic bicycle at low speed (v_y, r relax to l_r r_kin, r_kin =
v_x tan(delta) / L with time constant 1 / inv_tau); the r v_y term and the cornering drag fade out with
the dynamic model (in the kinematic bicycle they cancel: its constraint forces do no work),
and at rest the resistances can only hold the car (no roll-back, no creep). Plain operations in a
fixed order: the generated kernel traces it (bit-identical to this generic form).
"""

from __future__ import annotations

from typing import Any, Callable

from vdm_traffic.vehicle.state import V_REST


def blend_weight(vx: Any, v_blend: Any, inv_blend: Any, tanh: Callable[[Any], Any]) -> Any:
    """The low-speed blend weight w = 0.5 (tanh((v_x - v_b) / w_b) + 1) (CommonRoad's): 0 kinematic, 1 dynamic;
    inv_blend = 1 / w_b (`KernelConstants.inv_blend_width`), tanh the backend's."""
    return 0.5 * (tanh((vx - v_blend) * inv_blend) + 1.0)


def body_rates(f_yf: Any, f_yr: Any, f_x: Any, vx: Any, vy: Any, r: Any, w: Any, rkin_per_v: Any, sin_delta: Any,
               inv_tau: Any, inv_m: Any, inv_iz: Any, lf: Any, lr: Any, bank_acc: Any, xp: Any) -> tuple[Any, Any, Any, Any]:
    """(dvx, dvy, dr, relax): m/s^2, m/s^2, rad/s^2, and the kinematic relaxation rate (1 - w) inv_tau
    (1/s, which the lateral Jacobian needs too)."""
    r_kin = vx * rkin_per_v
    relax = (1.0 - w) * inv_tau
    dvy = w * ((f_yf + f_yr) * inv_m - r * vx + bank_acc) + relax * (lr * r_kin - vy)
    dr = w * (lf * f_yf - lr * f_yr) * inv_iz + relax * (r_kin - r)
    # the cornering drag keeps the tires from driving the car: their power is then v_x (F_yf (theta_f - sin delta)
    # + F_yr theta_r) ~ -v_x (C_f (delta - theta_f)^2 + C_r theta_r^2) <= 0; without it, F_yf v_x theta_f > 0
    # while 0 < theta_f < delta (coasting through a junction turn the car gained ~0.2 m/s^2)
    dvx = f_x * inv_m + w * (r * vy - f_yf * sin_delta * inv_m)
    dvx = xp.where(vx > V_REST, dvx, xp.maximum(dvx, 0.0))
    return dvx, dvy, dr, relax
