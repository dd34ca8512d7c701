"""A synthetic truth for demand estimation: a known demand run in SUMO, counted by its loops.

:func:`sumo_counts` runs one SUMO episode of a scenario with given vehicles per OD and
interval, every OD on its UE-baseline ratios (the ratios the estimator holds), and returns the
counts of SUMO's E1 loops (mid-length of every lane, the env's detectors) on the chosen links
per demand interval. :func:`identifiable_ods` names the ODs whose demand the counts can tell
apart: those with an observed link that only their own paths use.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from transrl_sumo.estimation.counts import LinkCount
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.sumo import EnvConfig, RoutingEnv


def sumo_counts(scenario: Scenario, vehicles: np.ndarray, links: tuple[str, ...],
                seed: int = 0, env_config: EnvConfig | None = None) -> tuple[LinkCount, ...]:
    """E1 counts (vehicles) per link and demand interval [k T, (k + 1) T) of one SUMO episode
    with ``vehicles`` (n_ods, intervals; integers) departing, SUMO seed ``seed``.

    Raises:
        ValueError: if ``vehicles`` are not non-negative integers of the scenario's shape.
    """
    observed = replace(scenario, observed_links=tuple(links))
    env = RoutingEnv(observed, env_config or EnvConfig())
    timing = scenario.timing
    counts: list[LinkCount] = []
    try:
        env.reset(seed=seed, options={"counts": np.asarray(vehicles)})
        controlled = [i for i, od in enumerate(scenario.ods) if od.controlled]
        for k in range(timing.intervals):
            ratios = [np.asarray(scenario.ods[i].baseline_at(k), dtype=float)
                      for i in controlled]
            flows = env.step(env.action_map.to_action(ratios))[4]["detector_flows"]
            counts += [LinkCount(link, k * timing.interval, (k + 1) * timing.interval,
                                 float(round(flow * timing.interval / 3600.0)))
                       for link, flow in zip(links, flows, strict=True)]
    finally:
        env.close()
    return tuple(counts)


def identifiable_ods(scenario: Scenario, links: tuple[str, ...]) -> tuple[bool, ...]:
    """Per OD: some link of ``links`` is used by its paths and by no other OD's."""
    users: dict[str, set[int]] = {}
    for i, od in enumerate(scenario.ods):
        for path in od.paths:
            for link in path:
                users.setdefault(link, set()).add(i)
    return tuple(any(users.get(link) == {i} for link in links)
                 for i in range(len(scenario.ods)))
