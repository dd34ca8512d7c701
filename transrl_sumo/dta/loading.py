"""The network-loader interface the DTA solvers are written against.

A loader takes vehicles per OD and demand interval and path ratios per OD and interval, runs
some traffic model (the CTM, or SUMO) and returns cumulative counts per link on a time grid.
Everything the solvers need (link and path travel times, path marginal costs) is derived from
those counts in :mod:`transrl_sumo.dta.costs`, so the same solver code runs on any physics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from transrl_sumo.scenario.model import Scenario


@dataclass(frozen=True)
class Loading:
    """Cumulative link counts of one network loading.

    "Links" are the road links used by the path set followed by one origin queue per origin
    (entered = scheduled departure, exited = insertion into the network).

    Attributes:
        times: (T+1,) time grid, s, uniformly spaced from 0.
        entered, exited: (T+1, n_links) cumulative vehicles that entered / left each link.
        free_flow_time: (n_links,) s (0 for origin queues).
        path_links: per path (in ``path_od`` order), the link indices it traverses, queue first.
        path_od, path_index: (P,) OD index in ``scenario.ods`` and path index within the OD.
        ttt: total travel time, veh·s (origin queues included, cut-off counted).
        arrivals_per_interval: (intervals,) vehicles arrived per demand interval, the last one
            including the clearance period.
    """

    times: np.ndarray
    entered: np.ndarray
    exited: np.ndarray
    free_flow_time: np.ndarray
    path_links: tuple[np.ndarray, ...]
    path_od: np.ndarray
    path_index: np.ndarray
    ttt: float
    arrivals_per_interval: np.ndarray

    @property
    def step(self) -> float:
        """Grid spacing, s."""
        return float(self.times[1] - self.times[0]) if len(self.times) > 1 else 1.0


class NetworkLoader(Protocol):
    """Anything that can load a demand with given path ratios."""

    scenario: Scenario
    #: Short name used in caches and reports ("ctm", "sumo").
    name: str

    def load(self, vehicles: np.ndarray, ratios: list[np.ndarray]) -> Loading:
        """Load ``vehicles`` (n_ods, intervals) split by ``ratios`` (per OD: intervals x paths)."""


def arrivals_per_interval(times: np.ndarray, cumulative_arrivals: np.ndarray,
                          interval: float, intervals: int) -> np.ndarray:
    """Arrivals per demand interval from a cumulative arrival curve; the last interval takes
    everything after its start (the clearance period)."""
    bounds = np.arange(1, intervals) * interval
    at_bounds = np.interp(bounds, times, cumulative_arrivals)
    cuts = np.concatenate(([0.0], at_bounds, [cumulative_arrivals[-1]]))
    return np.diff(cuts)
