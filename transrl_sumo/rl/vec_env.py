"""Vectorised SUMO environments: one libsumo simulation per worker process.

Episode seeds follow a fixed schedule (:class:`SeedSchedule`): worker ``i`` of ``n`` runs its
``j``-th episode (counted over the whole run) with seed ``seed + j * n + i``. Rows of a
lockstep training run are therefore episode-ordered seeds ``seed, seed + 1, ...``, whatever
SB3 does to the workers' generators (``model.load`` re-seeds them) and however often the
workers are restarted: a new vector env is simply built with ``first_round`` = the rounds
already done, and a replaced worker of a running one starts at its episode's round.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import gymnasium as gym
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from transrl_sumo.backends.config import LOCAL, Backend
from transrl_sumo.backends.process_workers import ProcessVecEnv
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.sumo.env import EnvConfig, RoutingEnv


class SeedSchedule(gym.Wrapper):
    """Gives worker ``index`` of ``n_envs`` the episode seeds ``seed + j * n_envs + index``.

    ``j`` counts the worker's resets, starting at ``first_round``. A seed passed to
    :meth:`reset` is ignored: the schedule owns the seeds (SB3 calls ``reset(seed=...)`` after
    re-seeding on ``load``). ``options`` are passed on.
    """

    def __init__(self, env: gym.Env, seed: int, index: int, n_envs: int,
                 first_round: int = 0) -> None:
        super().__init__(env)
        self.base_seed, self.index, self.n_envs = seed, index, n_envs
        self.round = first_round

    def next_seed(self) -> int:
        """Seed of the episode the next :meth:`reset` starts."""
        return self.base_seed + self.round * self.n_envs + self.index

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        episode_seed = self.next_seed()
        self.round += 1
        return self.env.reset(seed=episode_seed, options=options)


def _worker_env(scenario: Scenario | str, config: EnvConfig, seed: int, n_envs: int,
                index: int, first_round: int) -> gym.Env:
    """Worker ``index``'s env, its schedule starting at ``first_round`` (built in the worker:
    a subprocess or a Ray actor, :mod:`transrl_sumo.backends`)."""
    return SeedSchedule(RoutingEnv(scenario, config), seed, index, n_envs, first_round)


def make_vec_env(scenario: Scenario | Path | str, n_envs: int, config: EnvConfig, seed: int,
                 first_round: int = 0, backend: Backend = LOCAL,
                 max_restarts: int = 3) -> VecEnv:
    """``n_envs`` workers, one SUMO each: local subprocesses (``forkserver``, ignoring SIGINT;
    with one env, the env in this process) or Ray actors. A worker that dies is replaced and
    its episode replayed, at most ``max_restarts`` times
    (:class:`~transrl_sumo.backends.replay_vec_env.ReplayingVecEnv`).

    ``scenario``: a scenario as simulated (e.g. with a ``--sumo-mode`` override; it is pickled
    to the workers), or a scenario directory or bundled name (loaded in each worker).

    Worker ``i``'s episodes have seeds ``seed + j * n_envs + i`` for j = ``first_round``,
    ``first_round + 1``, ... (:class:`SeedSchedule`).
    """
    source = scenario if isinstance(scenario, Scenario) else str(scenario)
    make_env = functools.partial(_worker_env, source, config, seed, n_envs)
    if backend.uses_ray:
        from transrl_sumo.backends.ray_workers import RayVecEnv

        return RayVecEnv(backend, make_env, n_envs, first_round, max_restarts)
    if n_envs == 1:
        return DummyVecEnv([functools.partial(make_env, 0, first_round)])
    return ProcessVecEnv(make_env, n_envs, first_round, max_restarts)
