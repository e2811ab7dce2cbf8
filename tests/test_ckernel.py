"""The C kernel (`vehicle/ckernel.py`) equals the Python kernel it mirrors bit for bit; fallback and disk cache.

Both kernels are emitted from one trace of the generic physics; the Python one equals the generic
float code bit for bit (tests/test_codegen.py), so equality here is equality with the physics.
Bit for bit: every field has the same type and, for floats, the same float.hex (which also tells
-0.0 from 0.0); an input Python rejects raises the same exception type from both.
"""

from __future__ import annotations

import json
import math
import os
import random
import shlex
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from cosim_helpers import ROOT, SHIPPED, run_scenario, trajectory
from vdm_traffic.errors import InputError
from vdm_traffic.vehicle import cbuild, kernels
from vdm_traffic.vehicle.ckernel import _C_TEMPLATES, Unsupported, c_kernel, c_source
from vdm_traffic.vehicle.codegen import _TEMPLATES, compile_kernel
from vdm_traffic.vehicle.integrate import hold_substeps
from vdm_traffic.vehicle.params import load_preset, preset_names, with_overrides
from vdm_traffic.vehicle.state import Controls, Road, VehicleState, compile_params

HAVE_CC = shutil.which((shlex.split(os.environ.get("CC") or "cc") or ["cc"])[0]) is not None
needs_cc = pytest.mark.skipif(not HAVE_CC, reason="no C compiler ($CC or cc) on this machine")

VEHICLES = {name: compile_params(load_preset(name)) for name in preset_names()}
VEHICLES["sedan-fiala-ackermann"] = compile_params(with_overrides(load_preset("midsize-sedan"), {
    "tire_model": "fiala", "steering": "ackermann", "cog_height": 0.9}))
VEHICLES["suv-saturating"] = compile_params(with_overrides(load_preset("suv"), {"tire_model": "saturating"}))
SPEEDS = (0.0, 0.05, 0.0999, 0.1, 0.1001, 1.4, 1.5, 1.6)  # rest, the slip floor V_SLIP_MIN, the 1.5 m/s blend


def bits(result):
    """(type, value) of every field, floats by their hex: == on these is bit identity."""
    return [(type(v), float.hex(v) if isinstance(v, float) else v) for part in result for v in part] + \
        [type(part) for part in result]


def outcome(call, *args):
    try:
        return bits(call(*args))
    except Exception as err:  # the same exception type from both kernels
        return type(err)


def random_case(rng: random.Random, mp):
    vx = rng.choice([*SPEEDS, rng.uniform(0.0, 2.0), rng.uniform(0.0, 50.0), rng.uniform(0.0, 50.0)])
    state = VehicleState(rng.uniform(-1e4, 1e4), rng.uniform(-1e4, 1e4), rng.uniform(-7.0, 7.0), vx,
                         rng.uniform(-2.0, 2.0) * min(vx, 1.0), rng.uniform(-1.0, 1.0), rng.randint(0, mp.top_gear))
    controls = Controls(rng.choice([0.0, 1.0, 0.3, 0.95, rng.random()]), rng.choice([0.0, 0.0, 1.0, rng.random()]),
                        rng.choice([-1.0, 1.0, rng.uniform(-1.0, 1.0), rng.uniform(-0.1, 0.1)]))
    road = Road(rng.choice([0.0, rng.uniform(-0.15, 0.15)]), rng.choice([0.0, rng.uniform(-0.1, 0.1)]),
                rng.choice([0.0, 0.3, 1.0, rng.uniform(0.05, 1.2)]))
    n, dt = rng.choice([(1, 0.1), (5, 0.1), (10, 0.1), (1, 0.01), (5, 0.025), (25, 0.25), (3, 0.5)])
    return state, controls, road, n, dt / n


def test_every_operation_has_a_c_form():
    assert _C_TEMPLATES.keys() == _TEMPLATES.keys()
    for op, template in _TEMPLATES.items():  # the same operands, each as often as in the Python form
        for i in range(3):
            assert (("{%d}" % i) in template) == (("{%d}" % i) in _C_TEMPLATES[op]), op


@needs_cc
@pytest.mark.parametrize("name", sorted(VEHICLES))
@pytest.mark.parametrize("kinematic", [False, True])
def test_c_kernel_is_bit_identical_to_python_kernel(name, kinematic):
    mp = VEHICLES[name]
    py, py_packed = compile_kernel(mp, kinematic), compile_kernel(mp, kinematic, packed=True)
    c, c_packed = c_kernel(mp, kinematic), c_kernel(mp, kinematic, packed=True)
    rng = random.Random(f"{name}-{kinematic}")
    shifted = 0
    for _ in range(2500):
        state, controls, road, n, h = random_case(rng, mp)
        expected = bits(py(*state, *controls, *road, n, h))
        assert bits(c(*state, *controls, *road, n, h)) == expected, (state, controls, road, n, h)
        assert bits(c_packed(n, h, state, controls, road)) == expected
        assert bits(py_packed(n, h, state, controls, road)) == expected
        shifted += py(*state, *controls, *road, n, h)[0].gear != state.gear
    assert shifted > 50 or mp.top_gear == 0  # the cases cross the shift schedule (electric: one gear)


@needs_cc
def test_pacejka_hold_blocks_are_bit_identical():
    """n substeps in blocks of hold_substeps(h): one block, several, a short last one."""
    mp = VEHICLES["midsize-sedan-pacejka"]
    py, c = compile_kernel(mp), c_kernel(mp)
    rng = random.Random(3)
    for n, h in ((1, 0.1), (10, 0.01), (25, 0.01), (7, 0.03), (12, 0.05), (40, 0.0025), (3, 0.25)):
        assert 1 <= hold_substeps(h) <= 40
        for _ in range(300):
            state, controls, road, _, _ = random_case(rng, mp)
            assert bits(c(*state, *controls, *road, n, h)) == bits(py(*state, *controls, *road, n, h)), (n, h)


@needs_cc
def test_inputs_python_rejects_fail_alike():
    """Out-of-range gears, h = 0, non-finite values, wrong argument counts and shapes."""
    mp = VEHICLES["midsize-sedan-pacejka"]
    for kinematic in (False, True):
        py, c = compile_kernel(mp, kinematic), c_kernel(mp, kinematic)
        py_p, c_p = compile_kernel(mp, kinematic, True), c_kernel(mp, kinematic, True)
        base = [10.0, -5.0, 0.3, 12.0, 0.1, 0.02, 2, 0.4, 0.0, 0.1, 0.02, 0.01, 0.0, 5, 0.02]
        odd = {0: [math.inf, math.nan], 2: [math.inf, 1e300], 3: [math.inf, math.nan, -3.0, 1e200],
               6: [-1, -5, 5, 99, 2.0, None], 7: [math.nan, -1.0, 7.0], 9: [math.inf, 3.0], 10: [math.nan, 2.0],
               12: [math.nan, -0.5, 1e-300], 13: [0, -3, 1000], 14: [0.0, -0.01, math.inf, math.nan, 1e-300, 7]}
        for i, values in odd.items():
            for v in values:
                args = list(base)
                args[i] = v
                expected = outcome(py, *args)
                assert outcome(c, *args) == expected, (i, v, expected)
                packed = (args[13], args[14], VehicleState(*args[:7]), Controls(*args[7:10]), Road(*args[10:13]))
                assert outcome(c_p, *packed) == outcome(py_p, *packed) == expected, (i, v)
        assert outcome(c, *base[:-1]) == outcome(py, *base[:-1]) == TypeError
        lists = (5, 0.02, base[:7], base[7:10], base[10:13])  # any sequences, as Python's unpacking takes
        assert outcome(c_p, *lists) == outcome(py_p, *lists) != ValueError
        short = (5, 0.02, base[:6], base[7:10], base[10:13])
        assert outcome(c_p, *short) == outcome(py_p, *short) == ValueError


@pytest.fixture
def fresh(monkeypatch, tmp_path):
    """An empty disk cache, no kernels in memory, no earlier failure remembered."""
    monkeypatch.setenv("VDM_TRAFFIC_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("VDM_TRAFFIC_KERNEL", raising=False)
    kernels.clear_caches()
    yield tmp_path
    kernels.clear_caches()


@needs_cc
def test_auto_selects_the_c_kernel(fresh):
    mp = VEHICLES["midsize-sedan"]
    kernel = kernels.float_kernel(mp)
    assert not hasattr(kernel, "source") and kernel.__self__.__name__.startswith("vdm_kernel_")
    assert kernels.float_kernel(mp) is kernel


def test_python_choice_never_compiles(fresh, monkeypatch):
    monkeypatch.setenv("VDM_TRAFFIC_KERNEL", "python")
    monkeypatch.setenv("CC", "false")
    compiled = cbuild.STATS["compiled"]
    kernel = kernels.float_kernel(VEHICLES["midsize-sedan"])
    assert hasattr(kernel, "source") and cbuild.STATS["compiled"] == compiled


def test_failing_compiler_falls_back_with_one_warning(fresh, monkeypatch):
    monkeypatch.setenv("CC", "false")  # a "compiler" that exits 1
    mp = VEHICLES["midsize-sedan"]
    state, c, r = VehicleState(0.0, 0.0, 0.2, 15.0, 0.0, 0.0, 2), Controls(0.5, 0.0, 0.1), Road(0.02, 0.0)
    with pytest.warns(RuntimeWarning, match=r"C vehicle kernel is unavailable \(the C compiler 'false' failed"):
        kernel = kernels.float_kernel(mp)
    assert hasattr(kernel, "source")  # the Python kernel
    assert bits(kernel(*state, *c, *r, 5, 0.02)) == bits(compile_kernel(mp)(*state, *c, *r, 5, 0.02))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # one warning per process: the next vehicle says nothing
        assert hasattr(kernels.float_kernel(VEHICLES["suv"], kinematic=True), "source")


def test_missing_compiler_falls_back(fresh, monkeypatch):
    monkeypatch.setenv("CC", str(fresh / "no-such-cc"))
    with pytest.warns(RuntimeWarning, match="cannot be run"):
        assert hasattr(kernels.float_kernel(VEHICLES["city-car"]), "source")


@needs_cc
def test_a_trace_c_cannot_express_falls_back_for_that_vehicle_only(fresh, monkeypatch):
    real = kernels.c_kernel

    def picky(mp, kinematic=False, packed=False):
        if mp is VEHICLES["suv"]:
            raise Unsupported("no C form of 'cbrt'")
        if mp is VEHICLES["city-car"]:
            raise ZeroDivisionError("a defect")  # not a BuildError: reported alike, never a traceback
        return real(mp, kinematic, packed)

    monkeypatch.setattr(kernels, "c_kernel", picky)
    with pytest.warns(RuntimeWarning, match="no C form of 'cbrt'"):
        assert hasattr(kernels.float_kernel(VEHICLES["suv"]), "source")
    assert not hasattr(kernels.float_kernel(VEHICLES["midsize-sedan"]), "source")  # the others still compile
    assert hasattr(kernels.float_kernel(VEHICLES["city-car"]), "source")
    monkeypatch.setenv("VDM_TRAFFIC_KERNEL", "c")
    with pytest.raises(InputError, match="cannot be built: ZeroDivisionError: a defect"):
        kernels.build_kernel(VEHICLES["city-car"])


def test_c_choice_with_a_failing_compiler_is_a_one_line_input_error(fresh, monkeypatch):
    monkeypatch.setenv("VDM_TRAFFIC_KERNEL", "c")
    monkeypatch.setenv("CC", "false")
    with pytest.raises(InputError, match="VDM_TRAFFIC_KERNEL=c: the C vehicle kernel cannot be built") as err:
        kernels.float_kernel(VEHICLES["midsize-sedan"])
    assert "\n" not in str(err.value)
    monkeypatch.setenv("VDM_TRAFFIC_KERNEL", "fast")
    with pytest.raises(InputError, match="VDM_TRAFFIC_KERNEL: expected one of auto, python, c, got 'fast'"):
        kernels.float_kernel(VEHICLES["suv"])


def test_c_choice_through_the_cli(tmp_path):
    env = {**os.environ, "VDM_TRAFFIC_KERNEL": "c", "CC": "false", "VDM_TRAFFIC_CACHE_DIR": str(tmp_path / "c")}
    proc = subprocess.run([sys.executable, "-m", "vdm_traffic.cli", "maneuver", "step-steer", "--preset", "suv",
                           "--speed", "20", "--steer", "0.05", "--duration", "1", "--out", str(tmp_path / "m.csv")],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "C vehicle kernel cannot be built" in proc.stderr


CHILD = """
import json, sys
from vdm_traffic.vehicle import cbuild
from vdm_traffic.vehicle.kernels import float_kernel
from vdm_traffic.vehicle.params import load_preset
from vdm_traffic.vehicle.state import compile_params
k = float_kernel(compile_params(load_preset(sys.argv[1])), packed=True)
print(json.dumps({**cbuild.STATS, "python": hasattr(k, "source"), "result": repr(k(5, 0.02, (0.0, 0.0, 0.1, 10.0,
      0.0, 0.01, 0), (0.3, 0.0, 0.05), (0.0, 0.0, 0.0)))}))
"""


def child(env, preset="electric-sedan"):
    proc = subprocess.run([sys.executable, "-c", CHILD, preset], capture_output=True, text=True,
                          env={**os.environ, **env}, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def _cached(directory: Path) -> tuple[int, int, int]:
    """(extensions, index files, anything else) in a kernel cache directory."""
    names = [p.name for p in directory.iterdir()]
    kernels_ = sum(n.startswith("vdm_kernel_") for n in names)
    indices = sum(n.startswith("vdm_index_") for n in names)
    return kernels_, indices, len(names) - kernels_ - indices


@needs_cc
def test_disk_cache_is_loaded_in_a_fresh_process_without_compiling(tmp_path):
    env = {"VDM_TRAFFIC_CACHE_DIR": str(tmp_path / "cache"), "VDM_TRAFFIC_KERNEL": "c"}
    first, second = child(env), child(env)
    assert (first["compiled"], first["loaded"], first["indexed"]) == (1, 1, 0) and first["seconds"] > 0.0
    # the second process neither compiles nor generates the source: the index names the extension
    assert (second["compiled"], second["loaded"], second["indexed"]) == (0, 1, 1)
    assert second["result"] == first["result"]
    assert _cached(tmp_path / "cache") == (1, 1, 0)  # no temporary left behind
    # another compiler command is another file: a stale build is never loaded
    third = child({**env, "CC": "cc -g0"})
    assert third["compiled"] == 1 and third["indexed"] == 0 and _cached(tmp_path / "cache") == (2, 2, 0)


@needs_cc
def test_a_stale_or_damaged_index_is_rebuilt(fresh):
    mp = VEHICLES["compact-hatchback"]
    cache = fresh / "cache"
    c_kernel(mp)
    (index,) = cache.glob("vdm_index_*")
    for text in ("vdm_kernel_0000", "not a module name\n", ""):  # a pruned extension's name, garbage, empty
        index.write_text(text)
        cbuild._MODULES.clear()
        indexed = cbuild.STATS["indexed"]
        kernel = c_kernel(mp, packed=True)
        assert cbuild.STATS["indexed"] == indexed and index.read_text().startswith("vdm_kernel_")
        assert kernel(5, 0.02, (0.0, 0.0, 0.1, 10.0, 0.0, 0.01, 0), (0.3, 0.0, 0.05), (0.0, 0.0, 0.0))


def test_the_index_key_says_what_the_source_depends_on(tmp_path):
    from vdm_traffic.vehicle import ckernel
    mp = VEHICLES["midsize-sedan"]
    key = ckernel.kernel_key(mp, False)
    assert key is not None and key == ckernel.kernel_key(compile_params(load_preset("midsize-sedan")), False)
    assert ckernel.kernel_key(mp, True) != key
    assert ckernel.kernel_key(mp._replace(mass=mp.mass + 1e-9), False) != key  # exact: repr of the floats
    assert ckernel.kernel_key(mp._replace(mass=np.float64(mp.mass)), False) is None  # not plain: no index
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "a.py").write_text("x = 1\n")
    before = cbuild.code_digest(package)
    (package / "a.py").write_text("x = 2\n")
    cbuild.code_digest.cache_clear()
    assert cbuild.code_digest(package) != before  # any edit of the package: another key
    cbuild.code_digest.cache_clear()


@needs_cc
def test_concurrent_builds_and_an_unwritable_cache(tmp_path):
    env = {**os.environ, "VDM_TRAFFIC_CACHE_DIR": str(tmp_path / "shared"), "VDM_TRAFFIC_KERNEL": "c"}
    procs = [subprocess.Popen([sys.executable, "-c", CHILD, "suv"], stdout=subprocess.PIPE, text=True, env=env,
                              cwd=ROOT) for _ in range(2)]  # two batch workers compiling the same kernel at once
    results = [json.loads(p.communicate(timeout=120)[0]) for p in procs]
    assert results[0]["result"] == results[1]["result"] and _cached(tmp_path / "shared") == (1, 1, 0)
    (tmp_path / "file").write_text("")
    unwritable = child({"VDM_TRAFFIC_CACHE_DIR": str(tmp_path / "file" / "cache"), "VDM_TRAFFIC_KERNEL": "c"}, "suv")
    assert not unwritable["python"] and unwritable["compiled"] == 1 and unwritable["result"] == results[0]["result"]


def test_source_is_a_function_of_the_vehicle_only():
    """Equal vehicles give the same source (one cached file), other parameters another one."""
    sedan = c_source(VEHICLES["midsize-sedan"])
    assert c_source(compile_params(load_preset("midsize-sedan"))) == sedan and cbuild.NAME_MARK in sedan
    assert c_source(VEHICLES["midsize-sedan"]._replace(mass=1501.0)) != sedan
    assert str(Path.home()) not in sedan and "1500" not in sedan  # m g folded: 14709.974999999999


@pytest.mark.sumo
@needs_cc
@pytest.mark.parametrize("scenario, duration", [("highway_merge", "100"), ("hilly_rural", "120")])
def test_cosimulation_rows_are_identical_with_either_kernel(tmp_path, monkeypatch, scenario, duration):
    """VDM_TRAFFIC_KERNEL=c runs the C vehicle kernel and the C drive() (driver/cdrive.py), =python both in
    Python: the rows are the same (hilly_rural at 115.7 s caught a C compiler's pow(a, 2.0) -> a * a)."""
    monkeypatch.setenv("VDM_TRAFFIC_CACHE_DIR", str(tmp_path / "cache"))
    runs = {}
    for choice in ("python", "c"):
        monkeypatch.setenv("VDM_TRAFFIC_KERNEL", choice)
        summary = run_scenario(SHIPPED / scenario / "scenario.toml", tmp_path / choice, "--duration", duration)
        runs[choice] = (summary["egos"], trajectory(tmp_path / choice))
    assert len(list((tmp_path / "cache").glob("vdm_kernel_*"))) == 2  # the c run built its two extensions
    (egos_py, rows_py), (egos_c, rows_c) = runs["python"], runs["c"]
    assert egos_py == egos_c and egos_py["ego"]["rows"] > 300
    assert rows_py.keys() == rows_c.keys()
    for column, values in rows_py.items():  # numbers bit for bit (NaN included), strings equal
        other = rows_c[column]
        assert values.dtype == other.dtype, column
        assert values.tolist() == other.tolist() if values.dtype == object else values.tobytes() == other.tobytes()


@needs_cc
def test_the_disk_cache_keeps_the_most_recently_used_kernels(fresh, monkeypatch):
    """Beyond MAX_CACHED files, a new build removes the least recently used (loading renews a file's time)."""
    import importlib.machinery
    monkeypatch.setattr(cbuild, "MAX_CACHED", 2)
    monkeypatch.setattr(cbuild, "_MODULES", {})  # nothing loaded in this process: each kernel from this cache
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    cache = fresh / "cache"
    names = ["midsize-sedan", "suv", "compact-hatchback"]
    built = []
    for name in names[:2]:
        kernels.float_kernel(VEHICLES[name])
        (new,) = set(cache.glob("vdm_kernel_*" + suffix)) - set(built)
        built.append(new)
    first, second = built
    os.utime(first, (1000.0, 1000.0))  # explicit times (no sleeps: file systems differ in resolution)
    os.utime(second, (2000.0, 2000.0))
    kernels.clear_caches()
    cbuild._MODULES.clear()
    kernels.float_kernel(VEHICLES[names[0]])  # loaded from disk: its time renewed, now the most recent
    kernels.float_kernel(VEHICLES[names[2]])  # a third build: the least recently used (second) goes
    assert first.is_file() and not second.is_file()
    assert len(list(cache.glob("vdm_kernel_*" + suffix))) == 2
