"""Vectorised SUMO environments: one libsumo simulation per worker process."""

from __future__ import annotations

import functools
from pathlib import Path

from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from transrl_sumo.sumo.env import EnvConfig, RoutingEnv


def make_vec_env(scenario_dir: Path | str, n_envs: int, config: EnvConfig,
                 seed: int) -> VecEnv:
    """``n_envs`` workers (subprocesses with ``forkserver`` when n_envs > 1); worker i's first
    episode has seed ``seed + i``, later episodes draw seeds from the worker's generator."""
    factory = functools.partial(RoutingEnv, str(scenario_dir), config)
    if n_envs > 1:
        vec: VecEnv = SubprocVecEnv([factory] * n_envs, start_method="forkserver")
    else:
        vec = DummyVecEnv([factory])
    vec.seed(seed)
    return vec
