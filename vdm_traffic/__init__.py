"""vdm-traffic: a dynamic-bicycle-model ego vehicle co-simulated with SUMO through libsumo."""

__version__ = "0.1.0"
