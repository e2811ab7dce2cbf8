"""The vehicle-model interface and its two implementations, the dynamic and the kinematic bicycle.

Waymax style: a model is bound to one vehicle's parameters and offers
    state, forces = model.step(state, controls, road, dt)     # advance dt seconds
    wanted = model.inverse(speed, accel, yaw_rate, road, gear)  # controls for a wanted motion
    controls = model.controls_spec.clip(wanted.controls)       # made applicable
plus `derivatives` (the right-hand side, for linearisation and the first row of a recording).

`step` (also a module function, for callers holding `ModelParams`) runs one vehicle on plain
floats through the straight-line kernel `codegen` generates from the generic code, and a batch
(arrays with a leading vehicle axis, `stack_params`) through the generic code itself
(`integrate.step_generic` on numpy). The physics is written once, in `dynamics.py`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Callable, ClassVar, Protocol, runtime_checkable

from vdm_traffic.vehicle.backend import FloatOps, clip, ops_for
from vdm_traffic.vehicle.kernels import float_kernel
from vdm_traffic.vehicle.dynamics import StateDerivative, derivatives, kinematic_derivatives
from vdm_traffic.vehicle.gearbox import gear_for_speed
from vdm_traffic.vehicle.integrate import DEFAULT_MAX_SUBSTEP, step_generic, substeps
from vdm_traffic.vehicle.inverse import Inverse, inverse, understeer_gradient
from vdm_traffic.vehicle.state import Controls, Forces, ModelParams, Road, VehicleState


@dataclass(frozen=True)
class ControlsSpec:
    """The controls' ranges (throttle, brake in [0, 1], steer in [-1, 1], + = left)."""

    lower: Controls
    upper: Controls

    def clip(self, c: Controls) -> Controls:
        """c limited to the ranges (floats)."""
        return Controls(*(clip(v, lo, hi) for v, lo, hi in zip(c, self.lower, self.upper)))

    def contains(self, c: Controls) -> bool:
        return all(lo <= v <= hi for v, lo, hi in zip(c, self.lower, self.upper))


CONTROLS_SPEC = ControlsSpec(lower=Controls(0.0, 0.0, -1.0), upper=Controls(1.0, 1.0, 1.0))


@runtime_checkable
class VehicleModel(Protocol):
    """What the co-simulation, the manoeuvres and a user's loop need from a vehicle model."""

    params: ModelParams
    controls_spec: ControlsSpec

    def step(self, state: VehicleState, controls: Controls, road: Road, dt: float) -> tuple[VehicleState, Forces]:
        """Advance dt seconds with controls and road held; the forces of the last substep."""
        ...

    def derivatives(self, state: VehicleState, controls: Controls, road: Road = Road()
                    ) -> tuple[StateDerivative, Forces]:
        """Time derivative of the state and the force breakdown at it."""
        ...

    def inverse(self, speed: float, accel: float, yaw_rate: float, road: Road = Road(), gear: int | None = None
                ) -> Inverse:
        """The controls giving body acceleration accel [m/s^2] and yaw rate [rad/s] at speed [m/s]
        in gear (default: the gear the automatic holds at that speed, light load); not clipped."""
        ...


def step(state: VehicleState, controls: Controls, params: ModelParams, road: Road, dt: float,
         max_substep: float = DEFAULT_MAX_SUBSTEP, kinematic: bool = False) -> tuple[VehicleState, Forces]:
    """Advance `state` by dt seconds in substeps of at most max_substep; the new state and the
    forces of the last substep. One vehicle (floats) runs its generated kernel, a batch (arrays)
    the generic code."""
    n = substeps(dt, max_substep)
    xp = ops_for(state.vx)
    if xp is FloatOps:
        return float_kernel(params, kinematic)(*state, *controls, *road, n, dt / n)
    return step_generic(state, controls, params, road, n, dt / n, kinematic, xp)


def stepper(params: ModelParams, dt: float, max_substep: float = DEFAULT_MAX_SUBSTEP,
            kinematic: bool = False) -> Callable[[VehicleState, Controls, Road], tuple[VehicleState, Forces]]:
    """`step` of one vehicle (floats) with the parameters and dt fixed, for loops that advance it
    by the same dt many times: the kernel and the substep count are looked up once, and the
    packed kernel takes the three tuples as they are (no wrapper frame, no 15 arguments per call)."""
    n = substeps(dt, max_substep)
    return partial(float_kernel(params, kinematic, packed=True), n, dt / n)


@dataclass(frozen=True)
class _Bicycle:
    """A bicycle model bound to one vehicle (floats) or a stacked batch (arrays, `stack_params`)."""

    params: ModelParams
    max_substep: float = DEFAULT_MAX_SUBSTEP
    kinematic: ClassVar[bool]
    controls_spec: ClassVar[ControlsSpec] = CONTROLS_SPEC

    def step(self, state: VehicleState, controls: Controls, road: Road, dt: float) -> tuple[VehicleState, Forces]:
        return step(state, controls, self.params, road, dt, self.max_substep, self.kinematic)

    def stepper(self, dt: float) -> Callable[[VehicleState, Controls, Road], tuple[VehicleState, Forces]]:
        """`step` of one vehicle with dt fixed (see the module function `stepper`)."""
        return stepper(self.params, dt, self.max_substep, self.kinematic)

    def derivatives(self, state: VehicleState, controls: Controls, road: Road = Road()
                    ) -> tuple[StateDerivative, Forces]:
        return (kinematic_derivatives if self.kinematic else derivatives)(state, controls, self.params, road)

    def inverse(self, speed: float, accel: float, yaw_rate: float, road: Road = Road(), gear: int | None = None
                ) -> Inverse:
        mp = self.params
        gear = gear_for_speed(speed, mp) if gear is None else gear
        return inverse(mp, speed, accel, yaw_rate, road, gear, self._understeer(), not self.kinematic)

    def _understeer(self) -> float:
        return 0.0


class DynamicBicycle(_Bicycle):
    """The dynamic bicycle (linear, saturating, fiala or pacejka tires, blended to kinematic at low speed);
    its inverse steer is the steady state of the linear tires (cornering_stiffness_*),
    delta = atan(L r / v) + K v r, and its inverse force holds the steady turn's cornering drag."""

    kinematic: ClassVar[bool] = False

    def _understeer(self) -> float:
        return understeer_gradient(self.params)


class KinematicBicycle(_Bicycle):
    """The kinematic bicycle (no tire slip: r = v tan(delta) / L, v_y = l_r r) with the same
    longitudinal model; its inverse steer is delta = atan(L r / v)."""

    kinematic: ClassVar[bool] = True


def vehicle_model(params: ModelParams, kinematic: bool = False, max_substep: float = DEFAULT_MAX_SUBSTEP
                  ) -> DynamicBicycle | KinematicBicycle:
    """The model of a vehicle: the dynamic bicycle, or the kinematic one."""
    return (KinematicBicycle if kinematic else DynamicBicycle)(params, max_substep)


__all__ = ["CONTROLS_SPEC", "ControlsSpec", "DynamicBicycle", "Inverse", "KinematicBicycle", "VehicleModel", "step",
           "stepper", "vehicle_model"]
