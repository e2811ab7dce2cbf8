"""Compiling a generated C source into a CPython extension once, cached on disk, and loading it.

The compiler is $CC (default `cc`), run as
    $CC -O2 -ffp-contract=off -fno-fast-math -fPIC -shared -I<Python include> src.c -o <name><ext suffix> -lm
(-ffp-contract=off: no fused multiply-add, so every operation rounds as Python's floats do).
The file's name is a hash of the source, the compiler command, the Python version and the
extension suffix, so a stale file can never be loaded; it lives in $VDM_TRAFFIC_CACHE_DIR,
else $XDG_CACHE_HOME/vdm_traffic, else ~/.cache/vdm_traffic (a per-process temporary directory
when that cannot be written). It is compiled under a temporary name in that directory and
moved into place with os.replace, so batch workers compiling the same kernel at once never
load a partial file. The directory keeps at most MAX_CACHED kernels (~45 kB each): a file's
time stamp is renewed when it is loaded, and after a new build the least recently used beyond
that are removed (a parameter sweep compiles one kernel per vehicle). `load_keyed` also records, per
key of a source's inputs, which extension it gave (`vdm_index_*` files, pruned alike), so a later
process loads it without generating the source. Every failure is a `BuildError` naming its reason
in one line.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.machinery
import importlib.util
import os
import shlex
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path
from types import ModuleType
from typing import Callable

FLAGS = ("-O2", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-shared")
NAME_MARK = "@MODULE@"  # where the source names its module (PyInit_<name>): filled in from the hash
COMPILE_TIMEOUT = 120.0  # s
MAX_CACHED = 256  # kernel files kept in the cache directory (least recently used removed beyond)
# what this process built or loaded: for tests and the bench ("compiled": compiler runs, "seconds": their time)
STATS = {"compiled": 0, "loaded": 0, "seconds": 0.0, "indexed": 0}  # indexed: loaded through load_keyed's index
_MODULES: dict[str, ModuleType] = {}
# C both extensions (the vehicle kernel, the driver's control period) use, after <Python.h>
C_SHARED = r"""/* bisect.bisect_right: the same comparisons (x < t[mid]), the same index */
static inline long k_bisect(const double *t, long len, double x) {
    long lo = 0, hi = len;
    while (lo < hi) { long mid = (lo + hi) / 2; if (x < t[mid]) hi = mid; else lo = mid + 1; }
    return lo;
}
/* an instance of the tuple subclass `type` owning `items` (all released if one is NULL) */
static PyObject *k_new(PyTypeObject *type, PyObject **items, Py_ssize_t n) {
    PyObject *t = NULL;
    for (Py_ssize_t i = 0; i < n; i++) if (!items[i]) goto fail;
    t = type->tp_alloc(type, n);  /* as tuple's own subtype new does */
    if (!t) goto fail;
    for (Py_ssize_t i = 0; i < n; i++) PyTuple_SET_ITEM(t, i, items[i]);
    return t;
fail:
    for (Py_ssize_t i = 0; i < n; i++) Py_XDECREF(items[i]);
    return NULL;
}
"""
_temp_dir: list[Path] = []


class BuildError(Exception):
    """The extension cannot be built or loaded here (the message says why, in one line)."""


def cache_dir() -> Path:
    """Where compiled kernels are kept (see the module doc)."""
    explicit = os.environ.get("VDM_TRAFFIC_CACHE_DIR")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "vdm_traffic"


def _writable_dir() -> Path:
    d = cache_dir()
    try:
        d.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=d, prefix=".probe-")
        os.close(fd)
        os.unlink(probe)
        return d
    except OSError:
        if not _temp_dir:
            _temp_dir.append(Path(tempfile.mkdtemp(prefix="vdm_traffic-kernels-")))
        return _temp_dir[0]


def compile_command() -> list[str]:
    """The compiler and its flags (without the source and output files)."""
    cc = shlex.split(os.environ.get("CC") or "cc") or ["cc"]
    return [*cc, *FLAGS, "-I" + _python_include()]


@functools.cache
def _python_include() -> str:
    return sysconfig.get_paths()["include"]  # (~0.2 ms a call; the same for the whole process)


def module_name(source: str, command: list[str]) -> str:
    """vdm_kernel_<hash of the source, the compiler command, the Python version, the extension suffix>."""
    key = "\0".join((source, shlex.join(command), sys.version, importlib.machinery.EXTENSION_SUFFIXES[0]))
    return "vdm_kernel_" + hashlib.sha256(key.encode()).hexdigest()[:32]


def _compile(source: str, command: list[str], target: Path) -> None:
    headers = Path(_python_include()) / "Python.h"
    if not headers.is_file():
        raise BuildError(f"no Python headers ({headers} is missing; install the python3-dev package)")
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    os.close(fd)
    src = tmp + ".c"
    try:
        Path(src).write_text(source)
        t0 = time.perf_counter()
        try:
            done = subprocess.run([*command, src, "-o", tmp, "-lm"], capture_output=True, text=True,
                                  timeout=COMPILE_TIMEOUT)
        except (OSError, subprocess.SubprocessError) as err:
            raise BuildError(f"the C compiler {command[0]!r} cannot be run ({type(err).__name__}: {err}; "
                             "set CC to a C compiler)") from None
        STATS["seconds"] += time.perf_counter() - t0
        if done.returncode != 0:
            first = next((line for line in (done.stderr + done.stdout).splitlines() if line.strip()), "no output")
            raise BuildError(f"the C compiler {command[0]!r} failed (exit {done.returncode}): {first.strip()}")
        STATS["compiled"] += 1
        os.replace(tmp, target)
        _prune(target.parent)
    except OSError as err:
        raise BuildError(f"cannot write the compiled kernel in {target.parent} ({err})") from None
    finally:
        for path in (src, tmp):
            if os.path.exists(path):
                os.unlink(path)


def _prune(directory: Path) -> None:
    """Remove the least recently used kernel files beyond MAX_CACHED, and index files alike (best effort:
    another process may remove the same file first)."""
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    for pattern in ("vdm_kernel_*" + suffix, "vdm_index_*"):
        files = []
        for path in directory.glob(pattern):
            try:
                files.append((path.stat().st_mtime, path))
            except OSError:
                continue
        for _, path in sorted(files)[:max(len(files) - MAX_CACHED, 0)]:
            try:
                path.unlink()
            except OSError:
                pass


def load_extension(source: str) -> ModuleType:
    """The extension compiled from `source` (which names its module NAME_MARK), compiled on first use."""
    command = compile_command()
    name = module_name(source, command)
    module = _MODULES.get(name)
    if module is not None:
        return module
    target = _writable_dir() / (name + importlib.machinery.EXTENSION_SUFFIXES[0])
    if not target.is_file():
        _compile(source.replace(NAME_MARK, name), command, target)
    return _load(name, target)


def load_keyed(key: str, make_source: Callable[[], str]) -> ModuleType:
    """`load_extension(make_source())`, without calling `make_source` when a process before recorded which
    extension `key` gave (an index file in the cache directory, `vdm_index_<hash>`, next to the extension).
    `key` must say everything the source depends on (the caller's inputs and code); the compiler command,
    the Python version and the extension suffix are added here. Generating a vehicle kernel's source costs
    ~3-4 ms per process (its trace and C emission); the index read ~0.1 ms."""
    command = compile_command()
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    digest = hashlib.sha256("\0".join((key, shlex.join(command), sys.version, suffix)).encode()).hexdigest()[:32]
    directory = _writable_dir()
    index = directory / f"vdm_index_{digest}"
    try:
        name = index.read_text().strip()
    except (OSError, UnicodeDecodeError):
        name = ""
    if name.startswith("vdm_kernel_") and name.isidentifier():
        module = _MODULES.get(name)
        if module is not None:
            return module
        target = directory / (name + suffix)
        if target.is_file():
            try:
                os.utime(index)
            except OSError:
                pass
            STATS["indexed"] += 1
            return _load(name, target)
    module = load_extension(make_source())
    try:  # moved into place whole, as the extensions are (a concurrent reader sees no partial name)
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{index.name}.", suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            f.write(module.__name__)
        os.replace(tmp, index)
    except OSError:
        pass  # no index: the next process generates the source again
    return module


def plain(value: object) -> bool:
    """A number, string, bool, None or (named) tuple of them: a value whose repr says it exactly."""
    if isinstance(value, tuple):
        return all(plain(v) for v in value)
    return value is None or type(value) in (float, int, bool, str)


@functools.cache
def code_digest(package: Path) -> str | None:
    """sha256 of the modules in `package` (once per process); None if they cannot be read."""
    h = hashlib.sha256()
    try:
        for path in sorted(package.glob("*.py")):
            h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    except OSError:
        return None
    return h.hexdigest()


def _load(name: str, target: Path) -> ModuleType:
    try:
        os.utime(target)  # recently used: kept by _prune
    except OSError:
        pass
    try:
        loader = importlib.machinery.ExtensionFileLoader(name, str(target))
        spec = importlib.util.spec_from_file_location(name, str(target), loader=loader)
        module = importlib.util.module_from_spec(spec)
        loader.exec_module(module)
    except Exception as err:  # a foreign or damaged file: ImportError, OSError
        raise BuildError(f"cannot load {target} ({type(err).__name__}: {err})") from None
    STATS["loaded"] += 1
    _MODULES[name] = module
    return module
