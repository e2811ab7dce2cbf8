"""Limit manoeuvres (ramp steer, ISO 3888-2 lane change, ISO 7975 braking in a turn) against known answers.

Every manoeuvre runs with linear tires and with friction-limited ("saturating") ones; the model
is used through its public interface only, so these hold for any tire model with a linear range.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from conftest import linear_reference, vehicle
from vdm_traffic import lane_change as lc
from vdm_traffic.limit_maneuvers import DEG_PER_G, brake_in_turn, closed_form_understeer, ramp_steer
from vdm_traffic.vehicle.integrate import DEFAULT_MAX_SUBSTEP
from vdm_traffic.vehicle.params import load_preset
from vdm_traffic.vehicle.state import GRAVITY, Road

G = GRAVITY


def _body(name: str = "midsize-sedan") -> lc.Body:
    p = load_preset(name)
    return lc.body_of(p.length, p.width, p.lf + p.front_overhang)


@pytest.mark.parametrize("name", ["midsize-sedan", "suv", "city-car"])
@pytest.mark.parametrize("tires", ["linear", "saturating"])
def test_ramp_steer_understeer_gradient_is_the_closed_form(name, tires):
    """Rajamani eq. 3.15: K = m / L (l_r / C_f - l_f / C_r), from the linear part of the ramp (within 2 %)."""
    p = load_preset(name)
    k_ref = linear_reference(p)["K"]
    res = ramp_steer(vehicle(name, tire_model=tires), 22.0)
    s = res.summary
    assert s["understeer_gradient_rad_per_mps2"] == pytest.approx(k_ref, rel=0.02)
    assert s["understeer_gradient_deg_per_g"] == pytest.approx(math.degrees(k_ref) * G, rel=0.02)
    assert s["understeer_gradient_linear_tires_deg_per_g"] == pytest.approx(math.degrees(k_ref) * G, rel=1e-9)
    assert s["fit_lateral_acceleration_range_mps2"][1] <= 4.0 + 1e-9
    # handling diagram: delta - L/R rises by K per m/s^2 in the linear range (the ramp's lag is a constant)
    first, third = s["handling_diagram"][0], s["handling_diagram"][2]
    slope = math.radians(third["understeer_deg"] - first["understeer_deg"]) / (third["ay_mps2"] - first["ay_mps2"])
    assert slope == pytest.approx(k_ref, rel=0.03)


def test_ramp_steer_limits():
    """Friction-limited tires saturate at mu g (both axles' caps mu F_z are reached at a_y = mu g on the
    flat, less the friction used by the drive force); linear tires never saturate: a_y rises far beyond
    mu g until the front tires' cornering drag F_yf sin(delta) outgrows full throttle and the speed falls."""
    sat = ramp_steer(vehicle(tire_model="saturating"), 20.0).summary
    assert sat["limit"] == "lateral acceleration stopped rising"
    assert sat["max_lateral_acceleration_mps2"] == pytest.approx(0.9 * G, rel=0.01)
    low = ramp_steer(vehicle(tire_model="saturating"), 20.0, steer_rate_deg=0.5, road=Road(mu=0.3)).summary
    assert low["max_lateral_acceleration_mps2"] == pytest.approx(0.3 * G, rel=0.02)
    assert low["road_wheel_angle_at_max_lateral_deg"] < sat["road_wheel_angle_at_max_lateral_deg"]
    lin = ramp_steer(vehicle(), 20.0, steer_rate_deg=2.0)
    peak = int(np.argmax(lin.table["ay"]))
    assert lin.summary["max_lateral_acceleration_mps2"] > 2.0 * 0.9 * G  # no friction limit
    assert lin.table["throttle"][peak] == 1.0 and lin.table["vx"][peak] < 0.9 * 20.0  # the drive gave out
    ref = lin.table["f_yf"][peak] * math.sin(lin.table["delta"][peak])  # the cornering drag at the peak, N
    assert ref > lin.table["f_drive"][peak] - lin.table["f_aero"][peak] - lin.table["f_roll"][peak]
    # right-hand ramp: the mirror image
    right = ramp_steer(vehicle(tire_model="saturating"), 20.0, left=False).summary
    assert right["understeer_gradient_deg_per_g"] == pytest.approx(sat["understeer_gradient_deg_per_g"], rel=1e-6)
    assert np.min(ramp_steer(vehicle(tire_model="saturating"), 20.0, left=False).table["ay"]) < -8.0


def test_ramp_steer_oversteer_diverges():
    """K < 0 (weak rear tires), friction-limited: the yaw motion diverges at the limit."""
    mp = vehicle(tire_model="saturating", cornering_stiffness_rear=25000.0)
    assert closed_form_understeer(mp) < 0
    s = ramp_steer(mp, 12.0).summary  # well below the critical speed sqrt(-L / K) = 25.5 m/s
    assert s["understeer_gradient_rad_per_mps2"] == pytest.approx(closed_form_understeer(mp), rel=0.02)
    assert s["limit"] in ("yaw rate diverged", "lateral acceleration stopped rising")
    # linear tires above the critical speed sqrt(-L / K) = 25.5 m/s: no steady state, the yaw rate diverges
    k = closed_form_understeer(vehicle(cornering_stiffness_rear=25000.0))
    assert math.sqrt(-mp.wheelbase / k) < 28.0
    fast = ramp_steer(vehicle(cornering_stiffness_rear=25000.0), 28.0).summary
    assert fast["limit"] == "yaw rate diverged"
    assert math.isnan(fast["understeer_gradient_deg_per_g"]) and fast["understeer_fit"].startswith("not fitted")


def _lateral_reference(mp, tab, t0, t1, delta):
    """Rajamani (2.21)-(2.28) with linear tires integrated independently (RK45, tight tolerances) under
    the speed v_x(t) the model drove, from the model's (v_y, r) at t0, steer held at delta."""
    t, vx = tab["t"], tab["vx"]
    m, iz, lf, lr, cf, cr = mp.mass, mp.inertia_z, mp.lf, mp.lr, mp.c_front, mp.c_rear

    def rhs(ti, z):
        vy, r = z
        u = np.interp(ti, t, vx)
        fyf = cf * (delta - (vy + lf * r) / u)
        fyr = -cr * (vy - lr * r) / u
        return [(fyf + fyr) / m - r * u, (lf * fyf - lr * fyr) / iz]

    z0 = [float(np.interp(t0, t, tab["vy"])), float(np.interp(t0, t, tab["yaw_rate"]))]
    sol = solve_ivp(rhs, (t0, t1), z0, rtol=1e-10, atol=1e-12, dense_output=True)
    vy, r = sol.y[:, -1]
    return r, rhs(t1, [vy, r])[0] + r * np.interp(t1, t, vx)


@pytest.mark.parametrize("decel", [2.0, 4.0, 6.0])
def test_brake_in_turn_linear_tires_against_independent_integration(decel):
    mp = vehicle()
    res = brake_in_turn(mp, radius=100.0, lateral_accel=5.0, decel=decel)
    s, tab = res.summary, res.table
    assert s["initial_speed_mps"] == pytest.approx(math.sqrt(500.0), rel=0.01)
    assert s["initial_lateral_acceleration_mps2"] == pytest.approx(5.0, rel=0.02)
    assert s["driven_radius_m"] == pytest.approx(100.0, rel=0.01)
    t_b, t_n = s["brake_onset_s"], s["t_n_s"]
    onset = int(np.searchsorted(tab["t"], t_b)) + 1  # a row's controls are those of the step that ended there
    assert np.all(tab["throttle"][onset:] == 0.0) and np.all(tab["brake"][onset:] == s["brake_pedal"])
    assert np.ptp(tab["steer"][onset:]) == 0.0  # steer held
    r_ref, _ = _lateral_reference(mp, tab, t_b, t_b + t_n, float(tab["delta"][onset]))
    assert s["yaw_rate_at_t_n_radps"] == pytest.approx(r_ref, rel=0.005)
    # a row's forces and accelerations are those at the start of the step's last substep (10 ms earlier)
    _, ay_ref = _lateral_reference(mp, tab, t_b, t_b + t_n - DEFAULT_MAX_SUBSTEP, float(tab["delta"][onset]))
    assert s["lateral_acceleration_at_t_n_mps2"] == pytest.approx(ay_ref, rel=0.005)
    # the brake pedal gives the deceleration asked for at onset (aero, rolling and cornering drag included)
    assert s["mean_deceleration_to_t_n_mps2"] == pytest.approx(decel, rel=0.03)
    # quasi-steady closed form (Rajamani 3.15 with the steer held): curvature r / v = delta / (L + K v^2),
    # so an understeering car tightens its line as it slows; lag of the yaw response < 2 %
    k, wheelbase = closed_form_understeer(mp), mp.wheelbase
    v0, vn = s["initial_speed_mps"], s["speed_at_t_n_mps"]
    assert s["path_curvature_ratio"] == pytest.approx((wheelbase + k * v0**2) / (wheelbase + k * vn**2), rel=0.02)
    assert s["path_deviation_m"] > 0.0  # inside the steady circle


def test_brake_in_turn_friction_circle():
    """Within the friction circle saturating tires give the linear answer; beyond it the lateral force
    is what the friction circle leaves, |a_y| <= sqrt((mu g)^2 - a_x^2), and the car runs wide."""
    lin = brake_in_turn(vehicle(), decel=3.0).summary
    sat = brake_in_turn(vehicle(tire_model="saturating"), decel=3.0).summary
    assert sat["yaw_rate_at_t_n_radps"] == pytest.approx(lin["yaw_rate_at_t_n_radps"], rel=0.005)
    mu = 0.65
    hard = brake_in_turn(vehicle(tire_model="saturating"), lateral_accel=5.0, brake=1.0, road=Road(mu=mu))
    m = vehicle().mass
    tab = hard.table
    after = tab["t"] > hard.summary["brake_onset_s"]
    assert np.allclose(tab["f_brake"][after], mu * m * G)  # the brake force is friction-capped
    f_x = tab["f_drive"] - tab["f_aero"] - tab["f_brake"] - tab["f_roll"] - tab["f_grade"]
    share = np.sqrt(1.0 - np.minimum(np.abs(f_x) / (mu * m * G), 1.0) ** 2)
    assert np.all(np.abs(tab["f_yf"] + tab["f_yr"])[after] <= mu * m * G * share[after] + 1e-6)
    assert hard.summary["lateral_acceleration_ratio"] < 0.2 < lin["lateral_acceleration_ratio"]
    assert hard.summary["path_deviation_m"] < 0.0 < lin["path_deviation_m"]


def test_iso_3888_2_track_dimensions():
    """ISO 3888-2:2011 Table 1 for a 1.85 m car: lane widths 1.1 b + 0.25, b + 1, 1.3 b + 0.25 (>= 3 m)."""
    s1, s3, s5 = lc.track(1.85)
    assert (s1.x_start, s1.x_end, s3.x_start, s3.x_end, s5.x_start, s5.x_end) == (0.0, 12.0, 25.5, 36.5, 49.0, 61.0)
    assert s1.y_left - s1.y_right == pytest.approx(2.285)
    assert s3.y_left - s3.y_right == pytest.approx(2.85)
    assert s3.y_right - s1.y_left == pytest.approx(1.0)
    assert s5.y_left - s5.y_right == pytest.approx(3.0)  # 1.3 x 1.85 + 0.25 = 2.655 < 3 m
    assert s5.y_right == s1.y_right
    assert lc.track(2.2)[2].y_left - lc.track(2.2)[2].y_right == pytest.approx(3.11)


def test_cone_hits_geometry():
    """A 4 x 2 m body at the lane's centre hits nothing; moved so its corner pokes 5 cm over the left
    line (or yawed so the corner crosses it) it hits that line; past the section no hit."""
    body = lc.Body(2.0, 2.0, 2.0)
    sec = (lc.Section(1, 0.0, 12.0, -1.5, 1.5),)

    def hits(x, y, yaw):
        tab = {k: np.array([v]) for k, v in (("t", 0.0), ("x", x), ("y", y), ("yaw", yaw))}
        return lc.cone_hits(tab, body, sec)

    assert hits(6.0, 0.0, 0.0) == []
    assert [h["limit"] for h in hits(6.0, 0.55, 0.0)] == ["left"]
    assert [h["limit"] for h in hits(6.0, -0.55, 0.0)] == ["right"]
    # yawed by theta at the centre: the front-left corner is at y = 2 sin(theta) + cos(theta)
    theta = math.asin(1.5 / math.sqrt(5.0)) - math.atan2(1.0, 2.0) + 0.01  # just beyond y = 1.5
    assert [h["limit"] for h in hits(6.0, 0.0, theta)] == ["left", "right"]  # and the rear-right corner
    assert [h["limit"] for h in hits(6.0, 0.0, theta - 0.02)] == []
    # the rear of the body still straddles the gate cone at x = 12 while the CoG has left: a hit
    assert [h["limit"] for h in hits(13.5, 1.0, 0.0) if h["limit"] != "gate"] == ["left"]


@pytest.mark.parametrize("tires", ["linear", "saturating"])
def test_double_lane_change_low_speed_passes_absurd_speed_fails(tires):
    mp, body = vehicle(tire_model=tires), _body()
    slow = lc.double_lane_change(mp, body, speed=8.0).summary
    assert slow["passed"] and slow["first_hit"] == "none"
    # the accelerator is released at the entry gate: coasting from there
    tab = lc.double_lane_change(mp, body, speed=8.0).table
    on_course = np.flatnonzero(tab["x"] + body.front >= 0.0)[1:]  # a row's controls: the step that ended there
    assert np.all(tab["throttle"][on_course] == 0.0) and np.all(tab["brake"][on_course] == 0.0)
    assert slow["speed_at_entry_gate_mps"] == pytest.approx(8.0, rel=0.01)
    absurd = lc.double_lane_change(vehicle(tire_model="saturating"), body, speed=40.0).summary
    assert not absurd["passed"] and absurd["first_hit"] != "none"
    assert absurd["peak_lateral_acceleration_mps2"] <= 0.9 * G * 1.01  # friction-limited


def test_double_lane_change_max_speed_falls_with_friction():
    body = _body()
    high = lc.double_lane_change(vehicle(tire_model="saturating", friction_coefficient=1.0), body).summary
    low = lc.double_lane_change(vehicle(tire_model="saturating", friction_coefficient=0.3), body).summary
    assert low["max_entry_speed_passed_mps"] < high["max_entry_speed_passed_mps"]
    for s in (high, low):
        assert s["passed"]
        assert s["first_failing_speed_mps"] - s["max_entry_speed_passed_mps"] <= s["resolution_mps"]
        assert s["peak_lateral_acceleration_mps2"] <= s["max_entry_speed_passed_mps"] ** 2 * 0.2  # sane
        assert any(not r["passed"] for r in s["runs"]) and any(r["passed"] for r in s["runs"])
    # at the limit the car uses about the grip there is (a_y peak within 20 % of mu g)
    assert high["peak_lateral_acceleration_mps2"] == pytest.approx(1.0 * G, rel=0.2)
    assert low["peak_lateral_acceleration_mps2"] == pytest.approx(0.3 * G, rel=0.2)


def test_double_lane_change_search_ends():
    """No speed passes on ice (a result, nan); linear tires pass everything up to a low v_max."""
    body = _body()
    ice = lc.double_lane_change(vehicle(tire_model="saturating", friction_coefficient=0.05), body).summary
    assert math.isnan(ice["max_entry_speed_passed_mps"]) and not ice["passed"]
    assert ice["search"].startswith("not even") and ice["runs"] == [{"speed_mps": 5.0, "passed": False}]
    easy = lc.double_lane_change(vehicle(), body, v_max=12.5).summary
    assert easy["max_entry_speed_passed_mps"] == 12.5 and easy["passed"] and "above it" in easy["search"]
    assert [r["speed_mps"] for r in easy["runs"]] == [5.0, 7.5, 10.0, 12.5]


def test_understeer_units():
    assert DEG_PER_G == pytest.approx(180.0 / math.pi * 9.80665)


# --- the command line ---------------------------------------------------------------------------

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("args", [
    ["ramp-steer", "--speed", "20", "--set", 'tire_model="saturating"'],
    ["double-lane-change", "--speed", "12"],
    ["brake-in-turn", "--radius", "80", "--lateral-accel", "4", "--decel", "3"],
    ["brake-in-turn", "--brake", "0.3"],
    ["step-steer", "--speed", "20", "--steer", "0.02"],
])
def test_limit_maneuvers_write_table_and_plot(tmp_path, capsys, args):
    from vdm_traffic.cli import main
    from vdm_traffic.schema import MANEUVER_COLUMNS

    out, png = tmp_path / "m.csv", tmp_path / "m.png"
    assert main(["maneuver", args[0], "--preset", "midsize-sedan", *args[1:], "--out", str(out),
                 "--plot", str(png)]) == 0
    printed = capsys.readouterr().out
    assert f"{args[0]}:" in printed and f"wrote {png}" in printed
    header = out.read_text().splitlines()[0].replace('"', "").split(",")
    assert header == list(MANEUVER_COLUMNS)
    assert png.read_bytes()[:8] == PNG_MAGIC


def test_a_second_run_replaces_the_table_and_plot(tmp_path, capsys):
    from vdm_traffic.cli import main

    out, png = tmp_path / "r.csv", tmp_path / "r.png"
    argv = ["maneuver", "ramp-steer", "--preset", "suv", "--speed", "20", "--out", str(out), "--plot", str(png)]
    assert main(argv) == 0
    assert main(argv[:5] + ["25"] + argv[6:]) == 0, capsys.readouterr().err
    assert "speed_mps: 25" in capsys.readouterr().out
    assert float(out.read_text().splitlines()[1].split(",")[4]) == pytest.approx(25.0)  # vx of the new run


def test_double_lane_change_search_on_the_command_line(tmp_path, capsys):
    from vdm_traffic.cli import main

    out = tmp_path / "dlc.parquet"
    assert main(["maneuver", "double-lane-change", "--preset", "city-car", "--set", 'tire_model="saturating"',
                 "--mu", "0.5", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "max_entry_speed_passed_mps" in printed and "passed: True" in printed
    assert out.stat().st_size > 0


def _m(name: str, *extra: str, out: str = "OUT.csv") -> list[str]:
    return ["maneuver", name, "--preset", "midsize-sedan", "--out", out, *extra]


BAD = {
    "ramp needs speed": (_m("ramp-steer"), "maneuver ramp-steer needs --speed"),
    "ramp rate zero": (_m("ramp-steer", "--speed", "20", "--steer-rate", "0"), "--steer-rate must be a finite number in (0, 20] deg/s"),
    "ramp rate inf": (_m("ramp-steer", "--speed", "20", "--steer-rate", "inf"), "--steer-rate must be"),
    "ramp radius": (_m("ramp-steer", "--speed", "20", "--radius", "50"), "--radius does not apply"),
    "dlc steer": (_m("double-lane-change", "--steer", "0.1"), "--steer does not apply"),
    "dlc speed negative": (_m("double-lane-change", "--speed", "-1"), "--speed must be"),
    "bit decel and brake": (_m("brake-in-turn", "--decel", "3", "--brake", "0.3"), "give --decel or --brake, not both"),
    "bit brake big": (_m("brake-in-turn", "--brake", "2"), "--brake must be a finite number in (0, 1]"),
    "bit ay zero": (_m("brake-in-turn", "--lateral-accel", "0"), "--lateral-accel must be"),
    "bit decel beyond the brake": (_m("brake-in-turn", "--decel", "15"), "needs brake pedal"),
    "bit beyond grip": (_m("brake-in-turn", "--lateral-accel", "11", "--set", 'tire_model="saturating"'),
                        "could not be held"),
    "bit speed": (_m("brake-in-turn", "--speed", "20"), "--speed does not apply"),
    "steer rate for brake": (_m("brake", "--speed", "20", "--steer-rate", "1"), "--steer-rate does not apply"),
    "plot suffix": (_m("ramp-steer", "--speed", "20", "--plot", "PLOT.jpg"), "--plot"),
    "plot into a dir": (_m("ramp-steer", "--speed", "20", "--plot", "DIR.png"), "is a directory"),
    "unknown": (_m("moose-test"), "unknown manoeuvre 'moose-test'"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_limit_maneuver_options(tmp_path, capsys, case):
    from vdm_traffic.cli import main

    argv, fragment = BAD[case]
    (tmp_path / "DIR.png").mkdir()
    argv = [str(tmp_path / a) if a in ("OUT.csv", "PLOT.jpg", "DIR.png") else a for a in argv]
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err and fragment in lines[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["DIR.png"]  # nothing written
