"""Metrics on synthetic recordings with known answers (no SUMO), and one shipped run end to end."""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest

from vdm_traffic.errors import InputError
from vdm_traffic.metrics import (METRIC_UNITS, EmergencyBraking, Metric, ego_metrics, metrics_row,
                                 parse_emergency_brakings, run_metrics)
from vdm_traffic.recording import TRAJECTORY_COLUMNS, Recorder

DT = 0.1


def recording(n: int, dt: float = DT, ego: str = "ego", t0: float = 10.0, **columns) -> dict[str, np.ndarray]:
    """n rows of one ego, dt apart, with every column of TRAJECTORY_COLUMNS: a car at rest on lane
    'E0_0', no leader, settled-looking defaults; `columns` override (scalars are broadcast)."""
    t = t0 + dt * np.arange(n)
    base = {name: np.zeros(n) for name in TRAJECTORY_COLUMNS}
    base.update(t=t, ego=np.array([ego] * n, dtype=object), edge=np.array(["E0"] * n, dtype=object),
                lane=np.array(["E0_0"] * n, dtype=object), leader=np.array([""] * n, dtype=object),
                gap=np.full(n, np.nan), leader_speed=np.full(n, np.nan), gear=np.ones(n, dtype=np.int32),
                in_junction=np.zeros(n, bool), lane_change=np.zeros(n, bool), curve_limited=np.zeros(n, bool),
                lane_pos=10.0 + np.arange(n, dtype=float))
    for name, value in columns.items():
        assert name in TRAJECTORY_COLUMNS, name
        arr = np.asarray(value)
        base[name] = np.full(n, value, dtype=arr.dtype if arr.dtype != np.str_ else object) if arr.ndim == 0 else arr
    assert set(base) == set(TRAJECTORY_COLUMNS)
    return base


def straight(n: int, v: float, dt: float = DT, **columns) -> dict[str, np.ndarray]:
    """Constant speed v along +x."""
    t = dt * np.arange(n)
    return recording(n, dt, **{"x": v * t, "vx": v, "v_desired": v, **columns})


def test_constant_speed_straight():
    n, v, force = 201, 15.0, 400.0
    m = ego_metrics(straight(n, v, f_drive=force), DT)
    T = (n - 1) * DT
    assert m["travel_time_s"] == Metric("travel_time_s", pytest.approx(T), "s", True, "")
    assert m["distance_m"].value == pytest.approx(v * T)
    assert m["mean_speed_mps"].value == pytest.approx(v)
    assert m["energy_drive_j"].value == pytest.approx(force * v * T)
    assert m["energy_brake_j"].value == 0.0
    for name in ("accel_long_max_mps2", "accel_long_rms_mps2", "jerk_long_rms_mps3", "jerk_long_max_mps3",
                 "yaw_rate_max_radps", "sideslip_max_rad", "speed_error_rms_mps", "speed_error_max_mps",
                 "lateral_offset_rms_m", "lateral_offset_max_m"):
        assert m[name].valid and m[name].value == 0.0, name
    assert list(m) == list(METRIC_UNITS)
    assert all(mm.unit == METRIC_UNITS[k] and mm.name == k for k, mm in m.items())


def test_drive_energy_counts_positive_power_only():
    n, v = 101, 10.0
    f = np.where(np.arange(n) < 50, 300.0, -300.0)  # a negative drive force (never recorded, but) is not energy
    m = ego_metrics(straight(n, v, f_drive=f), DT)
    # trapezoid: 49 full intervals at 3000 W, one half interval (3000 -> 0)
    assert m["energy_drive_j"].value == pytest.approx(3000.0 * DT * 49.5)


def test_constant_deceleration():
    v0, a, mass = 20.0, 4.0, 1500.0
    t_stop = v0 / a
    n = round(t_stop / DT) + 1
    t = DT * np.arange(n)
    v = v0 - a * t
    cols = recording(n, x=v0 * t - 0.5 * a * t * t, vx=v, v_desired=v, ax=-a, f_brake=mass * a, brake=0.5)
    m = ego_metrics(cols, DT)
    assert m["jerk_long_rms_mps3"].value == pytest.approx(0.0, abs=1e-9)
    assert m["jerk_long_max_mps3"].value == pytest.approx(0.0, abs=1e-9)
    assert m["accel_long_max_mps2"].value == pytest.approx(a)
    assert m["accel_long_rms_mps2"].value == pytest.approx(a)
    # integral of F v dt with v linear = F v0^2 / (2 a) = 0.5 m v0^2 (trapezoid is exact for linear v)
    assert m["energy_brake_j"].value == pytest.approx(0.5 * mass * v0 ** 2)
    assert m["energy_drive_j"].value == 0.0
    assert m["distance_m"].value == pytest.approx(v0 ** 2 / (2 * a))
    assert m["mean_speed_mps"].value == pytest.approx(v0 / 2)


def test_jerk_zero_inside_a_braking_phase_and_step_at_its_start():
    n = 100
    ax = np.where(np.arange(n) < 20, 0.0, -3.0)
    m = ego_metrics(straight(n, 10.0, ax=ax), DT)
    assert m["jerk_long_max_mps3"].value == pytest.approx(3.0 / DT)  # one step of -3 m/s^2 in one row
    assert m["jerk_long_rms_mps3"].value == pytest.approx(math.sqrt((3.0 / DT) ** 2 / (n - 1)))


def test_sinusoidal_acceleration():
    amp, freq, dt = 2.0, 0.5, 0.01
    omega = 2 * math.pi * freq
    n = round(4 / freq / dt)  # four whole periods (no duplicated end point)
    t = dt * np.arange(n)
    cols = straight(n, 20.0, dt=dt, ax=amp * np.sin(omega * t), ay=0.5 * amp * np.cos(omega * t))
    m = ego_metrics(cols, dt)
    assert m["accel_long_rms_mps2"].value == pytest.approx(amp / math.sqrt(2), rel=1e-9)
    assert m["accel_long_max_mps2"].value == pytest.approx(amp, rel=1e-3)
    assert m["accel_lat_rms_mps2"].value == pytest.approx(0.5 * amp / math.sqrt(2), rel=1e-9)
    assert m["accel_lat_max_mps2"].value == pytest.approx(0.5 * amp)
    assert m["jerk_long_max_mps3"].value == pytest.approx(amp * omega, rel=1e-3)
    assert m["jerk_long_rms_mps3"].value == pytest.approx(amp * omega / math.sqrt(2), rel=1e-3)


def test_jerk_and_integrals_skip_gaps_in_the_recording():
    a = straight(50, 10.0, ax=0.0, f_drive=100.0)
    b = straight(50, 10.0, ax=5.0, f_drive=100.0)
    b["t"] = b["t"] + 20.0  # 15 s after a ends: not consecutive
    cols = {k: np.concatenate([a[k], b[k]]) for k in a}
    m = ego_metrics(cols, DT)
    assert m["jerk_long_max_mps3"].value == 0.0
    assert m["energy_drive_j"].value == pytest.approx(2 * 100.0 * 10.0 * 49 * DT)


def test_yaw_rate_and_sideslip():
    n = 50
    vx = np.full(n, 10.0)
    vx[:5] = 0.5  # slow rows: their sideslip is not counted
    vy = np.full(n, 0.3)
    vy[:5] = 0.5
    r = np.linspace(-0.4, 0.2, n)
    m = ego_metrics(straight(n, 10.0, vx=vx, vy=vy, yaw_rate=r), DT)
    assert m["yaw_rate_max_radps"].value == pytest.approx(0.4)
    assert m["sideslip_max_rad"].value == pytest.approx(math.atan2(0.3, 10.0))
    slow = ego_metrics(straight(n, 0.5, vy=0.1), DT)
    assert not slow["sideslip_max_rad"].valid and "1 m/s" in slow["sideslip_max_rad"].note


def test_approaching_a_slower_leader():
    n, v, v_lead, gap0 = 61, 20.0, 15.0, 50.0
    t = DT * np.arange(n)
    gap = gap0 - (v - v_lead) * t  # 50 m -> 20 m
    cols = straight(n, v, leader="car1", gap=gap, leader_speed=v_lead)
    m = ego_metrics(cols, DT)
    assert m["gap_min_m"].value == pytest.approx(gap0 - (v - v_lead) * t[-1])
    assert m["ttc_min_s"].value == pytest.approx(m["gap_min_m"].value / (v - v_lead))  # the closest point
    assert m["headway_min_s"].value == pytest.approx(m["gap_min_m"].value / v)
    # a leader that pulls away: gap and headway, but no time to collision
    away = straight(n, v, leader="car1", gap=gap0 + 5 * t, leader_speed=v + 5)
    m = ego_metrics(away, DT)
    assert m["ttc_min_s"] == Metric("ttc_min_s", None, "s", False, "never closing on a leader")
    assert m["headway_min_s"].value == pytest.approx(gap0 / v)
    assert m["gap_min_m"].value == pytest.approx(gap0)


def test_no_leader_is_invalid_not_zero():
    m = ego_metrics(straight(50, 10.0), DT)
    for name in ("ttc_min_s", "headway_min_s", "gap_min_m"):
        assert m[name].valid is False and m[name].value is None and m[name].note == "no leader in range", name
    row = metrics_row(m)
    assert row["ttc_min_s"] is None and row["distance_m"] == pytest.approx(49.0)
    assert list(row) == list(METRIC_UNITS)


def test_lateral_offset_excludes_junction_and_lane_change_rows():
    n = 100
    off = np.full(n, 0.1)
    junction = np.zeros(n, bool)
    junction[40:50] = True
    off[40:50] = 2.0  # on the junction's internal lane: not lane keeping
    change = np.zeros(n, bool)
    change[60:70] = True
    off[60:70] = -1.5
    lane = np.array(["E0_0"] * n, dtype=object)
    lane[40:50] = ":J0_0_0"
    off[:5] = 3.0  # inside SETTLE_TIME after departure: not counted either
    cols = straight(n, 10.0, lateral_offset=off, in_junction=junction, lane_change=change, lane=lane)
    m = ego_metrics(cols, DT)
    assert m["lateral_offset_max_m"].value == pytest.approx(0.1)
    assert m["lateral_offset_rms_m"].value == pytest.approx(0.1)
    all_junction = ego_metrics(straight(n, 10.0, in_junction=True), DT)
    assert not all_junction["lateral_offset_rms_m"].valid and all_junction["lateral_offset_rms_m"].note


def test_lateral_offset_excludes_full_lock_and_lane_start_clamp():
    """Near full steering lock (+-1 s) the lane is tighter than the car turns; at lane_pos 0 SUMO
    clamps the position and measures the offset off the lane's extension."""
    n = 150
    off = np.full(n, 0.1)
    steer = np.zeros(n)
    steer[60:65] = 1.0  # full lock for 0.5 s: rows 50..74 are excluded (+-1 s)
    off[51:74] = 0.9
    lane_pos = 10.0 + np.arange(n, dtype=float)
    lane_pos[100] = 0.0  # the first row on a new lane, clamped
    off[100] = -1.2
    cols = straight(n, 10.0, lateral_offset=off, steer=steer, lane_pos=lane_pos)
    m = ego_metrics(cols, DT)
    assert m["lateral_offset_max_m"].value == pytest.approx(0.1)
    off[45] = 0.6  # outside the +-1 s window: counted
    m = ego_metrics(straight(n, 10.0, lateral_offset=off, steer=steer, lane_pos=lane_pos), DT)
    assert m["lateral_offset_max_m"].value == pytest.approx(0.6)


def test_speed_error_uses_the_tracking_mask():
    n = 100
    vd = np.full(n, 10.0)
    vd[:20] = 15.0  # the first 2 s: settling, excluded
    vx = np.full(n, 10.0)
    vx[50:] = 10.5
    throttle = np.zeros(n)
    throttle[80:90] = 1.0  # saturated: cannot follow, excluded
    vx[80:90] = 5.0
    m = ego_metrics(straight(n, 10.0, vx=vx, v_desired=vd, throttle=throttle), DT)
    # counted rows: 20..79 and 90..99, of which 50..79 and 90..99 are 0.5 m/s fast
    assert m["speed_error_max_mps"].value == pytest.approx(0.5)
    assert m["speed_error_rms_mps"].value == pytest.approx(math.sqrt(40 * 0.25 / 70))
    never = ego_metrics(straight(n, 10.0, v_desired=np.nan), DT)
    assert not never["speed_error_rms_mps"].valid and not never["speed_error_max_mps"].valid


LOG = """\
Loading net-file from 'net.net.xml' ... done (2ms).
Warning: Vehicle 'car 7' performs emergency braking on lane 'E1_0' with decel=9.00, wished=4.50, severity=1.00, time=58.50.
Warning: Teleporting vehicle 'x'; waited too long (jam), lane='E2_0', time=60.00.
Warning: Vehicle 'ego' performs emergency braking on lane 'E1_0' with decel=7.50, wished=4.50, severity=0.67, time=59.00.
Warning: Vehicle 'bus.1' performs emergency braking on lane ':J3_2_0' with decel=5.25, wished=4.00, severity=0.30, time=12.10.
Warning: Vehicle 'old' performs emergency braking with decel=6.00, wished=4.50, severity=0.40, time=3.00.
Simulation ended at time: 84.00.
"""


def test_parse_emergency_brakings():
    got = parse_emergency_brakings(LOG)
    assert got == [EmergencyBraking("car 7", "E1_0", 58.5, 9.0), EmergencyBraking("ego", "E1_0", 59.0, 7.5),
                   EmergencyBraking("bus.1", ":J3_2_0", 12.1, 5.25), EmergencyBraking("old", "", 3.0, 6.0)]
    assert parse_emergency_brakings("") == []
    assert parse_emergency_brakings("Warning: Vehicle 'a' performs emergency braking but garbled") == []


def test_emergency_braking_near_ego_lane_and_time_window():
    n = 601  # t 10 .. 70 s; lane E0_0 until 56 s, then E1_0
    t = 10.0 + DT * np.arange(n)
    lane = np.where(t < 56.0 - 1e-9, "E0_0", "E1_0").astype(object)
    cols = straight(n, 10.0, lane=lane)
    cols["t"] = t
    warn = [
        EmergencyBraking("car7", "E1_0", 58.0, 9.0),   # ego on E1_0 then: counted
        EmergencyBraking("car8", "E1_0", 54.0, 9.0),   # ego reaches E1_0 at 56.0, 2.0 s later: counted (edge)
        EmergencyBraking("car9", "E1_0", 53.9, 9.0),   # 2.1 s before the ego gets there: not counted
        EmergencyBraking("car10", "E2_0", 58.0, 9.0),  # another lane: not counted
        EmergencyBraking("ego", "E1_0", 58.0, 9.0),    # the ego's own: not counted
        EmergencyBraking("car11", "E0_0", 8.5, 9.0),   # 1.5 s before the first row, on its lane: counted
        EmergencyBraking("car12", "E0_0", 7.9, 9.0),   # 2.1 s before: not counted
        EmergencyBraking("car13", "E1_0", 72.0, 9.0),  # 2.0 s after the last row on E1_0: counted
    ]
    m = ego_metrics(cols, DT, emergency=warn, ego="ego")
    assert m["emergency_brakings_near_ego"] == Metric("emergency_brakings_near_ego", 4, "count", True, "")
    assert ego_metrics(cols, DT, emergency=None)["emergency_brakings_near_ego"].valid is False


def test_collision_and_teleport_counts_from_events():
    events = [
        {"event": "collision", "t": 5.0, "collider": "ego", "victim": "car1", "type": "collision", "lane": "E0_0"},
        {"event": "collision", "t": 6.0, "collider": "car2", "victim": "ego", "type": "collision", "lane": "E0_0"},
        {"event": "collision", "t": 7.0, "collider": "car3", "victim": "car4", "type": "collision", "lane": "E0_0"},
        {"event": "teleport", "t": 8.0, "vehicle": "ego"},
        {"event": "teleport", "t": 9.0, "vehicle": "car5"},
    ]
    m = ego_metrics(straight(30, 10.0), DT, events=events)  # the ego id comes from the "ego" column
    assert m["collisions"].value == 2 and m["collisions"].unit == "count" and m["collisions"].valid
    assert m["teleports"].value == 1
    other = ego_metrics(straight(30, 10.0, ego="ego2"), DT, events=events)
    assert other["collisions"].value == 0 and other["teleports"].value == 0 and other["collisions"].valid
    unknown = ego_metrics(straight(30, 10.0), DT, events=None)
    assert not unknown["collisions"].valid and not unknown["teleports"].valid


def test_rows_of_several_egos_are_separated():
    a, b = straight(30, 10.0, ego="a"), straight(30, 20.0, ego="b")
    cols = {k: np.stack([a[k], b[k]], axis=1).reshape(-1) for k in a}  # interleaved rows, as in the recording
    assert ego_metrics(cols, DT, ego="b")["mean_speed_mps"].value == pytest.approx(20.0)
    assert ego_metrics(cols, DT, ego="a")["jerk_long_max_mps3"].value == 0.0
    with pytest.raises(ValueError, match="several egos"):
        ego_metrics(cols, DT)


@pytest.mark.parametrize("n", [0, 1])
def test_too_few_rows_give_invalid_metrics(n):
    m = ego_metrics(straight(n, 10.0), DT, events=[], emergency=[])
    note = "no rows" if n == 0 else "fewer than 2 rows"
    for name in ("travel_time_s", "distance_m", "mean_speed_mps", "jerk_long_rms_mps3", "jerk_long_max_mps3",
                 "energy_drive_j", "energy_brake_j", "ttc_min_s", "headway_min_s", "gap_min_m"):
        assert m[name].valid is False and m[name].value is None and m[name].note, name
    assert m["travel_time_s"].note == note
    if n == 0:
        assert all(not mm.valid for k, mm in m.items() if k not in ("collisions", "teleports",
                                                                       "emergency_brakings_near_ego"))
    else:
        assert m["accel_long_max_mps2"].valid  # one row still has an acceleration
    assert all(v is None for k, v in metrics_row(m).items() if not m[k].valid)


# -- run directories ---------------------------------------------------------------------------------
def _write_run(d, cols, summary, log=None):
    rec = Recorder()
    for i in range(len(cols["t"])):
        rec.add(tuple(cols[name][i].item() if hasattr(cols[name][i], "item") else cols[name][i]
                      for name in TRAJECTORY_COLUMNS))
    pq.write_table(rec.table(), d / "trajectory.parquet")
    (d / "summary.json").write_text(json.dumps(summary))
    if log is not None:
        (d / "sumo.log").write_text(log)


def test_run_metrics_from_files(tmp_path):
    cols = straight(40, 10.0, f_drive=200.0)
    events = [{"event": "teleport", "t": 3.0, "vehicle": "ego"}]
    _write_run(tmp_path, cols, {"step_length": DT, "events": events, "egos": {"ghost": {}, "ego": {}}}, LOG)
    out = run_metrics(tmp_path)
    assert list(out) == ["ghost", "ego"]  # summary order; "ghost" never departed
    assert out["ego"]["teleports"].value == 1
    assert out["ego"]["energy_drive_j"].value == pytest.approx(200.0 * 10.0 * 39 * DT)
    assert out["ego"]["emergency_brakings_near_ego"].valid
    assert not out["ghost"]["distance_m"].valid and out["ghost"]["distance_m"].note == "no rows"
    (tmp_path / "sumo.log").unlink()
    m = run_metrics(tmp_path)["ego"]["emergency_brakings_near_ego"]
    assert not m.valid and m.note == "no SUMO log"


@pytest.mark.parametrize("fault, name", [
    ("no_traj", "trajectory.parquet"), ("bad_traj", "trajectory.parquet"), ("no_summary", "summary.json"),
    ("bad_summary", "summary.json"), ("no_step", "summary.json"), ("no_events", "summary.json"),
])
def test_run_metrics_bad_files(tmp_path, fault, name):
    _write_run(tmp_path, straight(10, 10.0), {"step_length": DT, "events": [], "egos": {"ego": {}}})
    if fault == "no_traj":
        (tmp_path / "trajectory.parquet").unlink()
    elif fault == "bad_traj":
        (tmp_path / "trajectory.parquet").write_bytes(b"not parquet\n")
    elif fault == "no_summary":
        (tmp_path / "summary.json").unlink()
    elif fault == "bad_summary":
        (tmp_path / "summary.json").write_text("{")
    elif fault == "no_step":
        (tmp_path / "summary.json").write_text(json.dumps({"events": []}))
    elif fault == "no_events":
        (tmp_path / "summary.json").write_text(json.dumps({"step_length": 0.1}))
    with pytest.raises(InputError) as err:
        run_metrics(tmp_path)
    msg = str(err.value)
    assert name in msg and "\n" not in msg


@pytest.mark.sumo
def test_shipped_run_agrees_with_summary(tmp_path):
    from cosim_helpers import SHIPPED, run_scenario

    summary = run_scenario(SHIPPED / "roundabout" / "scenario.toml", tmp_path)
    metrics = run_metrics(tmp_path)
    assert set(metrics) == set(summary["egos"])
    for ego, m in metrics.items():
        assert list(m) == list(METRIC_UNITS)
        for name, metric in m.items():
            assert metric.name == name and metric.unit == METRIC_UNITS[name]
            assert metric.valid == (metric.value is not None) and (metric.valid or metric.note)
        recorded = summary["egos"][ego]
        for name, metric in m.items():  # summary.json and the recording read back give the same figures
            assert (recorded[name] is None) if metric.value is None else metric.value == pytest.approx(recorded[name]), name
        # a real drive: every row metric is computable, and physically sane
        assert m["travel_time_s"].valid and m["distance_m"].value > 500
        assert 0 < m["accel_long_max_mps2"].value < 12 and 0 < m["yaw_rate_max_radps"].value < 2
        assert m["energy_drive_j"].value > 0 and m["energy_brake_j"].value >= 0
        assert m["emergency_brakings_near_ego"].valid  # the shipped scenario writes sumo.log
