"""vdm-traffic: a dynamic-bicycle-model ego vehicle co-simulated with SUMO through libsumo.

`DynamicVehicles` (the TraCI step-listener plug-in) and `Simulation` (a steppable scenario run)
are imported on first use, so `import vdm_traffic` does not load SUMO.
"""

from vdm_traffic._version import __version__
__all__ = ["DynamicVehicles", "Simulation", "__version__"]


def __getattr__(name: str):
    if name == "DynamicVehicles":
        from vdm_traffic.plugin import DynamicVehicles

        return DynamicVehicles
    if name == "Simulation":
        from vdm_traffic.simulation import Simulation

        return Simulation
    raise AttributeError(f"module 'vdm_traffic' has no attribute {name!r}")
