"""An SB3 ``VecEnv`` whose dead workers are replaced without losing or repeating an episode.

Each worker holds one env (one SUMO) behind :class:`Worker` handles (Ray actors:
:mod:`.ray_workers`). The vector env records, per worker, the round of the current episode,
its reset options and the actions sent since that reset. When a worker dies (killed, its node
lost), a new one is started at the same round of the seed schedule, reset and sent the
recorded actions again; SUMO is deterministic given the episode seed and the actions, so it
reaches the same state, and the call that failed is made again. The learner never sees the
failure: observations, rewards and infos are those of an uninterrupted run, and only the
interrupted episode's simulation is done twice (its ``wall_seconds`` is the replay's).

``set_attr`` values are not replayed into a replaced worker (nothing in this package sets
attributes on workers).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from transrl_sumo.errors import SimulationError

log = logging.getLogger(__name__)


class WorkerDied(Exception):
    """A worker's process is gone (raised by :meth:`Pending.result`)."""


class Pending(Protocol):
    def result(self) -> Any:
        """The call's return value; raises :class:`WorkerDied` if the worker died."""


class Worker(Protocol):
    def submit(self, method: str, *args: Any) -> Pending:
        """Start ``EnvServer.call(method, args)`` in the worker."""

    def stop(self) -> None:
        """Close the env if the worker still lives, then end the worker."""

    def pid(self) -> int:
        """The worker's process id."""


#: (worker index, first round) -> a started worker whose env begins the seed schedule there.
WorkerStarter = Callable[[int, int], Worker]


@dataclass
class _Episode:
    """What a replacement worker needs to reach a worker's current state."""

    round: int  # of the seed schedule: the episode's seed
    options: dict | None
    actions: list[np.ndarray] = field(default_factory=list)


def _stack(observations: Sequence[Any], space: gym.Space) -> VecEnvObs:
    if isinstance(space, gym.spaces.Dict):
        return {key: np.stack([o[key] for o in observations]) for key in space.spaces}
    return np.stack(observations)


class ReplayingVecEnv(VecEnv):
    """``n_envs`` workers from ``start``; worker ``i``'s first episode is round
    ``first_round``. At most ``max_restarts`` workers are replaced over the env's life; one
    more death raises :class:`~transrl_sumo.errors.SimulationError`."""

    def __init__(self, start: WorkerStarter, n_envs: int, first_round: int = 0,
                 max_restarts: int = 3) -> None:
        self._start, self.max_restarts, self.restarts = start, max_restarts, 0
        self._next_round = [first_round] * n_envs
        self._episodes: list[_Episode | None] = [None] * n_envs
        self._workers: list[Worker] = []
        try:
            for i in range(n_envs):
                self._workers.append(start(i, first_round))
            spaces = self._call(0, "spaces")
        except BaseException:
            self._stop_workers()
            raise
        self._actions: np.ndarray | None = None
        self._pending: list[Pending] = []
        self.closed = False
        super().__init__(n_envs, *spaces)

    # -- recovery ----------------------------------------------------------------------------

    def _replace(self, index: int) -> None:
        """Replace worker ``index`` by one in the state of its recorded episode."""
        episode = self._episodes[index]
        while True:
            self.restarts += 1
            if self.restarts > self.max_restarts:
                raise SimulationError(f"SUMO workers died {self.restarts} times; the run "
                                      "stops (continue from the last checkpoint with --resume)")
            log.warning("SUMO worker %d died: replaced, its episode replayed (%d actions; "
                        "restart %d of at most %d)", index,
                        0 if episode is None else len(episode.actions), self.restarts,
                        self.max_restarts)
            self._workers[index].stop()
            first = episode.round if episode is not None else self._next_round[index]
            worker = self._start(index, first)
            self._workers[index] = worker
            try:
                if episode is not None:
                    worker.submit("reset", episode.options).result()
                    for action in episode.actions:
                        worker.submit("step", action).result()
                return
            except WorkerDied:
                continue

    def _call(self, index: int, method: str, *args: Any) -> Any:
        """``method`` on worker ``index``, replacing it as often as it dies."""
        while True:
            try:
                return self._workers[index].submit(method, *args).result()
            except WorkerDied:
                self._replace(index)

    def _result(self, index: int, pending: Pending, method: str, *args: Any) -> Any:
        try:
            return pending.result()
        except WorkerDied:
            self._replace(index)
            return self._call(index, method, *args)

    # -- VecEnv ------------------------------------------------------------------------------

    def reset(self) -> VecEnvObs:
        calls = []
        for i, worker in enumerate(self._workers):
            options = self._options[i] or None
            self._episodes[i] = None  # a reset replays nothing before it
            calls.append((options, self._submit(i, worker, "reset", options)))
        observations, infos = [], []
        for i, (options, pending) in enumerate(calls):
            observation, info = self._result(i, pending, "reset", options)
            self._begin_episode(i, options)
            observations.append(observation)
            infos.append(info)
        self.reset_infos = infos
        self._reset_seeds()
        self._reset_options()
        return _stack(observations, self.observation_space)

    def _submit(self, index: int, worker: Worker, method: str, *args: Any) -> Pending:
        """Start a call; a worker found dead at submission is replaced first."""
        try:
            return worker.submit(method, *args)
        except WorkerDied:
            self._replace(index)
            return self._workers[index].submit(method, *args)

    def _begin_episode(self, index: int, options: dict | None) -> None:
        self._episodes[index] = _Episode(self._next_round[index], options)
        self._next_round[index] += 1

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)
        self._pending = [self._submit(i, w, "step", self._actions[i])
                         for i, w in enumerate(self._workers)]

    def step_wait(self) -> VecEnvStepReturn:
        assert self._actions is not None
        results = []
        for i, pending in enumerate(self._pending):
            action = np.array(self._actions[i], copy=True)
            observation, reward, done, info, reset_info = self._result(i, pending, "step",
                                                                       action)
            episode = self._episodes[i]
            if episode is not None:
                episode.actions.append(action)
            if done:  # the worker reset itself: a new episode of the schedule
                self._begin_episode(i, None)
            results.append((observation, reward, done, info, reset_info))
        self._pending, self._actions = [], None
        observations, rewards, dones, infos, reset_infos = zip(*results, strict=True)
        self.reset_infos = list(reset_infos)
        return (_stack(observations, self.observation_space), np.stack(rewards),
                np.stack(dones), list(infos))

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._stop_workers()

    def _stop_workers(self) -> None:
        for worker in self._workers:
            worker.stop()

    def worker_pids(self) -> list[int]:
        """Process ids of the workers (tests kill them)."""
        return [worker.pid() for worker in self._workers]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [self._call(i, "get_attr", attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for i in self._get_indices(indices):
            self._call(i, "set_attr", attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        return [self._call(i, "env_method", method_name, method_args, method_kwargs)
                for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        return [self._call(i, "is_wrapped", wrapper_class) for i in self._get_indices(indices)]
