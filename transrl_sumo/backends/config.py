"""Where SUMO episodes run: ``local`` subprocesses (default) or a Ray cluster.

``Backend`` is a run's choice of engine, not part of any result's identity: the same seeds give
the same episodes on both (tests/test_ray_backend.py), so no run record, cache key or episode
log holds it. Ray is an optional extra (``pip install -e ".[ray]"``, :data:`RAY_PIN`); it is
imported only when the ``ray`` backend is used.

:func:`connect` starts Ray once per process: with ``address`` None a local instance sized to
this machine (every CPU core), else ``ray.init(address=...)`` (``auto``: the cluster this
machine joined with ``ray start``). A process that is already a Ray worker (a sweep task)
keeps its connection.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass
from typing import Any

from transrl_sumo.errors import TransRLError, UsageError
from transrl_sumo.settings import SettingError, setting, validate

BACKENDS = ("local", "ray")
#: Seconds to reach a cluster's address before giving up (Ray itself retries for minutes).
CONNECT_TIMEOUT_S = 5.0
#: The Ray version the ``ray`` extra installs (pyproject.toml).
RAY_PIN = "2.61.0"


def address_problem(value: object) -> str | None:
    """A settings ``check``: ``auto`` or ``HOST:PORT`` (or a ``ray://`` client address)."""
    if value is None or value == "auto":
        return None
    text = str(value)
    if text.startswith("ray://") or (":" in text and text.rsplit(":", 1)[1].isdigit()):
        return None
    return f"must be 'auto', HOST:PORT or ray://HOST:PORT, got {value!r}"


@dataclass(frozen=True)
class Backend:
    """The engine of a command's SUMO episodes.

    Attributes:
        kind: ``local`` (worker subprocesses on this machine) or ``ray`` (Ray actors and tasks).
        address: the Ray cluster (``auto`` or ``HOST:PORT``); None starts a local Ray instance
            with this machine's cores. Only with ``kind = "ray"``.
    """

    kind: str = setting("local", help="where SUMO episodes run: local subprocesses or Ray "
                        "actors", choices=BACKENDS)
    address: str | None = setting(None, help="Ray cluster address: auto (the cluster this "
                                  "machine joined with `ray start`) or HOST:PORT; default: a "
                                  "local Ray on this machine", check=address_problem,
                                  metavar="ADDRESS|auto")

    def __post_init__(self) -> None:
        validate(self)
        if self.address is not None and self.kind != "ray":
            raise SettingError(Backend, "address", "needs the ray backend (--backend ray), "
                               f"got {self.address!r} with {self.kind}")

    @property
    def uses_ray(self) -> bool:
        return self.kind == "ray"


LOCAL = Backend()


def ray_module() -> Any:
    """The ``ray`` package.

    Raises:
        UsageError: if Ray is not installed (one line with the install command).
    """
    try:
        import ray
    except ImportError:
        raise UsageError(f"--backend ray needs Ray {RAY_PIN}: pip install -e \".[ray]\"") \
            from None
    return ray


def connect(backend: Backend) -> Any:
    """The ``ray`` module, connected to the backend's cluster (started once per process).

    Raises:
        UsageError: Ray missing, or no cluster at ``address`` (one line).
    """
    ray = ray_module()
    if ray.is_initialized():
        return ray
    if backend.address not in (None, "auto"):
        _reachable(str(backend.address))
    options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                               "configure_logging": False}
    try:
        if backend.address is None:
            ray.init(**options)
        else:
            ray.init(address=backend.address, **options)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = backend.address or "a local instance"
        text = " ".join(str(exc).split())
        if "Could not find any running Ray instance" in text:
            text = "no Ray cluster runs on this machine: start one with `ray start --head`"
        raise UsageError(f"cannot connect to Ray at {where} ({text[:160]})") from None
    return ray


def _reachable(address: str) -> None:
    """Raise a one-line UsageError unless ``HOST:PORT`` accepts a connection in
    :data:`CONNECT_TIMEOUT_S` (``ray.init`` would wait minutes for an absent cluster)."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    try:
        with socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise UsageError(f"cannot connect to Ray at {address} ({reason}): start the cluster "
                         "there with `ray start --head` first") from None


def own_error(exc: BaseException) -> BaseException:
    """The package's one-line error inside a Ray task error (``exc.cause``), else ``exc``:
    raised as itself, a user error keeps its one line instead of Ray's remote traceback."""
    cause = getattr(exc, "cause", None)
    return cause if isinstance(cause, TransRLError) else exc
