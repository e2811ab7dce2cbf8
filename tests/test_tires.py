"""Non-linear tires against known answers: Fiala's closed form, an independent Magic Formula 5.2,
the linear model in the linear range, the friction ellipse and load transfer, Ackermann geometry."""

from __future__ import annotations

import math
import re
import warnings

import numpy as np
import pytest

from pacejka_reference import PAC2002_235_60R16, tire_forces
from vdm_traffic import maneuvers
from vdm_traffic.errors import InputError
from vdm_traffic.vehicle.backend import ArrayOps, FloatOps
from vdm_traffic.vehicle.dynamics import derivatives
from vdm_traffic.vehicle.model import step
from vdm_traffic.vehicle.params import load_params, load_preset, preset_names, with_overrides
from vdm_traffic.vehicle.state import (GRAVITY, Controls, Road, VehicleState, compile_params, stack_params,
                                       stack_states)
from vdm_traffic.vehicle.tires import ackermann_angles, fiala, pacejka_axle

PACEJKA = load_preset("midsize-sedan-pacejka")
COEFFS = dict(PAC2002_235_60R16)  # the reference runs on the published set, typed independently of the preset
# the offsets (conicity / ply-steer shifts) of the published set, zeroed where a test needs a tire without them
SHIFTS = ("p_hx1", "p_hx2", "p_vx1", "p_vx2", "p_hy1", "p_hy2", "p_vy1", "p_vy2", "r_hx1", "r_hy1", "r_hy2", "r_vy1",
          "r_vy2")


def fiala_closed_form(alpha: float, c: float, mu_fz: float) -> float:
    """Fiala lateral force (Pacejka ch. 3; Hindiyeh & Gerdes eq. 3) with tan(alpha) the slip, + for + slip."""
    z = alpha
    if abs(z) >= 3 * mu_fz / c:
        return math.copysign(mu_fz, z)
    return c * z - c * c / (3 * mu_fz) * abs(z) * z + c ** 3 / (27 * mu_fz ** 2) * z ** 3


@pytest.mark.parametrize("mu_fz", [500.0, 4000.0, 9000.0])
def test_fiala_matches_its_closed_form(mu_fz):
    c = 110000.0
    for s in np.linspace(-0.4, 0.4, 801):
        force, slope = fiala(float(s), c, mu_fz, FloatOps)
        assert force == pytest.approx(fiala_closed_form(float(s), c, mu_fz), rel=1e-12, abs=1e-9)
        # slope: derivative of the closed form (central difference)
        h = 1e-7
        numeric = (fiala_closed_form(s + h, c, mu_fz) - fiala_closed_form(s - h, c, mu_fz)) / (2 * h)
        assert slope == pytest.approx(numeric, rel=1e-4, abs=1e-3 * c)
    # saturation exactly at tan(alpha_sl) = 3 mu F_z / C_alpha
    s_sl = 3 * mu_fz / c
    assert fiala(s_sl, c, mu_fz, FloatOps)[0] == pytest.approx(mu_fz, rel=1e-12)
    assert fiala(0.999 * s_sl, c, mu_fz, FloatOps)[0] < mu_fz
    # arrays give the same numbers
    s = np.linspace(-0.3, 0.3, 61)
    np.testing.assert_allclose(fiala(s, c, mu_fz, ArrayOps)[0], [fiala_closed_form(v, c, mu_fz) for v in s],
                               rtol=1e-12, atol=1e-9)


def test_the_preset_carries_the_published_coefficient_set():
    """Every [pacejka] value of midsize-sedan-pacejka is the published file's (pacejka_reference), and its
    cornering stiffnesses are that set's |K_y| at the static tire loads (the inverse model's feed-forward)."""
    assert PACEJKA.pacejka.model_dump() == COEFFS
    for fz, c in zip(PACEJKA.static_tire_loads(), (PACEJKA.cornering_stiffness_front, PACEJKA.cornering_stiffness_rear)):
        ky = abs(COEFFS["p_ky1"] * COEFFS["fz0"] * math.sin(2 * math.atan(fz / (COEFFS["p_ky2"] * COEFFS["fz0"]))))
        assert c == pytest.approx(ky, rel=1e-3)


@pytest.mark.parametrize("fz_axle", [3000.0, 6000.0, 8717.0, 11000.0])
@pytest.mark.parametrize("lam", [1.0, 0.5])
def test_pacejka_matches_an_independent_implementation(fz_axle, lam):
    """The model's axle = 2 x the reference tire at half the axle load, alpha = -s, within 1 %."""
    p = PACEJKA.pacejka.numbers()
    for s in (-0.25, -0.1, -0.04, -0.01, 0.005, 0.02, 0.06, 0.15, 0.3):
        for usage in (-0.9, -0.5, -0.1, 0.0, 0.2, 0.6, 1.3):  # demanded F_x / (mu F_z); beyond 1: capped at the peak
            demand = usage * lam * fz_axle
            fy, fx, _ = pacejka_axle(s, demand, fz_axle, lam, p, FloatOps)
            ref_y, ref_x = tire_forces(-s, 0.5 * demand, 0.5 * fz_axle, COEFFS, lam)
            assert fy == pytest.approx(2 * ref_y, rel=0.01, abs=2.0), (s, usage)
            assert fx == pytest.approx(2 * ref_x, rel=0.01, abs=2.0), (s, usage)


def test_pacejka_saturates_where_mu_fz_says():
    """Pure lateral slip: the peak axle force is 2 D_y = 2 mu_y(F_z) F_z (+ the small vertical shift)."""
    p = PACEJKA.pacejka.numbers()
    for fz_axle in (4000.0, 8717.0):
        fz = 0.5 * fz_axle
        dfz = fz / COEFFS["fz0"] - 1
        d_y = (COEFFS["p_dy1"] + COEFFS["p_dy2"] * dfz) * fz
        s_v = fz * (COEFFS["p_vy1"] + COEFFS["p_vy2"] * dfz)
        peak = max(pacejka_axle(float(s), 0.0, fz_axle, 1.0, p, FloatOps)[0] for s in np.linspace(0, 0.5, 2001))
        # at F_x = 0 the combined weight G_yk is ~1 and S_Vyk ~0 (kappa ~ 0)
        assert peak == pytest.approx(2 * (d_y + s_v), rel=0.01)
        # on a road with half the friction the peak halves (lambda_mu)
        half = max(pacejka_axle(float(s), 0.0, fz_axle, 0.5, p, FloatOps)[0] for s in np.linspace(0, 0.5, 2001))
        assert half == pytest.approx(0.5 * peak, rel=0.02)


def _linear_twin(p, tire_model, **extra):
    return compile_params(with_overrides(p, {"tire_model": tire_model, **extra}))


def test_every_tire_model_gives_the_linear_results_in_the_linear_range():
    """Small steer at 20 m/s (slip ~ 2e-4 rad): fiala, pacejka (shifts zeroed, C_alpha = |K_y| at the static
    loads), saturating: steady yaw rate and lateral acceleration within 0.5 % of the linear tires."""
    no_shift = {**COEFFS, **dict.fromkeys(SHIFTS, 0.0)}
    fz_front, fz_rear = PACEJKA.static_tire_loads()
    ky = [abs(COEFFS["p_ky1"] * COEFFS["fz0"] * math.sin(2 * math.atan(fz / (COEFFS["p_ky2"] * COEFFS["fz0"]))))
          for fz in (fz_front, fz_rear)]
    base = with_overrides(PACEJKA, {"pacejka": no_shift, "cornering_stiffness_front": ky[0],
                                    "cornering_stiffness_rear": ky[1]})
    reference = maneuvers.step_steer(_linear_twin(base, "linear"), 20.0, 0.0004).summary
    for tires in ("saturating", "fiala", "pacejka"):
        got = maneuvers.step_steer(_linear_twin(base, tires), 20.0, 0.0004).summary
        for key in ("steady_yaw_rate_radps", "steady_lateral_acceleration_mps2", "steady_sideslip_rad"):
            assert got[key] == pytest.approx(reference[key], rel=0.005), (tires, key)


def test_linear_and_saturating_unchanged_by_the_new_fields(sedan_mp):
    """Files without cog_height/steering load as before: the defaults do not act on linear/saturating."""
    p = load_preset("midsize-sedan")
    high = compile_params(with_overrides(p, {"cog_height": 1.2}))
    for tires in ("linear", "saturating"):
        a = compile_params(with_overrides(p, {"tire_model": tires}))
        b = compile_params(with_overrides(p, {"tire_model": tires, "cog_height": 1.2}))
        s = VehicleState(0.0, 0.0, 0.0, 20.0, 0.0, 0.0, 3)
        for c in (Controls(0.0, 1.0, 0.3), Controls(1.0, 0.0, -0.2)):
            assert step(s, c, a, Road(), 0.5) == step(s, c, b, Road(), 0.5)
    assert high.cog_height == 1.2 and sedan_mp.cog_height == pytest.approx(0.38 * 1.45)


@pytest.mark.parametrize("brake", [0.0, 0.3, 0.6])
def test_braking_in_a_turn_loses_lateral_force_as_the_friction_ellipse_says(brake):
    """Fiala, front axle sliding (large steer): F_yf = mu F_zf sqrt(1 - (F_x / mu m g)^2) with
    F_zf = m g l_r / L - m a_x h / L, a_x from the longitudinal forces of the same evaluation."""
    p = with_overrides(load_preset("midsize-sedan"), {"tire_model": "fiala", "cog_height": 0.6})
    mp = compile_params(p)
    state = VehicleState(0.0, 0.0, 0.0, 15.0, 0.0, 0.0, 2)
    _, f = derivatives(state, Controls(0.0, brake, 1.0), mp)  # delta = 0.6 rad: far beyond alpha_sl
    weight, mu, h, big_l = p.mass * GRAVITY, p.friction_coefficient, 0.6, p.lf + p.lr
    f_x = f.drive - f.brake - f.aero - f.roll - f.grade
    tire = f.drive - f.brake - f.roll
    fz_front = weight * p.lr / big_l - f_x * h / big_l
    assert f.lateral_front == pytest.approx(mu * fz_front * math.sqrt(1 - (tire / (mu * weight)) ** 2), rel=1e-9)
    if brake:  # the load moved forward by m a_x h / L
        assert fz_front - weight * p.lr / big_l == pytest.approx(-p.mass * (f_x / p.mass) * h / big_l)
        assert fz_front > weight * p.lr / big_l


def test_load_transfer_moves_the_pacejka_grip():
    """Under braking the front axle carries m |a_x| h / L more: its saturated force rises with the MF's load law."""
    mp = compile_params(PACEJKA)
    state = VehicleState(0.0, 0.0, 0.0, 15.0, 0.0, 0.0, 2)
    _, coast = derivatives(state, Controls(0.0, 0.0, 0.0), mp)
    _, braking = derivatives(state, Controls(0.0, 0.6, 0.0), mp)
    big_l, h = PACEJKA.lf + PACEJKA.lr, PACEJKA.cog_height
    p = PACEJKA.pacejka.numbers()
    for f in (coast, braking):
        f_x = f.drive - f.brake - f.aero - f.roll - f.grade
        fz_f = PACEJKA.mass * GRAVITY * PACEJKA.lr / big_l - f_x * h / big_l
        # the axle force at zero slip equals the tire's at that load: F_z entered through the transfer
        tire = f.drive - f.brake - f.roll
        fx_front = tire * fz_f / (PACEJKA.mass * GRAVITY)
        assert f.lateral_front == pytest.approx(pacejka_axle(0.0, fx_front, fz_f, 1.0, p, FloatOps)[0], rel=1e-9)


def _steady_state(p, delta: float, vx: float) -> tuple[float, float]:
    """Steady cornering of the bicycle at speed vx and wheel angle delta with the reference MF tires:
    (lateral acceleration r v_x, yaw rate), solving v_y' = r' = v_x' = 0 for (v_y, r, F_drive)."""
    from scipy.optimize import fsolve

    m, lf, lr, h = p.mass, p.lf, p.lr, p.cog_height
    big_l, weight = lf + lr, m * GRAVITY
    aero = 0.5 * p.air_density * p.area * p.drag_coefficient * vx * vx
    roll = p.rolling_resistance * weight

    def residual(z):
        vy, r, drive = z
        f_x = drive - aero - roll
        tire = drive - roll
        fz = (weight * lr / big_l - f_x * h / big_l, weight * lf / big_l + f_x * h / big_l)
        demand = (tire * fz[0] / weight, tire - tire * fz[0] / weight)
        slips = (delta - (vy + lf * r) / vx, -(vy - lr * r) / vx)
        fy, fx = zip(*(tire_forces(-s, 0.5 * d, 0.5 * z_, COEFFS) for s, d, z_ in zip(slips, demand, fz)))
        fyf, fyr = 2 * fy[0], 2 * fy[1]
        return [(fyf + fyr) / m - r * vx, (lf * fyf - lr * fyr) / 1000.0,
                (f_x + 2 * (fx[0] + fx[1]) - tire) / m + r * vy]

    guess = [0.0, vx * delta / big_l, aero + roll]
    (vy, r, _), info, ok, _ = fsolve(residual, guess, full_output=True, xtol=1e-12)
    assert ok == 1
    return r * vx, r


def test_pacejka_steady_lateral_acceleration_in_a_slow_ramp_steer():
    """Slow ramp steer at 20 m/s, speed held: the road-wheel angle grows as 0.3 deg exp(0.1 t) (a constant
    relative rate, so the yaw dynamics' lag, ~0.1 s, costs ~1 % everywhere instead of swamping the small
    angles). The simulated lateral acceleration matches the steady state of the reference tires (solved
    below) within 5 % from the linear range to beyond 0.8 g."""
    mp = compile_params(PACEJKA)
    speed, delta0, growth = 20.0, math.radians(0.3), 0.1
    pedals = maneuvers._speed_holder(speed, mp, Road(), 0.01)

    def driver(t, s):
        return Controls(*pedals(s), delta0 * math.exp(growth * t) / mp.max_steer)

    start = VehicleState(0.0, 0.0, 0.0, speed, 0.0, 0.0, 3)
    tab = maneuvers.simulate(mp, start, driver, 36.0, 0.01,
                             stop=lambda t, s: abs(s.yaw_rate * s.vx) > 0.95 * GRAVITY)
    checked, errors = [], []
    for i in range(300, len(tab["t"]), 50):
        ay = tab["ay"][i]
        if not 0.05 * GRAVITY <= ay <= 0.9 * GRAVITY:
            continue
        ref, _ = _steady_state(PACEJKA, float(tab["delta"][i]), float(tab["vx"][i]))
        assert ay == pytest.approx(ref, rel=0.05), (tab["t"][i], ay / GRAVITY)
        errors.append(ay / ref - 1.0)
        checked.append(ay / GRAVITY)
    assert min(checked) < 0.15 and max(checked) > 0.8  # the linear range to beyond 0.8 g
    print(f"ramp steer: a_y {min(checked):.2f}-{max(checked):.2f} g, worst error {max(map(abs, errors)):.2%}")


def test_fiala_caps_the_lateral_acceleration_at_mu_g():
    """Steady circle beyond the limit on a mu = 0.5 road: |a_y| settles at <= mu g (brush tires), close to it."""
    mp = compile_params(with_overrides(load_preset("midsize-sedan"), {"tire_model": "fiala"}))
    s = VehicleState(0.0, 0.0, 0.0, 20.0, 0.0, 0.0, 3)
    ays = []
    for _ in range(30):
        s, f = step(s, Controls(0.0, 0.0, 0.15), mp, Road(mu=0.5), 0.1)
        ays.append(abs(f.ay))
    assert max(ays) <= 0.5 * GRAVITY * 1.02 and max(ays) > 0.4 * GRAVITY


def test_ackermann_geometry():
    big_l, w = 2.7, 1.57
    for delta in (-0.5, -0.1, 0.02, 0.3, 0.6):
        inner, outer = ackermann_angles(delta, big_l, w, FloatOps)
        assert abs(inner) > abs(delta) > abs(outer) and inner * delta > 0 and outer * delta > 0
        # cot(delta_out) - cot(delta_in) = w / L (Jazar ch. 7) and both point at R = L / tan(delta)
        assert 1 / math.tan(abs(outer)) - 1 / math.tan(abs(inner)) == pytest.approx(w / big_l, rel=1e-12)
        radius = big_l / math.tan(abs(delta))
        assert math.tan(abs(inner)) == pytest.approx(big_l / (radius - w / 2), rel=1e-12)
    assert ackermann_angles(0.0, big_l, w, FloatOps) == (0.0, 0.0)
    # the bicycle steers with their mean: at small angles the same as parallel, at lock a little more
    mp_a = compile_params(with_overrides(load_preset("midsize-sedan"), {"steering": "ackermann"}))
    mp_p = compile_params(load_preset("midsize-sedan"))
    s = VehicleState(0.0, 0.0, 0.0, 3.0, 0.0, 0.0, 0)
    d_a, _ = derivatives(s, Controls(0.0, 0.0, 1.0), mp_a)
    d_p, _ = derivatives(s, Controls(0.0, 0.0, 1.0), mp_p)
    inner, outer = ackermann_angles(0.6, 2.7, 0.85 * 1.85, FloatOps)
    assert d_a.vy != d_p.vy and mp_a.track_width == pytest.approx(0.85 * 1.85)
    assert 0.5 * (inner + outer) == pytest.approx(0.6, rel=0.03) and 0.5 * (inner + outer) > 0.6


def test_mixed_batch_equals_single_vehicles():
    """stack_params with every tire model and steering: the numpy batch equals each vehicle on floats."""
    variants = [("linear", "parallel"), ("saturating", "parallel"), ("fiala", "ackermann"), ("pacejka", "parallel"),
                ("fiala", "parallel"), ("pacejka", "ackermann")]
    mps = [compile_params(with_overrides(PACEJKA, {"tire_model": t, "steering": st})) for t, st in variants]
    states = [VehicleState(0.0, 0.0, 0.1 * i, 8.0 + 3 * i, 0.1, 0.05, 1) for i in range(len(mps))]
    controls = [Controls(0.3, 0.0, 0.4), Controls(0.0, 0.6, -0.5), Controls(0.5, 0.0, 0.8), Controls(0.0, 0.9, 0.3),
                Controls(0.2, 0.2, -0.9), Controls(1.0, 0.0, 0.6)]
    batch = stack_states(states)
    bc = Controls(*(np.array(col) for col in zip(*controls)))
    bmp = stack_params(mps)
    singles = list(states)
    for _ in range(20):
        batch, _ = step(batch, bc, bmp, Road(), 0.1)
        singles = [step(s, c, mp, Road(), 0.1)[0] for s, c, mp in zip(singles, controls, mps)]
    for i, s in enumerate(singles):
        np.testing.assert_allclose([v[i] for v in batch[:6]], s[:6], rtol=1e-9, atol=1e-9)


def test_friction_consistency_warning(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in preset_names():  # shipped presets do not warn, whatever the tire model
            for tires in ("saturating", "fiala", "pacejka"):
                with_overrides(load_preset(name), {"tire_model": tires, "pacejka": COEFFS})
    text = (tmp_path / "stiff.toml")
    body = PACEJKA.model_dump(exclude_none=True)
    body.pop("pacejka")
    lines = [f"{k} = {v!r}".replace("'", '"') for k, v in body.items() if not isinstance(v, dict)]
    lines[lines.index('tire_model = "pacejka"')] = 'tire_model = "fiala"'
    lines = [ln.replace("cornering_stiffness_front = 79460.0", "cornering_stiffness_front = 600000.0") for ln in lines]
    tq = body["torque_curve"]
    lines.append(f"torque_curve = {{ rpm = {tq['rpm']}, torque = {tq['torque']} }}")
    text.write_text("\n".join(lines) + "\n")
    with pytest.warns(UserWarning, match=r"stiff\.toml: front tires: .* saturation slip angle .* 1\.[0-9] deg"):
        load_params(text)


@pytest.mark.parametrize("change, field", [
    ({"tire_model": "pacejka", "pacejka": None}, "pacejka"),
    ({"pacejka": {**COEFFS, "p_ky1": 21.92}}, "pacejka.p_ky1"),
    ({"pacejka": {**COEFFS, "p_cx1": 0.8}}, "pacejka.p_cx1"),
    ({"pacejka": {k: v for k, v in COEFFS.items() if k != "r_by1"}}, "pacejka.r_by1"),
    ({"pacejka": {**COEFFS, "q_sy1": 0.01}}, "pacejka.q_sy1"),
    ({"cog_height": 5.0}, "cog_height"),
    ({"steering": "rack"}, "steering"),
    ({"track_width": 2.5}, "track_width"),
])
def test_bad_tire_fields_are_one_line_errors(change, field):
    data = PACEJKA.model_dump(exclude_none=True)
    data.update({k: v for k, v in change.items() if v is not None})
    for k, v in change.items():
        if v is None:
            data.pop(k)
    with pytest.raises(InputError) as err:
        with_overrides(load_preset("midsize-sedan"), data, source="car.toml")
    message = str(err.value)
    assert "\n" not in message and message.startswith("car.toml") and field.split(".")[-1] in message


def test_magic_formula_set_checked_for_consistency_too():
    """A [pacejka] set whose own K_y and mu_y imply a 1.5 deg saturation angle warns, naming the table."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with_overrides(PACEJKA, {"pacejka": {**COEFFS, "p_ky1": -150.0}}, source="car.toml")
    messages = [str(w.message) for w in caught]
    assert len(messages) == 2 and all("\n" not in m for m in messages)
    assert re.match(r"car\.toml \[pacejka\]: front tires: mu_y 1\.07 and \|K_y\| .* = 1\.5 deg", messages[0])
    assert messages[1].startswith("car.toml [pacejka]: rear tires: mu_y 1.12")


def test_pulling_away_at_full_lock_delivers_the_drive_force():
    """From rest at full lock (the kinematic region: slip angles mean nothing), fiala and pacejka deliver the
    drive force: v_x(0.1 s) = (F_drive - F_roll) / m 0.1 s (idle torque, clutch slipping) within 1 %. Linear
    tires' at-rest force C_f delta (~60 kN, unbounded) leaks through the blend weight (w ~ 0.003 at rest) as a
    cornering drag w C_f delta sin(delta) / m ~ 0.07 m/s^2: within 5 %. Far outside the fitted range (alpha
    = 0.6 rad) the combined weight does not reverse F_x."""
    for tires, rel in (("fiala", 0.01), ("pacejka", 0.01), ("linear", 0.05)):
        mp = compile_params(with_overrides(PACEJKA, {"tire_model": tires}))
        s = VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0)
        got, forces = step(s, Controls(0.5, 0.0, 1.0), mp, Road(), 0.1)
        want = (forces.drive - forces.roll) / mp.mass * 0.1
        assert got.vx == pytest.approx(want, rel=rel) and got.vx < want  # the cornering drag only slows
    fy, fx, _ = pacejka_axle(-0.6, 3000.0, 8000.0, 1.0, PACEJKA.pacejka.numbers(), FloatOps)
    assert fx >= 0.0
