"""`act_batch`: `DynamicEgo.act` for many dynamic egos, their vehicle models integrated as one numpy batch
(`plugin.DynamicVehicles` from BATCH_MIN_EGOS dynamic egos on)."""

from __future__ import annotations

from vdm_traffic.agents import DynamicEgo
from vdm_traffic.sumo.adapter import Sumo, SumoError
from vdm_traffic.vehicle.model import step as vehicle_step
from vdm_traffic.vehicle.state import Controls, Forces, Road, stack_fields, stack_params, stack_states, unstack_state


def act_batch(agents: list[DynamicEgo], sumo: Sumo, t: float, cache: dict) -> list[tuple[str, Exception]]:
    """`act` for many dynamic egos with their vehicle models as one numpy batch (the same physics;
    numpy's per-call cost makes a batch step with stacking cost ~1 ms + 9 us per ego against ~20 us
    per float-kernel step: the batch wins from about 80 egos). `cache` keeps the stacked parameters.
    Returns the egos whose pose SUMO refused, with the error."""
    key = tuple(a.id for a in agents)
    params = cache.get(key)
    if params is None:
        params = cache[key] = stack_params([a.mp for a in agents])
    first = agents[0]
    h = first.dt / first.control_steps
    for a in agents:
        a.begin_step()
    for j in range(first.control_steps):
        for a in agents:
            a.decide(t, j)
        states, forces = vehicle_step(stack_states([a.state for a in agents]),
                                      stack_fields(Controls, [a.controls for a in agents]), params,
                                      stack_fields(Road, [a.road for a in agents]), h, first.cfg.max_substep)
        for i, a in enumerate(agents):
            a.state, a.forces = unstack_state(states, i), Forces(*(float(f[i]) for f in forces))
    failed = []
    for a in agents:
        try:
            a.push(sumo, t)
        except SumoError as err:
            failed.append((a.id, err))
    return failed
