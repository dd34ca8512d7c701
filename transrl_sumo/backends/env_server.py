"""One environment inside a worker (a Ray actor), answering the calls of a vector env.

The protocol is SB3's ``SubprocVecEnv`` worker's, so a learner sees the same observations,
rewards, dones and infos whichever backend runs the envs: ``step`` resets the env when an
episode ends and returns the final observation as ``info["terminal_observation"]``, with
``info["TimeLimit.truncated"]`` set as SB3 does.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

#: A worker's env factory: (worker index, first round) -> env. The round counts the episodes
#: the worker has started over the whole run (a replaced worker resumes the schedule there).
EnvFactory = Callable[[int, int], gym.Env]


class EnvServer:
    """Holds ``env`` and executes :meth:`call` requests on it."""

    def __init__(self, env: gym.Env) -> None:
        self.env = env
        self.reset_info: dict[str, Any] = {}

    def call(self, method: str, args: tuple = ()) -> Any:
        """Run one request: ``spaces``, ``reset``, ``step``, ``env_method``, ``get_attr``,
        ``set_attr``, ``is_wrapped`` or ``close``."""
        return getattr(self, f"_{method}")(*args)

    def run(self, request: tuple[str, tuple]) -> Any:
        """:meth:`call` of a ``(method, args)`` request (a Ray actor's body,
        :class:`~transrl_sumo.backends.actor.Actor`)."""
        return self.call(*request)

    def _spaces(self) -> tuple[gym.Space, gym.Space]:
        return self.env.observation_space, self.env.action_space

    def _reset(self, options: dict | None = None) -> tuple[Any, dict]:
        observation, self.reset_info = self.env.reset(**({"options": options} if options else {}))
        return observation, self.reset_info

    def _step(self, action: np.ndarray) -> tuple[Any, float, bool, dict, dict]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        done = terminated or truncated
        info["TimeLimit.truncated"] = truncated and not terminated
        if done:
            info["terminal_observation"] = observation
            observation, self.reset_info = self.env.reset()
        return observation, reward, done, info, self.reset_info

    def _env_method(self, name: str, args: tuple, kwargs: dict) -> Any:
        return self.env.get_wrapper_attr(name)(*args, **kwargs)

    def _get_attr(self, name: str) -> Any:
        return self.env.get_wrapper_attr(name)

    def _set_attr(self, name: str, value: Any) -> None:
        setattr(self.env, name, value)

    def _is_wrapped(self, wrapper_class: type) -> bool:
        from stable_baselines3.common.env_util import is_wrapped

        return is_wrapped(self.env, wrapper_class)

    def _close(self) -> None:
        self.env.close()
