"""`flex-instrument-sim bench --gym`: env-steps per second of the learning environments, one
instrument, gymnasium's SyncVectorEnv of 16 and the batched environment of 16 and 64, from one
run, under a random policy (autoreset included); and of the physics alone (one instrument's
compiled call per control period, no Python around it), which bounds what the batched
environment can gain on the threads it has."""

from __future__ import annotations

import time
from typing import Callable

import gymnasium
import numba
import numpy as np

from ..gym import MAX_EPISODE_STEPS, TASKS

REACH = next(iter(TASKS))
#: Env-steps per timed block (20 control periods of 64 instruments), the same in every case so that
#: each case's blocks last about as long; the rate is that of the fastest block (as `bench`'s step
#: time: this machine runs the same code at two speeds for seconds at a time), and the mean.
BLOCK_ENV_STEPS = 1280


def _single() -> tuple[Callable[[np.ndarray], None], int, Callable[[np.random.Generator], np.ndarray]]:
    env = gymnasium.make(REACH)
    env.reset(seed=0)

    def step(action: np.ndarray) -> None:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()

    return step, 1, lambda rng: rng.uniform(-1.0, 1.0, 1).astype(np.float32)


def _physics():
    """One instrument's control period as the single env's compiled call alone (its episodes
    restarted as the TimeLimit would)."""
    env = gymnasium.make(REACH)
    env.reset(seed=0)
    instruments = env.unwrapped.instruments
    skip, periods, rng = np.zeros(1, dtype=np.bool_), [0], np.random.default_rng(0)

    def step(command_share: np.ndarray) -> None:
        instruments.batch.advance(command_share * instruments.max_speed_m_s, skip)
        periods[0] += 1
        if periods[0] == MAX_EPISODE_STEPS:
            instruments.reset(0, rng)
            periods[0] = 0

    return step, 1, lambda rng: rng.uniform(-1.0, 1.0, 1)


def _vector(num_envs: int, mode: str):
    env = gymnasium.make_vec(REACH, num_envs=num_envs, vectorization_mode=mode)
    env.reset(seed=0)
    return env.step, num_envs, lambda rng: rng.uniform(-1.0, 1.0, (num_envs, 1)).astype(np.float32)


def env_steps_per_s(cases: dict, seconds: float) -> dict:
    """(fastest block's, mean) env-steps per second of each case (key: its maker) over `seconds` of
    wall time each, the cases' blocks taken in turn, so that a machine that changes speed or load
    as they run slows them alike."""
    prepared = {key: make() for key, make in cases.items()}
    rng = np.random.default_rng(0)
    for step, _, actions in prepared.values():
        for _ in range(3):  # warm: the kernels loaded
            step(actions(rng))
    blocks: dict = {key: [] for key in prepared}
    started = time.perf_counter()
    while time.perf_counter() - started < seconds * len(prepared):
        for key, (step, num_envs, actions) in prepared.items():
            drawn = [actions(rng) for _ in range(max(BLOCK_ENV_STEPS // num_envs, 1))]
            began = time.perf_counter()
            for action in drawn:
                step(action)
            blocks[key].append(time.perf_counter() - began)
    rates = {}
    for key, (_, num_envs, _) in prepared.items():
        per_block = max(BLOCK_ENV_STEPS // num_envs, 1) * num_envs
        rates[key] = (per_block / min(blocks[key]), per_block * len(blocks[key]) / sum(blocks[key]))
    return rates


def run(seconds: float) -> int:
    """Print one line per case, the two ratios the goals are stated in, and their bounds: the
    physics alone on every thread of numba's layer, over one env and over SyncVectorEnv of 16."""
    cases = {("single", 1): _single, ("sync_vector", 16): lambda: _vector(16, "sync"),
             ("batched", 16): lambda: _vector(16, "vector_entry_point"),
             ("batched", 64): lambda: _vector(64, "vector_entry_point"), ("physics_only", 1): _physics}
    print(f"gym timing {len(cases)} cases for {seconds:g} s each, their blocks in turn", flush=True)
    rates = {}
    for (name, num_envs), (fastest, mean) in env_steps_per_s(cases, seconds).items():
        rates[name, num_envs] = fastest
        print(f"gym env={name} num_envs={num_envs} env_steps_per_s={fastest:.0f} mean_env_steps_per_s={mean:.0f}",
              flush=True)
    threads = numba.get_num_threads()
    ceiling = threads * rates["physics_only", 1]
    print(f"gym batched16_over_sync16={rates['batched', 16] / rates['sync_vector', 16]:.2f} "
          f"batched64_over_single={rates['batched', 64] / rates['single', 1]:.2f}", flush=True)
    print(f"gym threads={threads} bound_batched16_over_sync16={ceiling / rates['sync_vector', 16]:.2f} "
          f"bound_batched64_over_single={ceiling / rates['single', 1]:.2f}", flush=True)
    return 0
