"""Vehicle model: parameters, pure dynamics, integration."""

from vdm_traffic.vehicle.dynamics import derivatives, kinematic_derivatives
from vdm_traffic.vehicle.integrate import step
from vdm_traffic.vehicle.params import VehicleParams, load_params, load_preset, preset_names, resolve_vehicle
from vdm_traffic.vehicle.state import Controls, Forces, ModelParams, Road, VehicleState, compile_params, stack_params

__all__ = [
    "Controls", "Forces", "ModelParams", "Road", "VehicleParams", "VehicleState", "compile_params",
    "derivatives", "kinematic_derivatives", "load_params", "load_preset", "preset_names", "resolve_vehicle",
    "stack_params", "step",
]
