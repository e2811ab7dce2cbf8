"""Which float kernel a vehicle runs: the C one (`ckernel`) when it can be built, else the Python one (`codegen`);
and the same choice for the driver's control period (`driver.cdrive`, `choose_kernel`).

Both vehicle kernels are emitted from the same trace of the generic physics and give bit-identical results
(tests/test_ckernel.py); the C kernel costs ~1 us per call instead of ~9 us (warm). The C driver mirrors
`driver.drive` bit for bit (tests/test_cdrive.py). The environment variable VDM_TRAFFIC_KERNEL chooses,
for both:
    auto (default)  the C kernel; if it cannot be built (no compiler, no Python headers, a compile
                    or load error) the Python kernel, with one warning per process and kernel (vehicle,
                    driver) naming the reason
    python          the Python kernel, never compiling
    c               the C kernel, or a one-line InputError saying why it cannot be built
Kernels are cached per vehicle in memory here, and the compiled C extension on disk (`cbuild`).
"""

from __future__ import annotations

import os
import warnings
from typing import Any, Callable

from vdm_traffic.errors import InputError
from vdm_traffic.vehicle.cbuild import BuildError
from vdm_traffic.vehicle.ckernel import Unsupported, c_kernel
from vdm_traffic.vehicle.codegen import compile_kernel
from vdm_traffic.vehicle.state import Forces, ModelParams, VehicleState

ENV_KERNEL = "VDM_TRAFFIC_KERNEL"
KERNEL_CHOICES = ("auto", "python", "c")

_BY_ID: tuple[dict[int, tuple[ModelParams, Callable]], ...] = ({}, {}, {}, {})  # dynamic, kinematic; packed alike
_BY_VALUE: dict[tuple[ModelParams, bool, bool], Callable] = {}
CACHE_SIZE = 256  # kernels per cache; the oldest is dropped beyond this
# auto: why a C kernel ("vehicle", "driver") cannot be built in this process (not retried: each attempt would
# run the compiler); whether its one warning was given
_unavailable: dict[str, str] = {}
_warned: dict[str, bool] = {}


def kernel_choice() -> str:
    """VDM_TRAFFIC_KERNEL, checked."""
    choice = os.environ.get(ENV_KERNEL, "auto").strip().lower() or "auto"
    if choice not in KERNEL_CHOICES:
        raise InputError(f"{ENV_KERNEL}: expected one of {', '.join(KERNEL_CHOICES)}, got {choice!r}")
    return choice


def build_kernel(params: ModelParams, kinematic: bool = False, packed: bool = False
                 ) -> Callable[..., tuple[VehicleState, Forces]]:
    """A new kernel of the kind VDM_TRAFFIC_KERNEL asks for (no in-memory cache)."""
    return choose_kernel(lambda: c_kernel(params, kinematic, packed),
                         lambda: compile_kernel(params, kinematic, packed), "vehicle")


def choose_kernel(build_c: Callable[[], Callable], build_python: Callable[[], Callable], what: str) -> Callable:
    """`build_c()` or `build_python()`, as VDM_TRAFFIC_KERNEL asks (see the module doc): `what` names the
    kernel ("vehicle", "driver") in the one warning and the error. A C build that failed is not retried
    in this process."""
    choice = kernel_choice()
    if choice == "c" or (choice == "auto" and what not in _unavailable):
        try:
            return build_c()
        except Exception as err:  # BuildError says why; anything else is a defect, reported the same way
            reason = str(err) if isinstance(err, BuildError) else f"{type(err).__name__}: {err}"
            if choice == "c":
                raise InputError(f"{ENV_KERNEL}=c: the C {what} kernel cannot be built: {reason}") from None
            if not isinstance(err, Unsupported):  # Unsupported: this vehicle's trace only, others may compile
                _unavailable[what] = reason
            if what not in _warned:
                _warned[what] = True
                warnings.warn(f"vdm_traffic: the C {what} kernel is unavailable ({reason}); running the Python "
                              f"kernel (same results, slower; {ENV_KERNEL}=python says nothing)", RuntimeWarning,
                              stacklevel=3)
    return build_python()


def _bounded_put(cache: dict, key: Any, value: Any) -> None:
    if len(cache) >= CACHE_SIZE:
        del cache[next(iter(cache))]
    cache[key] = value


def float_kernel(params: ModelParams, kinematic: bool = False, packed: bool = False
                 ) -> Callable[..., tuple[VehicleState, Forces]]:
    """The float step kernel for these parameters (`build_kernel`), built on first use.

    (x, y, yaw, vx, vy, yaw_rate, gear, throttle, brake, steer, grade, bank, mu, n, h), or
    packed (n, h, state, controls, road) -> (VehicleState, Forces): n substeps of h seconds.
    Looked up by identity first (hashing the parameter tables costs ~2 us, too much for every
    step; the cache holds the parameters, so an id is not reused while cached), then by value,
    so equal vehicles (the same preset in many runs of a batch worker) share one kernel.
    """
    by_id = _BY_ID[kinematic + 2 * packed]
    hit = by_id.get(id(params))
    if hit is not None and hit[0] is params:
        return hit[1]
    kernel = _BY_VALUE.get((params, kinematic, packed))
    if kernel is None:
        kernel = build_kernel(params, kinematic, packed)
        _bounded_put(_BY_VALUE, (params, kinematic, packed), kernel)
    _bounded_put(by_id, id(params), (params, kernel))
    return kernel


def clear_caches() -> None:
    """Forget the kernels built in this process and a failed C build (tests; a changed VDM_TRAFFIC_KERNEL)."""
    for cache in (*_BY_ID, _BY_VALUE, _unavailable, _warned):
        cache.clear()
