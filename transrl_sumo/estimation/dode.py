"""Dynamic OD estimation from link counts on the CTM, with the exact count gradient.

Unknowns: the vehicles of every OD per departure interval, ``x >= 0`` (one vehicle class).
Path ratios are held at the scenario's UE baseline (:meth:`ODPair.baseline_at`: the stored
per-interval UE baseline, else the static ``baseline``), so only the demand moves. The loss is

    L(x) = sum_j (c_j(x) - y_j)^2 + rho sum_{od,k} (x_{od,k} - p_{od,k})^2          (veh^2)

with y_j the observed counts, p the prior and c_j(x) the CTM's count of count j: the vehicles
passing the link in [begin, end), taken as the mean of its entered and exited cumulative curves
(a loop at mid-length sees the vehicles between the two), read at begin and end by linear
interpolation between CTM steps. The gradient of the counts term is
:func:`~transrl_sumo.ctm.gradient.count_gradient` with the weights ``2 (c_j - y_j)`` (exact on
the loading's piece; see there for the kinks). Minimised by projected gradient on x >= 0 with
Barzilai-Borwein steps and an Armijo backtracking line search; deterministic.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from transrl_sumo.ctm import CTMNetwork, load
from transrl_sumo.ctm.gradient import count_gradient
from transrl_sumo.ctm.network import cutoff_steps
from transrl_sumo.estimation.counts import LinkCount
from transrl_sumo.settings import setting, validate


@dataclass(frozen=True)
class DODEConfig:
    """Settings of :func:`estimate_demand`.

    Attributes:
        max_iterations: gradient evaluations at most.
        regularisation: rho, the weight of the squared distance to the prior (per veh^2 of
            demand, against veh^2 of counts).
        tolerance: stop once an iteration lowers the loss by less than this fraction of it.
        armijo: sufficient-decrease fraction of the line search.
        max_halvings: halvings of a step before the solve stops.
    """

    max_iterations: int = setting(200, help="gradient iterations at most", low=1, high=100_000)
    regularisation: float = setting(
        0.01, help="weight of the squared distance to the prior (veh^2 of demand against "
        "veh^2 of counts)", low=0.0, high=1e6)
    tolerance: float = setting(1e-9, help="stop when an iteration lowers the loss by less than "
                               "this fraction", low=0.0, high=1.0)
    armijo: float = setting(1e-4, help="sufficient-decrease fraction of the line search",
                            low=0.0, high=1.0, low_open=True, high_open=True)
    max_halvings: int = setting(30, help="step halvings before the solve stops", low=1, high=60)

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class DODEIteration:
    """Loss (veh^2) of one iterate: total, its counts part and its prior part; wall seconds."""

    iteration: int
    loss: float
    count_loss: float
    prior_loss: float
    seconds: float


@dataclass(frozen=True)
class DODEResult:
    """Estimated vehicles (n_ods, intervals), the prior, the CTM counts of the estimate and
    of the prior (one per observed count, in the given order), the loss per iteration."""

    vehicles: np.ndarray
    prior: np.ndarray
    estimated_counts: np.ndarray
    prior_counts: np.ndarray
    history: tuple[DODEIteration, ...]


def ue_baseline_ratios(network: CTMNetwork) -> list[np.ndarray]:
    """Per OD, (intervals, n_paths) ratios of the scenario's UE baseline (:meth:`baseline_at`)."""
    scenario = network.scenario
    return [np.array([od.baseline_at(k) for k in range(scenario.timing.intervals)], dtype=float)
            for od in scenario.ods]


class CountModel:
    """The CTM's counts of a list of observed counts as a linear map of its cumulative curves.

    Count j = sum over its terms of coefficient x curve[row, column] (entered and exited, half
    each, at the interval's end minus at its start, each time interpolated between two rows).
    """

    def __init__(self, network: CTMNetwork, counts: Sequence[LinkCount]) -> None:
        self.network = network
        self.rows = cutoff_steps(network.scenario.timing, network.config.dt) + 1
        self.columns = len(network.arrays.links.first_cell)
        column = {link: i for i, link in enumerate(network.link_ids)}
        terms: list[tuple[int, int, int, float]] = []  # (count, row, column, coefficient)
        for j, c in enumerate(counts):
            if c.link not in column:
                raise ValueError(f"link {c.link!r} carries no path of the scenario: its CTM count "
                                 "is 0 whatever the demand")
            for t, sign in ((c.end, 1.0), (c.begin, -1.0)):
                position = min(t / network.config.dt, self.rows - 1)
                low = int(np.floor(position))
                high = min(low + 1, self.rows - 1)
                frac = position - low
                for row, weight in ((low, 1.0 - frac), (high, frac)):
                    if weight > 0:
                        terms.append((j, row, column[c.link], sign * weight * 0.5))
        self.n_counts = len(counts)
        self.terms = np.array([t[:3] for t in terms], dtype=np.int64).reshape(-1, 3)
        self.coefficients = np.array([t[3] for t in terms])

    def counts(self, vehicles: np.ndarray, ratios: list[np.ndarray]) -> np.ndarray:
        """The CTM's count of every observed count for ``vehicles`` (n_ods, intervals)."""
        result = load(self.network, vehicles, ratios)
        curves = result.entered + result.exited
        rows = np.minimum(self.terms[:, 1], len(curves) - 1)  # after the network emptied: the last
        values = self.coefficients * curves[rows, self.terms[:, 2]]
        return np.bincount(self.terms[:, 0], weights=values, minlength=self.n_counts)

    def gradient(self, vehicles: np.ndarray, ratios: list[np.ndarray],
                 count_weights: np.ndarray) -> np.ndarray:
        """d(sum_j count_weights_j c_j) / d vehicles, (n_ods, intervals)."""
        weights = np.zeros((self.rows, self.columns))
        np.add.at(weights, (self.terms[:, 1], self.terms[:, 2]),
                  self.coefficients * count_weights[self.terms[:, 0]])
        return count_gradient(self.network, vehicles, ratios, entered_weights=weights,
                              exited_weights=weights).vehicles


def estimate_demand(network: CTMNetwork, counts: Sequence[LinkCount], prior: np.ndarray,
                    config: DODEConfig | None = None,
                    on_iteration: Callable[[DODEIteration], None] | None = None) -> DODEResult:
    """Fit the vehicles per OD and departure interval to ``counts`` from ``prior`` (n_ods,
    intervals), the ratios at the UE baseline (module docstring)."""
    config = config or DODEConfig()
    prior = np.asarray(prior, dtype=float)
    observed = np.array([c.count for c in counts], dtype=float)
    ratios = ue_baseline_ratios(network)
    model = CountModel(network, counts)
    rho = config.regularisation
    started = time.perf_counter()

    def loss_of(x: np.ndarray, fitted: np.ndarray) -> tuple[float, float, float]:
        count_loss = float(((fitted - observed) ** 2).sum())
        prior_loss = float(rho * ((x - prior) ** 2).sum())
        return count_loss + prior_loss, count_loss, prior_loss

    x = prior.copy()
    fitted = model.counts(x, ratios)
    prior_counts = fitted.copy()
    loss = loss_of(x, fitted)
    history: list[DODEIteration] = []
    previous: tuple[np.ndarray, np.ndarray] | None = None
    step = 0.0
    for k in range(config.max_iterations):
        record = DODEIteration(k, *loss, seconds=time.perf_counter() - started)
        history.append(record)
        if on_iteration is not None:
            on_iteration(record)
        if k == config.max_iterations - 1:
            break
        grad = model.gradient(x, ratios, 2.0 * (fitted - observed)) + 2.0 * rho * (x - prior)
        if previous is not None:  # Barzilai-Borwein
            dx, dg = x - previous[0], grad - previous[1]
            curvature = float((dx * dg).sum())
            step = float((dx * dx).sum()) / curvature if curvature > 0 else step * 2.0
        else:
            norm = float(np.abs(grad).max())
            step = 0.1 * max(float(prior.max()), 1.0) / norm if norm > 0 else 0.0
        if step <= 0:
            break
        accepted = None
        for _ in range(config.max_halvings):
            trial = np.maximum(x - step * grad, 0.0)
            slope = float((grad * (trial - x)).sum())
            if slope >= 0:
                break  # projected onto the same point: stationary
            trial_fitted = model.counts(trial, ratios)
            trial_loss = loss_of(trial, trial_fitted)
            if trial_loss[0] <= loss[0] + config.armijo * slope:
                accepted = (trial, trial_fitted, trial_loss)
                break
            step /= 2.0
        if accepted is None:
            break
        previous = (x, grad)
        improvement = loss[0] - accepted[2][0]
        x, fitted, loss = accepted
        if improvement <= config.tolerance * max(loss[0], 1e-300):
            history.append(DODEIteration(k + 1, *loss, seconds=time.perf_counter() - started))
            break
    return DODEResult(vehicles=x, prior=prior, estimated_counts=fitted,
                      prior_counts=prior_counts, history=tuple(history))


def r_squared(observed: np.ndarray, estimated: np.ndarray) -> float:
    """1 - sum (y - c)^2 / sum (y - mean y)^2 of counts (1: a perfect fit)."""
    observed = np.asarray(observed, dtype=float)
    spread = float(((observed - observed.mean()) ** 2).sum())
    residual = float(((observed - np.asarray(estimated)) ** 2).sum())
    return 1.0 - residual / spread if spread > 0 else float(residual == 0)
