"""Local subprocesses as the workers of :class:`~.replay_vec_env.ReplayingVecEnv`: one env
(one libsumo simulation) per process, started by the ``forkserver`` (which imported torch, SB3
and the env once: :data:`FORKSERVER_PRELOAD`), talking over a pipe as SB3's ``SubprocVecEnv``
does. An exception in the env is sent back and raised in the learner as itself; a process that
is gone (killed, out of memory) reads as :class:`~.replay_vec_env.WorkerDied`.
"""

from __future__ import annotations

import multiprocessing
import pickle
import signal
from multiprocessing.connection import Connection
from typing import Any

from transrl_sumo.backends.env_server import EnvFactory, EnvServer
from transrl_sumo.backends.replay_vec_env import ReplayingVecEnv, WorkerDied

#: Imported once by the forkserver, so a new worker starts in ~0.1 s instead of importing
#: torch and SB3 again (measured on 2 cores: 6 s -> 0.6-1.1 s per 2-worker vec env).
FORKSERVER_PRELOAD = ("transrl_sumo.sumo.env", "transrl_sumo.backends.process_workers",
                      "stable_baselines3.common.vec_env.base_vec_env")
#: Seconds a closing worker is given before it is killed.
CLOSE_TIMEOUT_S = 30.0

_DEAD = (EOFError, BrokenPipeError, ConnectionResetError, OSError)


def _serve(connection: Connection, make_env: EnvFactory, index: int, first_round: int) -> None:
    """The worker process: answer requests until ``close`` or the learner's end."""
    # Ctrl-C reaches the whole process group: the learner decides when to stop (it writes a
    # checkpoint first), so the SUMO workers must outlive the SIGINT.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    server: EnvServer | None = None
    failure: BaseException | None = None
    try:
        server = EnvServer(make_env(index, first_round))
    except Exception as exc:  # noqa: BLE001 - raised in the learner by the first call
        failure = exc
    while True:
        try:
            method, args = connection.recv()
        except _DEAD:
            return
        if method == "close":
            if server is not None:
                server.call("close")
            connection.send(("ok", None))
            return
        try:
            if server is None:
                raise failure  # type: ignore[misc]
            reply: tuple[str, Any] = ("ok", server.call(method, args))
        except Exception as exc:  # noqa: BLE001 - the learner raises it
            reply = ("error", exc)
        _send(connection, reply)


def _send(connection: Connection, reply: tuple[str, Any]) -> None:
    try:
        connection.send(reply)
    except (pickle.PicklingError, TypeError, AttributeError) as exc:
        kind, value = reply
        text = f"{type(value).__name__}: {value}" if kind == "error" else repr(exc)
        connection.send(("error", RuntimeError(f"a SUMO worker's reply cannot be sent: {text}")))


class _ProcessPending:
    def __init__(self, connection: Connection) -> None:
        self.connection = connection

    def result(self) -> Any:
        try:
            kind, value = self.connection.recv()
        except _DEAD as exc:
            raise WorkerDied(type(exc).__name__) from None
        if kind == "error":
            raise value
        return value


class ProcessWorker:
    """One worker process (see :class:`~.replay_vec_env.Worker`)."""

    def __init__(self, make_env: EnvFactory, index: int, first_round: int) -> None:
        context = multiprocessing.get_context("forkserver")
        # only effective before the forkserver's first start (it serves the whole process)
        context.set_forkserver_preload(list(FORKSERVER_PRELOAD))
        self.connection, child = context.Pipe()
        self.process = context.Process(target=_serve, args=(child, make_env, index,
                                                            first_round), daemon=True)
        self.process.start()
        child.close()

    def submit(self, method: str, *args: Any) -> _ProcessPending:
        try:
            self.connection.send((method, args))
        except _DEAD as exc:
            raise WorkerDied(type(exc).__name__) from None
        return _ProcessPending(self.connection)

    def pid(self) -> int:
        return int(self.process.pid or -1)

    def stop(self) -> None:
        try:
            self.connection.send(("close", ()))
            if self.connection.poll(CLOSE_TIMEOUT_S):
                self.connection.recv()
        except _DEAD:
            pass
        self.process.join(CLOSE_TIMEOUT_S)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.connection.close()


class ProcessVecEnv(ReplayingVecEnv):
    """``n_envs`` worker processes on this machine."""

    def __init__(self, make_env: EnvFactory, n_envs: int, first_round: int = 0,
                 max_restarts: int = 3) -> None:
        super().__init__(lambda index, first: ProcessWorker(make_env, index, first), n_envs,
                         first_round, max_restarts)
