"""The body of every Ray actor of this package: an object built once, then asked to ``run``.

``factory(*args)`` runs in the actor's constructor; if it raises, the exception is kept and
raised by every ``run`` call, as itself (an exception escaping a Ray actor's constructor would
read as a dead actor, which the callers replace and retry).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any


class Actor:
    """``factory(*args)`` built once; ``run(request)`` is its ``run(request)``."""

    def __init__(self, factory: Callable[..., Any], *args: Any) -> None:
        # (arguments one by one: Ray resolves an object reference only at the top level)
        self.body: Any = None
        self.failure: BaseException | None = None
        try:
            self.body = factory(*args)
        except Exception as exc:  # noqa: BLE001 - raised by run, as itself
            self.failure = exc

    def run(self, request: Any) -> Any:
        if self.failure is not None:
            raise self.failure
        return self.body.run(request)

    def pid(self) -> int:
        """The actor's process id (tests kill it)."""
        return os.getpid()
