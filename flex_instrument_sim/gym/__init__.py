"""Gymnasium environments of the plant, registered on import (gymnasium 1.x has no plugin entry
points: `gymnasium.make("flex_instrument_sim.gym:flex_instrument_sim/ReachTip-v0")` imports this
module first):

- flex_instrument_sim/ReachTip-v0: bring the tip to a random target travel along the tube;
- flex_instrument_sim/TrackTip-v0: follow a target moving as the paper's fine-manipulation sine.

Both take the keyword arguments scenario (a name or path), overrides (dotted keys as `--set`:
value), control_period_s and render_mode="rgb_array"; `gymnasium.make_vec(id, num_envs=n,
vectorization_mode="vector_entry_point")` gives the batched `InstrumentVectorEnv`. See doc/learning.md.
"""

from __future__ import annotations

from functools import partial

from gymnasium.envs.registration import register, registry

from .envs import InstrumentEnv, InstrumentVectorEnv
from .tasks import DEFAULT_CONTROL_PERIOD_S, EPISODE_S, Obs, TaskSettings

NAMESPACE = "flex_instrument_sim"
#: id -> task of the registered environments
TASKS = {f"{NAMESPACE}/ReachTip-v0": "reach", f"{NAMESPACE}/TrackTip-v0": "track"}
#: The registered TimeLimit: EPISODE_S of control periods at the default period.
MAX_EPISODE_STEPS = round(EPISODE_S / DEFAULT_CONTROL_PERIOD_S)


# entry points as partials of the classes, not lambdas: an environment's spec, and so the
# environment, then pickles
for _id, _task in TASKS.items():
    if _id not in registry:
        register(id=_id, entry_point=partial(InstrumentEnv, _task), vector_entry_point=partial(InstrumentVectorEnv, _task),
                 max_episode_steps=MAX_EPISODE_STEPS)

__all__ = ["InstrumentEnv", "InstrumentVectorEnv", "MAX_EPISODE_STEPS", "Obs", "TASKS", "TaskSettings"]
