"""The CTM as a :class:`~transrl_sumo.dta.loading.NetworkLoader`."""

from __future__ import annotations

import numpy as np

from transrl_sumo.ctm import CTMConfig, build_ctm, load
from transrl_sumo.dta.loading import Loading, arrivals_per_interval
from transrl_sumo.scenario.model import Scenario


class CTMLoader:
    """Loads demand on the path-based CTM of a scenario (optionally mismatched)."""

    name = "ctm"

    def __init__(self, scenario: Scenario, config: CTMConfig | None = None) -> None:
        self.scenario = scenario
        self.network = build_ctm(scenario, config)

    def load(self, vehicles: np.ndarray, ratios: list[np.ndarray]) -> Loading:
        result = load(self.network, vehicles, ratios)
        timing = self.scenario.timing
        return Loading(
            times=result.times, entered=result.entered, exited=result.exited,
            free_flow_time=self.network.link_free_flow_time,
            path_links=self.network.path_links, path_od=self.network.path_od,
            path_index=self.network.path_index, ttt=result.ttt,
            arrivals_per_interval=arrivals_per_interval(
                result.times, result.arrived.sum(axis=1), timing.interval, timing.intervals))
