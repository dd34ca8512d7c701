"""Vectorised SUMO environments: one libsumo simulation per worker process.

Episode seeds follow a fixed schedule (:class:`SeedSchedule`): worker ``i`` of ``n`` runs its
``j``-th episode (counted over the whole run) with seed ``seed + j * n + i``. Rows of a
lockstep training run are therefore episode-ordered seeds ``seed, seed + 1, ...``, whatever
SB3 does to the workers' generators (``model.load`` re-seeds them) and however often the
workers are restarted: a new vector env is simply built with ``first_round`` = the rounds
already done.
"""

from __future__ import annotations

import functools
import multiprocessing
import signal
from pathlib import Path
from typing import Any

import gymnasium as gym
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from transrl_sumo.scenario.model import Scenario
from transrl_sumo.sumo.env import EnvConfig, RoutingEnv

#: Imported once by the forkserver, so a new worker starts in ~0.1 s instead of importing
#: torch and SB3 again (measured on 2 cores: 6 s -> 0.6-1.1 s per 2-worker vec env).
FORKSERVER_PRELOAD = ("transrl_sumo.sumo.env",
                      "stable_baselines3.common.vec_env.subproc_vec_env")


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


def _worker_env(scenario: Scenario | str, config: EnvConfig, seed: int, index: int,
                n_envs: int, first_round: int, subprocess: bool) -> gym.Env:
    """Build one worker's env (runs inside the worker process when ``subprocess``)."""
    if subprocess:
        # Ctrl-C reaches the whole process group: the parent decides when to stop (it writes a
        # checkpoint first), so the SUMO workers must outlive the SIGINT.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    return SeedSchedule(RoutingEnv(scenario, config), seed, index, n_envs, first_round)


def make_vec_env(scenario: Scenario | Path | str, n_envs: int, config: EnvConfig, seed: int,
                 first_round: int = 0) -> VecEnv:
    """``n_envs`` workers (subprocesses with ``forkserver`` when n_envs > 1, ignoring SIGINT).

    ``scenario``: a scenario as simulated (e.g. with a ``--sumo-mode`` override; it is pickled
    to the workers), or a scenario directory or bundled name (loaded in each worker).

    Worker ``i``'s episodes have seeds ``seed + j * n_envs + i`` for j = ``first_round``,
    ``first_round + 1``, ... (:class:`SeedSchedule`).
    """
    subprocess = n_envs > 1
    source = scenario if isinstance(scenario, Scenario) else str(scenario)
    factories = [functools.partial(_worker_env, source, config, seed, i, n_envs,
                                   first_round, subprocess) for i in range(n_envs)]
    if not subprocess:
        return DummyVecEnv(factories)
    # only effective before the forkserver's first start (it serves the whole process)
    multiprocessing.get_context("forkserver").set_forkserver_preload(list(FORKSERVER_PRELOAD))
    return SubprocVecEnv(factories, start_method="forkserver")
