"""SUMO bridge: `adapter` is the only module that imports libsumo / traci."""
