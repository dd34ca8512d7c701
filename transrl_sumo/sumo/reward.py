"""The paper's arrival reward and its per-interval running baseline.

``r_t = (F_t - Fbar_t) / N``: F_t vehicles arrived during control interval t (the last
interval includes the clearance period), Fbar_t the mean of F_t over all *previous* episodes
(0 before the first), N the scenario's ``reward.scale``. The baseline is frozen during an
episode and updated when it ends; it is part of a trained model's state (:meth:`state_dict`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class RewardBaseline:
    """Running mean of arrivals per interval over past episodes."""

    intervals: int
    episodes: int = 0
    means: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.means is None:
            self.means = np.zeros(self.intervals, dtype=float)

    def update(self, arrivals: np.ndarray) -> None:
        """Fold one finished episode's arrivals per interval into the mean."""
        self.episodes += 1
        self.means = self.means + (np.asarray(arrivals, dtype=float) - self.means) / self.episodes

    def state_dict(self) -> dict:
        return {"intervals": self.intervals, "episodes": self.episodes,
                "means": self.means.tolist()}

    def load_state_dict(self, state: dict) -> None:
        if int(state["intervals"]) != self.intervals:
            raise ValueError(f"reward baseline has {state['intervals']} intervals, "
                             f"the scenario {self.intervals}")
        self.episodes = int(state["episodes"])
        self.means = np.asarray(state["means"], dtype=float)
