"""A Gymnasium environment on SUMO traffic with the dynamic ego, in highway-env's conventions.

    import gymnasium, vdm_traffic.env
    env = gymnasium.make("vdm_traffic/Sumo-v0", scenario="sumo_scenarios/highway_merge/scenario.toml",
                         config={"action": {"type": "ContinuousAction"}})

In a process that has not imported this package (AsyncVectorEnv workers), use the id
"vdm_traffic.env:vdm_traffic/Sumo-v0": gymnasium imports the module first. Needs the `[rl]`
extra (gymnasium). See docs/env.md.
"""

from gymnasium.envs.registration import register, registry

from vdm_traffic.env.config import DEFAULT_CONFIG, ConfigError
from vdm_traffic.env.sumo_env import SumoEnv

ENV_ID = "vdm_traffic/Sumo-v0"
if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="vdm_traffic.env.sumo_env:SumoEnv")

__all__ = ["ENV_ID", "DEFAULT_CONFIG", "ConfigError", "SumoEnv"]
