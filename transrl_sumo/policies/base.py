"""The policy interface shared by every routing policy, learned or not.

A policy chooses, at the start of each control interval, the path ratios of every controlled
OD (in :attr:`Scenario.controlled_ods` order). It sees the environment's observation and,
at ``reset``, the episode's info (which holds the realised demand: oracle policies such as DSO
may use it, deployable ones must not).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from transrl_sumo.scenario.model import Scenario


class RoutingPolicy(Protocol):
    """Chooses path ratios per controlled OD and interval."""

    #: Name used in tables and plots.
    name: str

    def reset(self, scenario: Scenario, info: dict[str, Any]) -> None:
        """Called at the start of each episode with the env's reset info."""

    def ratios(self, interval: int, observation: np.ndarray) -> list[np.ndarray]:
        """Path ratios (each summing to 1) per controlled OD for ``interval``."""
