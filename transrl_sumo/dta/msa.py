"""Method of successive averages for dynamic user equilibrium and system optimum.

One solver over the :class:`~transrl_sumo.dta.loading.NetworkLoader` interface:

    x^0      = all-or-nothing on free-flow path times
    repeat:  load x^k -> path costs c^k per OD, departure interval and path
             (travel time for ``due``, approximate marginal cost for ``so``)
             gap^k = sum d x (c - c_min) / sum d c_min       (relative gap, d = vehicles)
             y^k   = all-or-nothing on c^k (ties: lowest path index)
             x^{k+1} = x^k + (y^k - x^k) / (k + 2)          (MSA step)

By default (``SolverConfig.assign = "controlled"``) only controlled ODs are assigned;
uncontrolled ODs keep their baseline ratios of each interval (:meth:`ODPair.baseline_at`: the
stored UE baseline, else the static ``baseline``). With ``assign = "baseline"`` (the UE
baseline's solve) every OD that follows the UE baseline is assigned too: the controlled ODs and
the uncontrolled ones without an explicit ``baseline`` in scenario.toml (those stay at it). The
relative gap sums over the assigned ODs. The solver is deterministic. It stops at the gap
tolerance, the iteration limit or the time limit, and returns the best iterate seen: lowest
TTT for ``so`` (the objective), lowest gap for ``due``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from transrl_sumo.dta.costs import CongestionTolerance, path_costs
from transrl_sumo.dta.loading import Loading, NetworkLoader
from transrl_sumo.scenario.model import Scenario


@dataclass(frozen=True)
class SolverConfig:
    """MSA settings.

    Attributes:
        method: ``"so"`` (system optimum, marginal costs) or ``"due"`` (user equilibrium).
        max_iterations: loadings at most.
        gap_tolerance: stop once the relative gap is at or below this.
        time_limit: wall seconds at most (None: no limit).
        tolerance: when a link counts as congested for marginal costs.
        assign: ``"controlled"`` (the controlled ODs) or ``"baseline"`` (every OD following
            the UE baseline, :func:`assigned_ods`).
    """

    method: Literal["so", "due"] = "so"
    max_iterations: int = 100
    gap_tolerance: float = 1e-4
    time_limit: float | None = None
    tolerance: CongestionTolerance = field(default_factory=CongestionTolerance)
    assign: Literal["controlled", "baseline"] = "controlled"

    def __post_init__(self) -> None:
        if self.method not in ("so", "due"):
            raise ValueError(f"method must be 'so' or 'due', got {self.method!r}")
        if self.assign not in ("controlled", "baseline"):
            raise ValueError(f"assign must be 'controlled' or 'baseline', got {self.assign!r}")
        if self.max_iterations < 1:
            raise ValueError("max_iterations must be at least 1")


@dataclass(frozen=True)
class Iteration:
    """One iteration of a solve: relative gap, TTT (veh·s) and wall seconds since the start;
    ``spread`` (s) only from the gradient solver (:mod:`transrl_sumo.dta.gradient_so`)."""

    iteration: int
    gap: float
    ttt: float
    seconds: float
    spread: float | None = None


class BestIterate:
    """TTT and relative gap of the returned iterate (for results holding a history)."""

    history: tuple[Iteration, ...]
    best_iteration: int

    @property
    def ttt(self) -> float:
        return self.history[self.best_iteration].ttt

    @property
    def gap(self) -> float:
        return self.history[self.best_iteration].gap


@dataclass(frozen=True)
class Solution(BestIterate):
    """Result of a solve.

    Attributes:
        ratios: per OD (scenario order), (intervals, n_paths) path ratios of the best iterate.
        loading: the loading of those ratios.
        history: gap and TTT of every iteration.
        best_iteration: index of the returned iterate in ``history``.
        seconds: total wall time.
        converged: whether the gap tolerance was reached.
    """

    method: str
    ratios: list[np.ndarray]
    loading: Loading
    history: tuple[Iteration, ...]
    best_iteration: int
    seconds: float
    converged: bool


def assigned_ods(scenario: Scenario, assign: str = "controlled") -> tuple[bool, ...]:
    """Per OD whether the solver assigns it: ``"controlled"``: the controlled ODs;
    ``"baseline"``: also every uncontrolled OD without an explicit ``baseline``."""
    if assign == "controlled":
        return tuple(od.controlled for od in scenario.ods)
    return tuple(od.controlled or not od.baseline_explicit for od in scenario.ods)


def baseline_ratios(scenario: Scenario, od_index: int) -> np.ndarray:
    """(intervals, paths) ratios of an OD that is not assigned (:meth:`ODPair.baseline_at`)."""
    od = scenario.ods[od_index]
    return np.array([od.baseline_at(k) for k in range(scenario.timing.intervals)], dtype=float)


def free_flow_all_or_nothing(scenario: Scenario,
                             assigned: tuple[bool, ...] | None = None) -> list[np.ndarray]:
    """Initial ratios: assigned ODs (default: the controlled ones) on their free-flow fastest
    path, the others on their baseline of each interval."""
    assigned = assigned_ods(scenario) if assigned is None else assigned
    intervals = scenario.timing.intervals
    ratios = []
    for i, od in enumerate(scenario.ods):
        if assigned[i]:
            times = [scenario.network.path_free_flow_time(p) for p in od.paths]
            r = np.zeros(od.n_paths)
            r[int(np.argmin(times))] = 1.0
            ratios.append(np.tile(r, (intervals, 1)))
        else:
            ratios.append(baseline_ratios(scenario, i))
    return ratios


def relative_gap(scenario: Scenario, vehicles: np.ndarray, ratios: list[np.ndarray],
                 costs: list[np.ndarray], assigned: tuple[bool, ...] | None = None) -> float:
    """sum d x (c - c_min) / sum d c_min over the assigned ODs (default: the controlled
    ones) and intervals."""
    assigned = assigned_ods(scenario) if assigned is None else assigned
    excess = total = 0.0
    for i in range(len(scenario.ods)):
        if not assigned[i]:
            continue
        cmin = costs[i].min(axis=1)
        excess += float((vehicles[i][:, None] * ratios[i] * (costs[i] - cmin[:, None])).sum())
        total += float((vehicles[i] * cmin).sum())
    return excess / total if total > 0 else 0.0


def all_or_nothing(scenario: Scenario, costs: list[np.ndarray], ratios: list[np.ndarray],
                   assigned: tuple[bool, ...] | None = None) -> list[np.ndarray]:
    """Everybody of an assigned OD (default: a controlled one) and interval on its cheapest
    path (ties: lowest index); the others keep ``ratios``."""
    assigned = assigned_ods(scenario) if assigned is None else assigned
    target = []
    for i in range(len(scenario.ods)):
        if not assigned[i]:
            target.append(ratios[i])
            continue
        y = np.zeros_like(costs[i])
        y[np.arange(len(y)), np.argmin(costs[i], axis=1)] = 1.0
        target.append(y)
    return target


def solve(loader: NetworkLoader, vehicles: np.ndarray, config: SolverConfig | None = None,
          on_iteration: Callable[[Iteration], None] | None = None) -> Solution:
    """Solve DUE or SO by MSA on ``loader`` for ``vehicles`` (n_ods, intervals)."""
    config = config or SolverConfig()
    scenario = loader.scenario
    timing = scenario.timing
    vehicles = np.asarray(vehicles, dtype=float)
    kind = "marginal_cost" if config.method == "so" else "travel_time"
    n_paths = [od.n_paths for od in scenario.ods]
    started = time.perf_counter()
    assigned = assigned_ods(scenario, config.assign)
    x = free_flow_all_or_nothing(scenario, assigned)
    history: list[Iteration] = []
    best: tuple[float, int, list[np.ndarray], Loading] | None = None
    converged = False
    for k in range(config.max_iterations):
        loading = loader.load(vehicles, x)
        costs = path_costs(loading, timing.interval, timing.intervals, n_paths, kind,
                           config.tolerance,
                           ods=[i for i, flag in enumerate(assigned) if flag])
        gap = relative_gap(scenario, vehicles, x, costs, assigned)
        record = Iteration(iteration=k, gap=gap, ttt=loading.ttt,
                           seconds=time.perf_counter() - started)
        history.append(record)
        if on_iteration is not None:
            on_iteration(record)
        objective = loading.ttt if config.method == "so" else gap
        if best is None or objective < best[0]:
            best = (objective, k, [r.copy() for r in x], loading)
        if gap <= config.gap_tolerance:
            converged = True
            break
        if config.time_limit is not None and record.seconds >= config.time_limit:
            break
        y = all_or_nothing(scenario, costs, x, assigned)
        x = [xi + (yi - xi) / (k + 2) for xi, yi in zip(x, y, strict=True)]
    assert best is not None
    return Solution(method=config.method, ratios=best[2], loading=best[3],
                    history=tuple(history), best_iteration=best[1],
                    seconds=time.perf_counter() - started, converged=converged)
