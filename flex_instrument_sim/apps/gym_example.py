"""`flex-instrument-sim gym-example`: the worked example of the learning environments. A
proportional controller and a random policy on ReachTip-v0, each through the same episodes (the
batched environment, instrument i seeded seed + i): success rate and mean time to target."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import gymnasium
import numpy as np
from tqdm import tqdm

from ..gym import MAX_EPISODE_STEPS, TASKS, Obs

REACH = next(iter(TASKS))
#: The proportional controller's gain: speed command (m/s) per m of tip error.
DEFAULT_GAIN_1_S = 30.0


@dataclass(frozen=True)
class PolicyResult:
    """How a policy did: episodes, the share that reached the target (terminated), and the mean
    over those of the time to target (s): when the tip entered the tolerance for good (the
    episode's end less the hold time)."""

    policy: str
    episodes: int
    success_rate: float
    mean_time_to_target_s: float

    def line(self) -> str:
        return (f"policy={self.policy} episodes={self.episodes} success_rate={self.success_rate:.2f} "
                f"mean_time_to_target_s={self.mean_time_to_target_s:.3f}")


#: A policy: the actions (n, 1) of observations (n, N_OBS), given the drive's max_speed (m/s) and a
#: random generator.
Policy = Callable[[np.ndarray, float, np.random.Generator], np.ndarray]


def proportional(gain_1_s: float) -> Policy:
    """Speed command gain_1_s * (target travel - tip travel), as a share of max_speed, clipped."""
    return lambda obs, max_speed_m_s, rng: np.clip(gain_1_s * obs[:, Obs.ERROR:Obs.ERROR + 1] / max_speed_m_s,
                                                   -1.0, 1.0)


def random_policy(obs: np.ndarray, max_speed_m_s: float, rng: np.random.Generator) -> np.ndarray:
    """Uniform in [-1, 1]."""
    return rng.uniform(-1.0, 1.0, (len(obs), 1))


def run_policy(name: str, policy: Policy, episodes: int, seed: int) -> PolicyResult:
    """One episode of each of `episodes` instruments (seeds seed .. seed + episodes - 1) under policy."""
    env = gymnasium.make_vec(REACH, num_envs=episodes, vectorization_mode="vector_entry_point")
    obs, _ = env.reset(seed=seed)
    instruments = env.unwrapped.instruments
    max_speed, rng = instruments.max_speed_m_s, np.random.default_rng(seed)
    ended_s = np.full(episodes, math.nan)
    reached = np.zeros(episodes, dtype=bool)
    for _ in tqdm(range(MAX_EPISODE_STEPS), desc=name, unit="period", leave=False):
        running = np.isnan(ended_s)
        obs, _, terminated, truncated, info = env.step(policy(obs, max_speed, rng).astype(np.float32))
        ending = running & (terminated | truncated)
        ended_s[ending] = info["time_s"][ending]
        reached |= ending & terminated
        if not np.isnan(ended_s).any():
            break
    env.close()
    hold_s = instruments.settings.reach_hold_s
    times = ended_s[reached] - hold_s
    return PolicyResult(name, episodes, float(reached.mean()), float(times.mean()) if reached.any() else math.nan)


def run(episodes: int = 100, seed: int = 0, gain_1_s: float = DEFAULT_GAIN_1_S) -> list[PolicyResult]:
    """The proportional controller, then the random policy, on the same episodes; prints a line each."""
    results = []
    for name, policy in ((f"proportional gain_1_s={gain_1_s:g}", proportional(gain_1_s)),
                         ("random", random_policy)):
        results.append(run_policy(name, policy, episodes, seed))
        print(results[-1].line(), flush=True)
    return results
