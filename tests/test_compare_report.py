"""`compare` (kinematic vs dynamic ego on identical traffic) and `report` (run, compare, batch directories).

Real libsumo: the shipped roundabout (ego departs at 30 s, arrives ~83 s), 90 s simulated; each
mode runs in its own child process.
"""

from __future__ import annotations

import csv
import json
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import matplotlib.image as mpimg
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from vdm_traffic.compare import TRAFFIC_FCD, compare
from vdm_traffic.errors import InputError
from vdm_traffic.metrics import METRIC_UNITS, metrics_row, run_metrics
from vdm_traffic.report import write_metrics_tables, write_report

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[1]
ROUNDABOUT = ROOT / "sumo_scenarios" / "roundabout" / "scenario.toml"
DURATION = 90.0
PLOTS = ("speed", "acceleration", "lateral_offset", "steering", "trajectories")
PNG_SIZES = {"speed": (400, 1000), "acceleration": (600, 1000), "lateral_offset": (400, 1000),
             "steering": (600, 1000), "trajectories": (800, 800)}
MIN_PNG_BYTES = 10_000


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp") / "roundabout"
    return compare(ROUNDABOUT, out, duration=DURATION, progress=False, record_traffic=True)


def _csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _check_png(path: Path, shape: tuple[int, int] | None = None) -> None:
    assert path.is_file(), path
    assert path.stat().st_size > MIN_PNG_BYTES, f"{path}: {path.stat().st_size} bytes, expected a real plot"
    img = mpimg.imread(path)
    if shape is not None:
        assert img.shape[:2] == shape, (path, img.shape)
    # not a blank canvas: several distinct colours
    flat = img[..., :3].reshape(-1, 3)
    assert len({tuple(p) for p in flat[:: max(1, flat.shape[0] // 20000)]}) > 10, path


def _fcd(path: Path) -> dict[float, dict[str, tuple[str, ...]]]:
    """{time: {vehicle: (x, y, speed, angle, lane, pos)}} as SUMO printed them (string-exact)."""
    out: dict[float, dict[str, tuple[str, ...]]] = {}
    for ts in ET.parse(path).getroot().iter("timestep"):
        out[float(ts.get("time"))] = {v.get("id"): tuple(v.get(k) for k in ("x", "y", "speed", "angle", "lane",
                                                                               "pos"))
                                      for v in ts.iter("vehicle")}
    return out


# -- compare ----------------------------------------------------------------------------------

def test_compare_writes_both_runs_tables_plots_and_report(compared):
    d = compared.out_dir
    for mode in ("kinematic", "dynamic"):
        for name in ("trajectory.parquet", "fcd.xml", "summary.json", "sumo.log", TRAFFIC_FCD):
            assert (d / mode / name).is_file(), (mode, name)
        s = json.loads((d / mode / "summary.json").read_text())
        assert s["mode"] == mode and s["seed"] == 42
        assert s["egos"]["ego"]["end_reason"] == "arrived"
    assert compared.ok

    rows = _csv(d / "metrics.csv")
    assert [r["metric"] for r in rows] == list(METRIC_UNITS)
    assert {"kinematic", "dynamic", "difference", "unit"} <= set(rows[0])
    kin, dyn = run_metrics(d / "kinematic")["ego"], run_metrics(d / "dynamic")["ego"]
    by_name = {r["metric"]: r for r in rows}
    for name in ("travel_time_s", "distance_m", "accel_long_rms_mps2", "energy_drive_j"):
        r = by_name[name]
        assert r["unit"] == METRIC_UNITS[name]
        assert float(r["kinematic"]) == kin[name].value and float(r["dynamic"]) == dyn[name].value
        assert float(r["difference"]) == pytest.approx(dyn[name].value - kin[name].value, rel=1e-12, abs=1e-12)
    assert float(by_name["travel_time_s"]["difference"]) != 0.0  # the two modes do drive differently
    assert int(by_name["collisions"]["kinematic"]) == 0  # a real 0 count stays 0
    # invalid metrics: n/a with the note, never 0
    for r in rows:
        for mode, metrics in (("kinematic", kin), ("dynamic", dyn)):
            if not metrics[r["metric"]].valid:
                assert r[mode] == "n/a" and r[f"{mode}_note"] == metrics[r["metric"]].note
                assert r["difference"] == "n/a"

    md = (d / "metrics.md").read_text()
    assert "| metric | unit | kinematic | dynamic | difference (dynamic - kinematic) |" in md
    assert sum(line.startswith("| ") for line in md.splitlines()) == len(METRIC_UNITS) + 1  # header + metrics

    for name in PLOTS:
        _check_png(d / "plots" / f"{name}.png", PNG_SIZES[name])
    assert {p.name for p in compared.plots} == {f"{n}.png" for n in PLOTS}

    report = (d / "report.md").read_text()
    assert report == compared.report.read_text()
    assert str(ROUNDABOUT) in report and "seed 42" in report
    assert md in report
    for name in PLOTS:
        assert f"](plots/{name}.png)" in report
    assert "arrived" in report


def test_traffic_identical_until_the_ego_departs(compared):
    d = compared.out_dir
    depart = {m: json.loads((d / m / "summary.json").read_text())["egos"]["ego"]["depart_time"]
              for m in ("kinematic", "dynamic")}
    assert depart["kinematic"] == depart["dynamic"] == pytest.approx(30.1)
    t_dep = depart["kinematic"]
    a, b = _fcd(d / "kinematic" / TRAFFIC_FCD), _fcd(d / "dynamic" / TRAFFIC_FCD)
    before = [t for t in sorted(a) if t <= t_dep + 1e-9]
    assert before[0] == 0.0 and len(before) == round(t_dep / 0.1) + 1
    compared_rows = 0
    for t in before:
        assert t in b, t
        others_a = {k: v for k, v in a[t].items() if k != "ego"}
        others_b = {k: v for k, v in b[t].items() if k != "ego"}
        assert others_a == others_b, f"traffic differs at t={t} before the ego's departure"
        compared_rows += len(others_a)
    assert compared_rows > 500  # a real amount of traffic was compared
    # the ego enters identically too
    assert a[t_dep]["ego"] == b[t_dep]["ego"]
    # afterwards the traffic is free to react to the ego: it is not required to match (and here it
    # does not: followers see a different ego), but any difference comes after the departure
    later = [t for t in sorted(set(a) & set(b)) if t > t_dep
             and {k: v for k, v in a[t].items() if k != "ego"} != {k: v for k, v in b[t].items() if k != "ego"}]
    assert later, "expected the traffic to react to the ego at some point"
    assert compared.traffic["identical_until_departure"] is True
    assert compared.traffic["first_divergence"] == later[0] > t_dep
    assert compared.traffic["rows_compared"] == compared_rows
    assert "identical up to the ego's departure" in compared.report.read_text()


def test_compare_is_deterministic_and_record_traffic_changes_nothing(compared, tmp_path):
    again = compare(ROUNDABOUT, tmp_path / "again", duration=DURATION, progress=False)
    assert not (again.out_dir / "kinematic" / TRAFFIC_FCD).exists()
    assert (again.out_dir / "metrics.csv").read_bytes() == (compared.out_dir / "metrics.csv").read_bytes()
    assert (again.out_dir / "metrics.md").read_bytes() == (compared.out_dir / "metrics.md").read_bytes()
    # rerunning into an existing compare directory replaces it
    third = compare(ROUNDABOUT, again.out_dir, duration=DURATION, progress=False)
    assert (third.out_dir / "metrics.csv").read_bytes() == (compared.out_dir / "metrics.csv").read_bytes()


def test_invalid_metrics_are_na_with_their_note_never_zero(compared, tmp_path):
    """A run with one recorded row: most metrics cannot be computed."""
    short = tmp_path / "short"
    shutil.copytree(compared.out_dir / "kinematic", short)
    table = pq.read_table(short / "trajectory.parquet")
    pq.write_table(table.slice(0, 1), short / "trajectory.parquet")
    out = tmp_path / "tables"
    write_metrics_tables({"kinematic": short, "dynamic": compared.out_dir / "dynamic"}, out)
    kin = run_metrics(short)["ego"]
    assert not kin["distance_m"].valid and kin["distance_m"].note == "fewer than 2 rows"
    rows = {r["metric"]: r for r in _csv(out / "metrics.csv")}
    r = rows["distance_m"]
    assert (r["kinematic"], r["kinematic_valid"], r["kinematic_note"]) == ("n/a", "false", "fewer than 2 rows")
    assert r["difference"] == "n/a" and float(r["dynamic"]) > 0
    md = (out / "metrics.md").read_text()
    line = next(x for x in md.splitlines() if x.startswith("| distance_m |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[2] == "n/a (fewer than 2 rows)" and cells[4] == "n/a"
    for name, m in kin.items():
        if not m.valid:
            assert rows[name]["kinematic"] == "n/a"


# -- report on compare and run directories -----------------------------------------------------

def test_report_on_compare_dir_rewrites_the_same(compared, tmp_path):
    d = tmp_path / "copy"
    shutil.copytree(compared.out_dir, d)
    for name in ("report.md", "metrics.csv", "metrics.md"):
        (d / name).unlink()
    shutil.rmtree(d / "plots")
    path = write_report(d)
    assert path == d / "report.md"
    assert (d / "metrics.csv").read_bytes() == (compared.out_dir / "metrics.csv").read_bytes()
    assert (d / "metrics.md").read_bytes() == (compared.out_dir / "metrics.md").read_bytes()
    for name in PLOTS:
        _check_png(d / "plots" / f"{name}.png", PNG_SIZES[name])
    text = path.read_text()
    assert "Kinematic vs dynamic" in text and "(plots/trajectories.png)" in text


def test_report_on_a_single_run_dir(compared, tmp_path):
    d = tmp_path / "run"
    shutil.copytree(compared.out_dir / "dynamic", d)
    path = write_report(d)
    text = path.read_text()
    assert "| metric | unit | dynamic |" in text
    rows = _csv(d / "metrics.csv")
    dyn = run_metrics(d)["ego"]
    assert float(next(r for r in rows if r["metric"] == "distance_m")["dynamic"]) == dyn["distance_m"].value
    assert "difference" not in rows[0]
    for name in PLOTS:
        _check_png(d / "plots" / f"{name}.png", PNG_SIZES[name])
        assert f"(plots/{name}.png)" in text


# -- report on a batch directory ---------------------------------------------------------------

def _fake_batch(compared, d: Path) -> dict:
    """results.parquet + runs/<id>/ from the two real runs: scenario 'roundabout' (both modes, mass 1500
    and 1700: the 1700 pair reuses the runs with its metrics scaled), scenario 'other' (dynamic only, and a
    failed kinematic run)."""
    runs = d / "runs"
    rows = []
    real = {m: metrics_row(run_metrics(compared.out_dir / m)["ego"]) for m in ("kinematic", "dynamic")}

    def add(run_id, status, reason, scenario, mode, mass, metrics, end_reason):
        coords = {"scenario": scenario, "vehicle": "midsize-sedan", "seed": 42, "mode": mode, "mass": mass}
        if metrics is not None:  # as vdm_traffic.batch lays them out
            shutil.copytree(compared.out_dir / mode, runs / run_id)
            (runs / run_id / "status.json").write_text(json.dumps(
                {"run_id": run_id, "status": status, "reason": reason, "coordinates": coords}))
        rows.append({"run_id": run_id, "status": status, "reason": reason, "ego": "ego", **coords,
                     "wall_time_s": 1.25, "end_reason": end_reason,
                     **{k: (None if metrics is None else metrics.get(k)) for k in METRIC_UNITS}})

    scaled = {m: {k: (v * 1.1 if isinstance(v, float) else v) for k, v in real[m].items()} for m in real}
    add("r0", "ok", None, "roundabout", "kinematic", 1500.0, real["kinematic"], "arrived")
    add("r1", "ok", None, "roundabout", "dynamic", 1500.0, real["dynamic"], "arrived")
    add("r2", "ok", None, "roundabout", "kinematic", 1700.0, scaled["kinematic"], "arrived")
    add("r3", "ok", None, "roundabout", "dynamic", 1700.0, scaled["dynamic"], "duration")  # end differs: still a pair
    add("r4", "failed", "error: SUMO crashed (exit -11)", "other", "kinematic", 1500.0, None, None)
    add("r5", "ok", None, "other", "dynamic", 1500.0, real["dynamic"], "arrived")
    cols = {k: [r[k] for r in rows] for k in rows[0]}
    types = {k: pa.float64() for k in METRIC_UNITS}
    types.update({"collisions": pa.int64(), "teleports": pa.int64(), "emergency_brakings_near_ego": pa.int64()})
    table = pa.table({k: pa.array(v, type=types.get(k)) for k, v in cols.items()})
    pq.write_table(table, d / "results.parquet")
    return {"real": real, "scaled": scaled}


def test_report_on_a_batch_dir(compared, tmp_path):
    d = tmp_path / "batch"
    d.mkdir()
    data = _fake_batch(compared, d)
    path = write_report(d)
    text = path.read_text()
    assert path == d / "report.md"

    # failures listed with their reasons
    assert "## Failures" in text and "error: SUMO crashed (exit -11)" in text and "r4" in text
    fails = _csv(d / "failures.csv")
    assert [(f["run_id"], f["reason"]) for f in fails] == [("r4", "error: SUMO crashed (exit -11)")]

    # per-scenario summaries: mean/min/max over the successful runs
    scn = {(r["scenario"], r["mode"], r["metric"]): r for r in _csv(d / "summary_by_scenario.csv")}
    k, ks = data["real"]["kinematic"]["distance_m"], data["scaled"]["kinematic"]["distance_m"]
    r = scn[("roundabout", "kinematic", "distance_m")]
    assert float(r["mean"]) == pytest.approx((k + ks) / 2, rel=1e-12)
    assert float(r["min"]) == k and float(r["max"]) == ks and r["runs_with_value"] == "2"
    assert scn[("other", "dynamic", "distance_m")]["runs_with_value"] == "1"
    assert ("other", "kinematic", "distance_m") not in scn  # only failed there
    assert "## Per scenario" in text and "| other | dynamic | distance_m |" in text
    # per vehicle
    veh = {(r["vehicle"], r["mode"], r["metric"]): r for r in _csv(d / "summary_by_vehicle.csv")}
    assert veh[("midsize-sedan", "dynamic", "travel_time_s")]["runs_with_value"] == "3"
    assert "## Per vehicle" in text

    # kinematic-vs-dynamic deltas: the two roundabout pairs (other has no successful kinematic run)
    deltas = _csv(d / "deltas.csv")
    assert sorted((r["scenario"], r["mass"]) for r in deltas) == [("roundabout", "1500.0"), ("roundabout", "1700.0")]
    p1500 = next(r for r in deltas if r["mass"] == "1500.0")
    assert (p1500["kinematic_run"], p1500["dynamic_run"]) == ("r0", "r1")
    assert float(p1500["travel_time_s"]) == pytest.approx(
        data["real"]["dynamic"]["travel_time_s"] - data["real"]["kinematic"]["travel_time_s"], abs=1e-12)
    assert "2 pair(s)" in text
    assert int(p1500["collisions"]) == 0  # counts stay integers
    assert "- coordinates: `scenario`, `vehicle`, `seed`, `mode`, `mass`" in text
    assert "| roundabout | dynamic | duration | 1 |" in text  # end reasons

    # distribution plots, referenced from the report
    plots = sorted((d / "plots").glob("*.png"))
    assert any(p.name.startswith("dist_") for p in plots) and any(p.name.startswith("delta_") for p in plots)
    for p in plots:
        _check_png(p, (500, 1000))
        assert f"(plots/{p.name})" in text

    # deterministic tables
    before = {n: (d / n).read_bytes() for n in ("summary_by_scenario.csv", "summary_by_vehicle.csv", "deltas.csv",
                                                 "failures.csv", "report.md")}
    write_report(d)
    assert before == {n: (d / n).read_bytes() for n in before}


def test_batch_report_without_usable_metrics_shows_no_zeros(tmp_path):
    """Synthetic: all values of a metric missing -> n/a in the summary, not 0."""
    d = tmp_path / "b"
    d.mkdir()
    table = pa.table({"run_id": ["a", "b"], "status": ["ok", "failed"], "reason": ["arrived", "timeout"],
                      "scenario": ["s", "s"], "vehicle": ["v", "v"], "seed": [1, 1], "mode": ["dynamic", "dynamic"],
                      "ego": ["ego", "ego"], "ttc_min_s": pa.array([None, None], type=pa.float64()),
                      "distance_m": [100.0, None]})
    pq.write_table(table, d / "results.parquet")
    text = write_report(d).read_text()
    assert "| s | dynamic | ttc_min_s | s | 0/1 | n/a | n/a | n/a |" in text
    assert "timeout" in text
    assert "No coordinates ran successfully in both modes." in text


# -- bad input ----------------------------------------------------------------------------------

def test_compare_bad_input_writes_nothing(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(InputError) as err:
        compare(tmp_path / "missing.toml", out, progress=False)
    assert "scenario file not found" in str(err.value) and "\n" not in str(err.value)
    assert not out.exists()
    with pytest.raises(InputError) as err:
        compare(ROUNDABOUT, out, duration=-5, progress=False)
    assert "duration" in str(err.value) and "\n" not in str(err.value)
    assert not out.exists()
    bad = tmp_path / "bad.toml"
    bad.write_text(ROUNDABOUT.read_text().replace('preset = "midsize-sedan"', 'preset = "no-such-car"')
                   .replace('config = "roundabout.sumocfg"', f'config = "{ROUNDABOUT.parent / "roundabout.sumocfg"}"'))
    with pytest.raises(InputError) as err:
        compare(bad, out, progress=False)
    assert "no-such-car" in str(err.value) and "\n" not in str(err.value)
    assert not out.exists()
    # a non-empty directory that is not a compare output is not overwritten
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    with pytest.raises(InputError) as err:
        compare(ROUNDABOUT, other, progress=False)
    assert "not empty" in str(err.value)
    assert [p.name for p in other.iterdir()] == ["keep.txt"]


def test_report_bad_dirs(tmp_path):
    with pytest.raises(InputError) as err:
        write_report(tmp_path / "nope")
    assert "no such directory" in str(err.value) and "\n" not in str(err.value)
    assert not (tmp_path / "nope").exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError) as err:
        write_report(empty)
    assert "not a run, compare or batch directory" in str(err.value) and "\n" not in str(err.value)
    assert list(empty.iterdir()) == []
    f = tmp_path / "file.txt"
    f.write_text("x")
    with pytest.raises(InputError):
        write_report(f)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "results.parquet").write_text("not parquet")
    with pytest.raises(InputError) as err:
        write_report(broken)
    assert "cannot read batch results" in str(err.value) and "\n" not in str(err.value)
    assert sorted(p.name for p in broken.iterdir()) == ["results.parquet"]
