"""Vehicle model: parameters, pure dynamics, integration, the model interface (`model.py`)."""

from vdm_traffic.vehicle.dynamics import derivatives, kinematic_derivatives
from vdm_traffic.vehicle.model import (CONTROLS_SPEC, ControlsSpec, DynamicBicycle, Inverse, KinematicBicycle,
                                       VehicleModel, step, stepper, vehicle_model)
from vdm_traffic.vehicle.params import VehicleParams, load_params, load_preset, preset_names, resolve_vehicle
from vdm_traffic.vehicle.state import Controls, Forces, ModelParams, Road, VehicleState, compile_params, stack_params

__all__ = [
    "CONTROLS_SPEC", "Controls", "ControlsSpec", "DynamicBicycle", "Forces", "Inverse", "KinematicBicycle",
    "ModelParams", "Road", "VehicleModel", "VehicleParams", "VehicleState", "compile_params", "derivatives",
    "kinematic_derivatives", "load_params", "load_preset", "preset_names", "resolve_vehicle", "stack_params", "step",
    "stepper", "vehicle_model",
]
