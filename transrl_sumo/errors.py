"""Exception types that the CLI turns into one-line messages (exit code 2).

Every error caused by user input (a scenario file, a policy name, a CLI option) is a
:class:`TransRLError`; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

from pathlib import Path


class TransRLError(Exception):
    """Base class of user-facing errors: the message is one line, fit for stderr."""


class ScenarioError(TransRLError):
    """A scenario file is invalid. The message names the file and the problem."""

    def __init__(self, path: Path | str, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class UsageError(TransRLError):
    """An option, policy specification or network name is invalid."""


class SimulationError(TransRLError):
    """SUMO could not be started or used as requested (e.g. a second live simulation)."""
