"""The Gymnasium environments: one instrument (`InstrumentEnv`) and n instruments stepped by one
compiled call (`InstrumentVectorEnv`), both over `tasks.Instruments`, so that they compute the
same numbers."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Optional, Union

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .render import draw_instrument
from .tasks import DEFAULT_CONTROL_PERIOD_S, DEFAULT_SCENARIO, DEFAULT_SETTINGS, Instruments, TaskSettings

#: render_fps: one frame per control period at the default period (10 ms)
_METADATA = {"render_modes": ["rgb_array"], "render_fps": 100, "autoreset_mode": AutoresetMode.NEXT_STEP}


class InstrumentEnv(gymnasium.Env):
    """One instrument in the tube under a task ("reach": ReachTip, "track": TrackTip). Action:
    the insertion velocity command as a share of max_speed, in [-1, 1]; observation: `tasks.Obs`;
    reward: minus the tip's error (m) minus the force penalty; info: the true values. A physics
    step that fails ends the episode (truncated, info["step_failed"])."""

    metadata = _METADATA

    def __init__(self, task: str, scenario: Union[str, Path] = DEFAULT_SCENARIO,
                 overrides: Optional[Mapping[str, Any]] = None, control_period_s: float = DEFAULT_CONTROL_PERIOD_S,
                 settings: TaskSettings = DEFAULT_SETTINGS, render_mode: Optional[str] = None):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode {render_mode!r}: allowed None or 'rgb_array'")
        self.render_mode = render_mode
        self.instruments = Instruments(task, 1, scenario, overrides, control_period_s, settings)
        self.observation_space = self.instruments.observation_space
        self.action_space = self.instruments.action_space
        self._skip = np.zeros(1, dtype=np.bool_)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        self.instruments.reset(0, self.np_random)
        return self.instruments.observations()[0], self._info(False)

    def step(self, action):
        reward, terminated, failed = self.instruments.advance(np.asarray(action).reshape(1, 1), self._skip)
        return (self.instruments.observations()[0], float(reward[0]), bool(terminated[0]), bool(failed[0]),
                self._info(bool(failed[0])))

    def _info(self, failed: bool) -> dict:
        info = {key: float(values[0]) for key, values in self.instruments.true_values().items()}
        info["step_failed"] = failed
        return info

    def render(self):
        if self.render_mode == "rgb_array":
            return draw_instrument(self.instruments, 0)
        return None


class InstrumentVectorEnv(VectorEnv):
    """num_envs instruments under a task, stepped together (`physics.batch.step_batch`: one compiled
    call per control period, parallel over the instruments, which also reads them out). Sub-environment i is seeded seed + i
    at reset(seed); autoreset NEXT_STEP: the step after an episode ends resets that instrument
    (reward 0, neither terminated nor truncated). Episodes are truncated after max_episode_steps."""

    metadata = _METADATA

    def __init__(self, task: str, num_envs: int, scenario: Union[str, Path] = DEFAULT_SCENARIO,
                 overrides: Optional[Mapping[str, Any]] = None, control_period_s: float = DEFAULT_CONTROL_PERIOD_S,
                 settings: TaskSettings = DEFAULT_SETTINGS, max_episode_steps: Optional[int] = None,
                 render_mode: Optional[str] = None):
        if num_envs < 1:
            raise ValueError(f"num_envs = {num_envs}: must be at least 1")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode {render_mode!r}: allowed None or 'rgb_array'")
        self.render_mode = render_mode
        self.num_envs = num_envs
        self.instruments = Instruments(task, num_envs, scenario, overrides, control_period_s, settings)
        self.single_observation_space = self.instruments.observation_space
        self.single_action_space = self.instruments.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.max_episode_steps = max_episode_steps
        self._rngs = [seeding.np_random()[0] for _ in range(num_envs)]
        self._elapsed = np.zeros(num_envs, dtype=np.int64)
        self._autoreset = np.zeros(num_envs, dtype=np.bool_)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        for i in range(self.num_envs):
            if seed is not None:
                self._rngs[i] = seeding.np_random(seed + i)[0]
            self.instruments.reset(i, self._rngs[i])
        self._elapsed[:] = 0
        self._autoreset[:] = False
        return self.instruments.observations(), self._info(np.zeros(self.num_envs, dtype=np.bool_))

    def step(self, actions):
        resetting = self._autoreset.copy()
        for i in np.flatnonzero(resetting):
            self.instruments.reset(i, self._rngs[i])
        reward, terminated, failed = self.instruments.advance(np.asarray(actions).reshape(self.num_envs, 1), resetting)
        self._elapsed = np.where(resetting, 0, self._elapsed + 1)
        truncated = failed.copy()
        if self.max_episode_steps is not None:
            truncated |= self._elapsed >= self.max_episode_steps
        reward[resetting] = 0.0
        terminated[resetting] = truncated[resetting] = failed[resetting] = False
        self._autoreset = terminated | truncated
        return self.instruments.observations(), reward, terminated, truncated, self._info(failed)

    def _info(self, failed: np.ndarray) -> dict:
        info: dict[str, Any] = dict(self.instruments.true_values())
        info["step_failed"] = failed
        every = np.ones(self.num_envs, dtype=np.bool_)  # gymnasium's masks: every value is set
        for key in list(info):
            info[f"_{key}"] = every
        return info

    def render(self):
        if self.render_mode == "rgb_array":
            return tuple(draw_instrument(self.instruments, i) for i in range(self.num_envs))
        return None
