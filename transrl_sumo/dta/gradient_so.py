"""System optimum on the CTM by projected gradient with the exact path marginal costs.

The objective is the CTM loading's TTT (veh·s) as a function of the path ratios of the
assigned ODs per departure interval; :func:`~transrl_sumo.ctm.gradient.ttt_gradient` gives its
exact derivative, so the marginal cost of a path in an interval is the TTT added by one more
vehicle on it (s per vehicle, spillback and origin queues included) rather than the
approximate marginal cost of Qian, Shen & Zhang (2012) that MSA uses
(:mod:`transrl_sumo.dta.msa`).

    x^0    = the given start (default: all-or-nothing on free-flow path times, as MSA)
    repeat: c = exact marginal cost of every path, OD and interval (s/veh) at x^k
            u = c scaled per (OD, interval) to a unit spread (max - min = 1)
            y(s) = projection of x^k - s u on each (OD, interval) simplex
            s: twice the last accepted step, halved until
               TTT(y(s)) <= TTT(x^k) + sigma * sum d c (y(s) - x^k)         (Armijo)
            x^{k+1} = y(s); if no s passes (a kink): x^{k+1} = x^k + (a^k - x^k) / (j + 2),
            a^k the all-or-nothing of the exact costs, j the number of such steps so far

Scaling each (OD, interval)'s costs to a unit spread lets every one of them move at the same
rate in ratio units, whatever its demand and its cost differences (a positive diagonal scaling
of the gradient ``d c`` in ratio space, so still a descent direction; the Armijo test uses the
true directional derivative ``sum d c (y - x)``). The loading is piecewise smooth and an
optimum often lies on a kink (a bottleneck fed exactly at capacity: one more vehicle starts a
queue, one fewer leaves capacity unused); there the gradient of the piece holding the point
(:mod:`transrl_sumo.ctm.gradient`) need not be a descent direction and the line search fails,
so the solver takes one MSA step of the exact costs, whose diminishing size crosses the kink,
and goes on. The best iterate (lowest TTT) is returned. Deterministic: the same inputs give
the same iterates.

Optimality is measured with the exact marginal costs, per iteration:

* the relative gap ``sum d x (c - c_min) / sum d c_min`` (as MSA's, exact costs), and
* the spread: over every assigned (OD, interval) with demand, the largest difference between
  the marginal cost of a used path (ratio >= :data:`USED_RATIO`) and the cheapest path, s.

Both are 0 at a smooth optimum; at a kink (a min operator switching branch at the optimum)
the one-sided derivatives differ and the spread stays positive there.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from transrl_sumo.ctm import CTMNetwork, load
from transrl_sumo.ctm.gradient import ttt_gradient
from transrl_sumo.dta.msa import (
    Iteration,
    all_or_nothing,
    assigned_ods,
    free_flow_all_or_nothing,
    relative_gap,
)

#: A path counts as used in the spread when its ratio is at least this.
USED_RATIO = 1e-3
#: First trial step of a line search after a kink step (and of the first), ratio units: a
#: (OD, interval) moves by at most this much (directions have a unit spread).
INITIAL_STEP = 0.25


@dataclass(frozen=True)
class GradientConfig:
    """Projected-gradient settings.

    Attributes:
        max_iterations: gradient evaluations at most (each: one forward and one reverse pass,
            plus the line search's forward loadings).
        gap_tolerance: stop once the exact relative gap is at or below this.
        time_limit: wall seconds at most (None: no limit).
        assign: ``"controlled"`` or ``"baseline"`` (:func:`~transrl_sumo.dta.msa.assigned_ods`).
        armijo: sufficient-decrease fraction sigma of the line search.
        max_halvings: step halvings per line search before the solve stops.
    """

    max_iterations: int = 100
    gap_tolerance: float = 1e-4
    time_limit: float | None = None
    assign: str = "controlled"
    armijo: float = 1e-4
    max_halvings: int = 20

    def __post_init__(self) -> None:
        if self.max_iterations < 1:
            raise ValueError("max_iterations must be at least 1")
        if not 0 < self.armijo < 1:
            raise ValueError(f"armijo must be in (0, 1), got {self.armijo}")
        if self.max_halvings < 1:
            raise ValueError("max_halvings must be at least 1")


def project_rows_to_simplex(values: np.ndarray) -> np.ndarray:
    """Euclidean projection of every row of ``values`` onto the probability simplex
    (non-negative, summing to 1), by the sort-based algorithm."""
    values = np.asarray(values, dtype=float)
    n = values.shape[1]
    ordered = -np.sort(-values, axis=1)
    cumulative = np.cumsum(ordered, axis=1) - 1.0
    index = np.arange(1, n + 1)
    positive = ordered - cumulative / index > 1e-12  # a share below 1e-12 is none
    rho = n - 1 - np.argmax(positive[:, ::-1], axis=1)  # last index where positive
    rows = np.arange(len(values))
    theta = cumulative[rows, rho] / (rho + 1)
    support = values >= ordered[rows, rho][:, None]  # the rho + 1 largest (exact zeros outside)
    return np.where(support, np.maximum(values - theta[:, None], 0.0), 0.0)


def marginal_costs(gradient_ratios: list[np.ndarray], vehicles: np.ndarray) -> list[np.ndarray]:
    """Per OD, (intervals, n_paths) exact marginal cost, s per vehicle: dTTT/d(ratio)
    divided by the interval's vehicles (0 where there are none)."""
    out = []
    for od, g in enumerate(gradient_ratios):
        d = vehicles[od][:, None]
        out.append(np.divide(g, d, out=np.zeros_like(g), where=d > 0))
    return out


def cost_spread(ratios: list[np.ndarray], costs: list[np.ndarray], vehicles: np.ndarray,
                assigned: tuple[bool, ...]) -> float:
    """Largest ``c(used path) - c_min`` over the assigned (OD, interval)s with demand, s."""
    spread = 0.0
    for od, flag in enumerate(assigned):
        if not flag:
            continue
        rows = vehicles[od] > 0
        if not rows.any():
            continue
        c, x = costs[od][rows], ratios[od][rows]
        used = np.where(x >= USED_RATIO, c, -np.inf).max(axis=1)
        spread = max(spread, float((used - c.min(axis=1)).max()))
    return spread


@dataclass(frozen=True)
class _Point:
    """Ratios with their TTT (veh·s) and exact marginal costs (s/veh)."""

    ratios: list[np.ndarray]
    ttt: float
    costs: list[np.ndarray]


def solve_gradient(network: CTMNetwork, vehicles: np.ndarray,
                   config: GradientConfig | None = None,
                   start: list[np.ndarray] | None = None,
                   on_iteration: Callable[[Iteration], None] | None = None,
                   ) -> tuple[list[np.ndarray], tuple[Iteration, ...], int, bool]:
    """System optimum on ``network`` for ``vehicles`` (n_ods, intervals) by projected gradient
    (the module docstring gives the steps).

    Args:
        start: per OD, (intervals, n_paths) ratios to start from (default: all-or-nothing on
            free-flow times for the assigned ODs, the baseline for the others).

    Returns:
        (ratios of the best iterate, history, index of the best iterate, converged). The
        history's ``gap`` is the exact relative gap and ``spread`` the marginal-cost spread.
    """
    config = config or GradientConfig()
    scenario = network.scenario
    vehicles = np.asarray(vehicles, dtype=float)
    assigned = assigned_ods(scenario, config.assign)
    started = time.perf_counter()
    x = [np.array(r, dtype=float) for r in
         (start if start is not None else free_flow_all_or_nothing(scenario, assigned))]

    # the other ODs' marginal costs are never read: their unused paths stay out of the passes
    wanted = np.asarray(assigned)[network.path_od]

    def evaluate(ratios: list[np.ndarray]) -> _Point:
        g = ttt_gradient(network, vehicles, ratios, wanted=wanted)
        return _Point(ratios, g.ttt, marginal_costs(g.ratios, vehicles))

    point = evaluate(x)
    history: list[Iteration] = []
    best, best_ratios = 0, point.ratios
    converged = False
    step = INITIAL_STEP
    kink_steps = 0
    for k in range(config.max_iterations):
        gap = relative_gap(scenario, vehicles, point.ratios, point.costs, assigned)
        record = Iteration(iteration=k, gap=gap, ttt=point.ttt,
                           seconds=time.perf_counter() - started,
                           spread=cost_spread(point.ratios, point.costs, vehicles, assigned))
        history.append(record)
        if on_iteration is not None:
            on_iteration(record)
        if point.ttt < history[best].ttt:
            best, best_ratios = k, point.ratios
        if gap <= config.gap_tolerance or record.spread == 0.0:
            converged = True
            break
        if k == config.max_iterations - 1 or (
                config.time_limit is not None and record.seconds >= config.time_limit):
            break
        accepted = _line_search(network, vehicles, point, assigned, 2.0 * step, config)
        if accepted is not None:
            step, trial = accepted
        else:  # a kink: no descent along this piece's gradient; cross it by an MSA step
            kink_steps += 1
            target = all_or_nothing(scenario, point.costs, point.ratios, assigned)
            trial = [r + (a - r) / (kink_steps + 2)
                     for r, a in zip(point.ratios, target, strict=True)]
            step = INITIAL_STEP
        point = evaluate(trial)
    return best_ratios, tuple(history), best, converged


def _direction(costs: np.ndarray) -> np.ndarray:
    """Rows of marginal costs (s/veh) scaled to a unit spread (rows without one: zero)."""
    spread = np.ptp(costs, axis=1, keepdims=True)
    return np.divide(costs, spread, out=np.zeros_like(costs), where=spread > 0)


def _line_search(network: CTMNetwork, vehicles: np.ndarray, point: _Point,
                 assigned: tuple[bool, ...], step: float, config: GradientConfig,
                 ) -> tuple[float, list[np.ndarray]] | None:
    """(accepted step, its ratios) of the Armijo backtracking from ``step``, or None if
    ``max_halvings`` halvings found no sufficient decrease."""
    for _ in range(config.max_halvings):
        trial = []
        slope = 0.0  # directional derivative of TTT towards the trial, veh·s
        for od, (x, c) in enumerate(zip(point.ratios, point.costs, strict=True)):
            rows = vehicles[od] > 0
            if not assigned[od] or not rows.any():
                trial.append(x)
                continue
            y = x.copy()
            y[rows] = project_rows_to_simplex(x[rows] - step * _direction(c[rows]))
            slope += float((vehicles[od][:, None] * c * (y - x)).sum())
            trial.append(y)
        if slope < 0:
            ttt = load(network, vehicles, trial).ttt
            if ttt <= point.ttt + config.armijo * slope:
                return step, trial
        step /= 2.0
    return None
