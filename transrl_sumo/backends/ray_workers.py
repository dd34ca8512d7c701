"""Ray actors as the workers of :class:`~.replay_vec_env.ReplayingVecEnv`: one env (one
libsumo simulation) per actor process.

An env actor declares :data:`ENV_ACTOR_CPUS` CPUs, so that a training run (its learner task
:data:`~transrl_sumo.reproduce.RUN_TASK_CPUS` plus two env actors) fits in one CPU of a
sweep's budget and two runs fit a 2-core machine. Ray restarts no actor itself
(``max_restarts=0``): the vector env replaces a dead one and replays its episode.
"""

from __future__ import annotations

import signal
from typing import Any

from transrl_sumo.backends.actor import Actor
from transrl_sumo.backends.config import Backend, connect, own_error
from transrl_sumo.backends.env_server import EnvFactory, EnvServer
from transrl_sumo.backends.replay_vec_env import ReplayingVecEnv, WorkerDied

#: CPUs an env actor declares (fractional: see the module docstring).
ENV_ACTOR_CPUS = 0.25


def env_server(make_env: EnvFactory, index: int, first_round: int) -> EnvServer:
    """An env actor's body: ``make_env(index, first_round)`` behind :class:`EnvServer`."""
    # Ctrl-C reaches the whole process group: the learner decides when to stop (it writes a
    # checkpoint first), so the SUMO workers must outlive the SIGINT.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return EnvServer(make_env(index, first_round))


class _RayPending:
    def __init__(self, ray: Any, reference: Any) -> None:
        self.ray, self.reference = ray, reference

    def result(self) -> Any:
        try:
            return self.ray.get(self.reference)
        except self.ray.exceptions.RayActorError as exc:
            raise WorkerDied(str(exc).splitlines()[0] if str(exc) else "actor died") from None
        except self.ray.exceptions.RayTaskError as exc:
            raise own_error(exc) from None


class RayWorker:
    """One env actor (see :class:`~.replay_vec_env.Worker`)."""

    def __init__(self, ray: Any, actor: Any) -> None:
        self.ray, self.actor = ray, actor

    def submit(self, method: str, *args: Any) -> _RayPending:
        return _RayPending(self.ray, self.actor.run.remote((method, args)))

    def pid(self) -> int:
        """The actor's process id (tests kill it)."""
        return _RayPending(self.ray, self.actor.pid.remote()).result()

    def stop(self) -> None:
        try:
            self.ray.get(self.actor.run.remote(("close", ())), timeout=30)
        except Exception:  # noqa: BLE001 - dead, stuck or never built: killed below anyway
            pass
        self.ray.kill(self.actor, no_restart=True)


class RayVecEnv(ReplayingVecEnv):
    """``n_envs`` env actors on the backend's cluster (``make_env`` is sent once)."""

    def __init__(self, backend: Backend, make_env: EnvFactory, n_envs: int,
                 first_round: int = 0, max_restarts: int = 3,
                 cpus_per_env: float = ENV_ACTOR_CPUS) -> None:
        ray = connect(backend)
        actor_class = ray.remote(max_restarts=0)(Actor)
        factory = ray.put(make_env)

        def start(index: int, first_round: int) -> RayWorker:
            actor = actor_class.options(num_cpus=cpus_per_env).remote(
                env_server, factory, index, first_round)
            return RayWorker(ray, actor)

        super().__init__(start, n_envs, first_round, max_restarts)
