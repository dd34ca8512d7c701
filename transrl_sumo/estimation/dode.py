"""Dynamic OD estimation from link counts on the CTM, with the exact count gradient.

Unknowns: the vehicles of every OD per departure interval, ``x >= 0`` (one vehicle class).
Path ratios are held at the scenario's UE baseline (:meth:`ODPair.baseline_at`: the stored
per-interval UE baseline, else the static ``baseline``), so only the demand moves. The loss is

    L(x) = sum_j (c_j(x) - y_j)^2 + rho sum_{od,k} (x_{od,k} - p_{od,k})^2          (veh^2)

with y_j the observed counts, p the prior and c_j(x) the CTM's count of count j: the vehicles
passing the link in [begin, end), taken as the mean of its entered and exited cumulative curves
(a loop at mid-length sees the vehicles between the two), read at begin and end by linear
interpolation between CTM steps. With observed link speeds u_i (optional) the loss adds

    + w sum_i (s_i(x) - u_i)^2          (w in veh^2 per (m/s)^2)

with s_i the CTM's space-mean speed in the window: length x vehicles through / vehicle-seconds
on the link (:class:`ObservationModel`). Speeds see what counts cannot: at a saturated
bottleneck the count is the capacity whatever the demand, while the queue (hence the speed)
grows with it. The default w is sum y_j^2 / sum u_i^2 (equal relative errors weigh equally).
The gradient of both terms is one :func:`~transrl_sumo.ctm.gradient.count_gradient` with the
weights ``2 (c_j - y_j)`` and the chain rule of the speeds (exact on the loading's piece; see
there for the kinks). Minimised by projected gradient on x >= 0 with
Barzilai-Borwein steps and an Armijo backtracking line search; deterministic.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from transrl_sumo.ctm import CTMNetwork, load
from transrl_sumo.ctm.gradient import count_gradient
from transrl_sumo.ctm.network import cutoff_steps
from transrl_sumo.estimation.counts import LinkCount, LinkSpeed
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
        speed_weight: w, the weight of the speeds term (module docstring; None: the default).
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
    speed_weight: float | None = setting(
        None, help="weight of the squared speed residuals, veh^2 per (m/s)^2 (default: sum of "
        "squared counts / sum of squared speeds)", low=0.0, high=1e9)

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class DODEIteration:
    """Loss (veh^2) of one iterate: total, its counts, prior and speeds parts; wall seconds."""

    iteration: int
    loss: float
    count_loss: float
    prior_loss: float
    speed_loss: float
    seconds: float


@dataclass(frozen=True)
class DODEResult:
    """Estimated vehicles (n_ods, intervals), the prior, the CTM counts (and speeds, m/s) of
    the estimate and of the prior (one per observation, in the given order), the loss per
    iteration and the speed weight used."""

    vehicles: np.ndarray
    prior: np.ndarray
    estimated_counts: np.ndarray
    prior_counts: np.ndarray
    history: tuple[DODEIteration, ...]
    estimated_speeds: np.ndarray = field(default_factory=lambda: np.zeros(0))
    prior_speeds: np.ndarray = field(default_factory=lambda: np.zeros(0))
    speed_weight: float = 0.0


def ue_baseline_ratios(network: CTMNetwork) -> list[np.ndarray]:
    """Per OD, (intervals, n_paths) ratios of the scenario's UE baseline (:meth:`baseline_at`)."""
    scenario = network.scenario
    return [np.array([od.baseline_at(k) for k in range(scenario.timing.intervals)], dtype=float)
            for od in scenario.ods]


def _point_terms(t: float, dt: float, rows: int) -> list[tuple[int, float]]:
    """(row, weight) with ``f(t) = sum weight f(row)`` for a curve linear between rows (row r at
    r dt; after the last row the curve holds its last value)."""
    position = min(t / dt, rows - 1)
    low = int(np.floor(position))
    high = min(low + 1, rows - 1)
    frac = position - low
    return [(row, weight) for row, weight in ((low, 1.0 - frac), (high, frac)) if weight > 0]


def _integral_terms(begin: float, end: float, dt: float, rows: int) -> list[tuple[int, float]]:
    """(row, weight) with ``integral_begin^end f(t) dt = sum weight f(row)``, exact for a curve
    linear between rows (the CTM's cumulative counts: flows are uniform within a step)."""
    weights: dict[int, float] = {}
    inner = [k * dt for k in range(int(np.floor(begin / dt)) + 1,
                                   min(int(np.ceil(end / dt)), rows))]
    knots = [begin] + [t for t in inner if begin < t < end] + [end]
    for a, b in zip(knots[:-1], knots[1:], strict=True):
        for t in (a, b):  # trapezoid on a piece where the curve is linear: exact
            for row, w in _point_terms(t, dt, rows):
                weights[row] = weights.get(row, 0.0) + w * (b - a) / 2.0
    return sorted(weights.items())


class _Functional:
    """Values ``v_j = sum coefficient curve[row, column]`` over the terms of each j."""

    def __init__(self, terms: list[tuple[int, int, int, float]], n: int) -> None:
        self.n = n
        self.terms = np.array([t[:3] for t in terms], dtype=np.int64).reshape(-1, 3)
        self.coefficients = np.array([t[3] for t in terms])

    def values(self, curves: np.ndarray) -> np.ndarray:
        rows = np.minimum(self.terms[:, 1], len(curves) - 1)  # after the network emptied: last
        weighted = self.coefficients * curves[rows, self.terms[:, 2]]
        return np.bincount(self.terms[:, 0], weights=weighted, minlength=self.n)

    def add_weights(self, weights: np.ndarray, per_value: np.ndarray) -> None:
        """Add ``d(sum_j per_value_j v_j) / d curve`` to ``weights`` (rows x columns)."""
        np.add.at(weights, (self.terms[:, 1], self.terms[:, 2]),
                  self.coefficients * per_value[self.terms[:, 0]])


@dataclass(frozen=True)
class Observed:
    """The CTM's values of the observations: ``counts`` (veh, one per count), and per speed
    observation its ``flows`` (veh through the link in the window, as a count), ``occupancy``
    (veh·s on the link in the window) and ``speeds`` (m/s, length x flow / occupancy; the
    link's free-flow speed where the link stays empty)."""

    counts: np.ndarray
    flows: np.ndarray
    occupancy: np.ndarray
    speeds: np.ndarray


#: Occupancy (veh·s) below which a window counts as empty (its speed: the free-flow speed).
EMPTY_OCCUPANCY = 1e-6


class ObservationModel:
    """The CTM's counts and speeds of lists of observations, from its cumulative curves.

    A count is linear in the curves: half entered plus half exited (a loop at mid-length sees
    the vehicles between the two), at the window's end minus at its start, each time
    interpolated between two rows. A speed is ``length x flow / occupancy`` (Little's law: the
    space-mean speed), its flow a count of the same window and its occupancy the integral of
    entered minus exited over the window (exact: the curves are linear within a step).
    """

    def __init__(self, network: CTMNetwork, counts: Sequence[LinkCount],
                 speeds: Sequence[LinkSpeed] = ()) -> None:
        self.network = network
        dt = network.config.dt
        self.rows = cutoff_steps(network.scenario.timing, dt) + 1
        self.columns = len(network.arrays.links.first_cell)
        column = {link: i for i, link in enumerate(network.link_ids)}
        for c in (*counts, *speeds):
            if c.link not in column:
                raise ValueError(f"link {c.link!r} carries no path of the scenario: its CTM count "
                                 "is 0 whatever the demand")

        def count_terms(observations: Sequence[LinkCount | LinkSpeed]):
            terms = []
            for j, c in enumerate(observations):
                for t, sign in ((c.end, 1.0), (c.begin, -1.0)):
                    terms += [(j, row, column[c.link], sign * w * 0.5)
                              for row, w in _point_terms(t, dt, self.rows)]
            return _Functional(terms, len(observations))

        self._counts = count_terms(counts)
        self._flows = count_terms(speeds)
        self._occupancy = _Functional(
            [(j, row, column[v.link], w) for j, v in enumerate(speeds)
             for row, w in _integral_terms(v.begin, v.end, dt, self.rows)], len(speeds))
        edges = network.scenario.network.edges
        self.lengths = np.array([edges[v.link].length for v in speeds])
        free_flow_time = network.link_free_flow_time
        self.free_flow_speeds = np.array([edges[v.link].length / free_flow_time[column[v.link]]
                                          for v in speeds])
        self.n_counts, self.n_speeds = len(counts), len(speeds)

    def observe(self, vehicles: np.ndarray, ratios: list[np.ndarray]) -> Observed:
        """The CTM's values of every observation for ``vehicles`` (n_ods, intervals)."""
        result = load(self.network, vehicles, ratios)
        through = result.entered + result.exited
        flows = self._flows.values(through)
        occupancy = (self._occupancy.values(result.entered - result.exited) if self.n_speeds
                     else np.zeros(0))
        empty = occupancy <= EMPTY_OCCUPANCY
        speeds = np.where(empty, self.free_flow_speeds,
                          self.lengths * flows / np.where(empty, 1.0, occupancy))
        return Observed(self._counts.values(through), flows, occupancy, speeds)

    def counts(self, vehicles: np.ndarray, ratios: list[np.ndarray]) -> np.ndarray:
        """The CTM's count of every observed count for ``vehicles`` (n_ods, intervals)."""
        return self.observe(vehicles, ratios).counts

    def gradient(self, vehicles: np.ndarray, ratios: list[np.ndarray],
                 count_weights: np.ndarray, speed_weights: np.ndarray | None = None,
                 observed: Observed | None = None) -> np.ndarray:
        """d(sum_j count_weights_j c_j + sum_i speed_weights_i v_i) / d vehicles, (n_ods,
        intervals), by one reverse pass (``observed``: the values at ``vehicles``, if known;
        an empty window's speed is constant)."""
        through = np.zeros((self.rows, self.columns))  # weights of entered + exited
        inside = np.zeros((self.rows, self.columns))  # weights of entered - exited
        self._counts.add_weights(through, np.asarray(count_weights, dtype=float))
        if self.n_speeds and speed_weights is not None:
            observed = observed or self.observe(vehicles, ratios)
            empty = observed.occupancy <= EMPTY_OCCUPANCY
            occupancy = np.where(empty, 1.0, observed.occupancy)
            d_flow = np.where(empty, 0.0, speed_weights * self.lengths / occupancy)
            d_occupancy = np.where(empty, 0.0, -speed_weights * self.lengths * observed.flows
                                   / occupancy ** 2)
            self._flows.add_weights(through, d_flow)
            self._occupancy.add_weights(inside, d_occupancy)
        return count_gradient(self.network, vehicles, ratios, entered_weights=through + inside,
                              exited_weights=through - inside).vehicles


def default_speed_weight(counts: Sequence[LinkCount], speeds: Sequence[LinkSpeed]) -> float:
    """sum y_j^2 / sum u_i^2 (veh^2 per (m/s)^2): equal relative errors weigh equally."""
    if not speeds:
        return 0.0
    squared_speeds = float(sum(v.speed ** 2 for v in speeds))
    return float(sum(c.count ** 2 for c in counts)) / squared_speeds if counts else 1.0


def estimate_demand(network: CTMNetwork, counts: Sequence[LinkCount], prior: np.ndarray,
                    config: DODEConfig | None = None,
                    on_iteration: Callable[[DODEIteration], None] | None = None,
                    speeds: Sequence[LinkSpeed] = ()) -> DODEResult:
    """Fit the vehicles per OD and departure interval to ``counts`` (and ``speeds``) from
    ``prior`` (n_ods, intervals), the ratios at the UE baseline (module docstring)."""
    config = config or DODEConfig()
    prior = np.asarray(prior, dtype=float)
    observed = np.array([c.count for c in counts], dtype=float)
    observed_speeds = np.array([v.speed for v in speeds], dtype=float)
    weight = (config.speed_weight if config.speed_weight is not None
              else default_speed_weight(counts, speeds))
    ratios = ue_baseline_ratios(network)
    model = ObservationModel(network, counts, speeds)
    rho = config.regularisation
    started = time.perf_counter()

    def loss_of(x: np.ndarray, fitted: Observed) -> tuple[float, float, float, float]:
        count_loss = float(((fitted.counts - observed) ** 2).sum())
        prior_loss = float(rho * ((x - prior) ** 2).sum())
        speed_loss = float(weight * ((fitted.speeds - observed_speeds) ** 2).sum())
        return count_loss + prior_loss + speed_loss, count_loss, prior_loss, speed_loss

    x = prior.copy()
    fitted = model.observe(x, ratios)
    at_prior = fitted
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
        grad = model.gradient(x, ratios, 2.0 * (fitted.counts - observed),
                              2.0 * weight * (fitted.speeds - observed_speeds), fitted) \
            + 2.0 * rho * (x - prior)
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
            trial_fitted = model.observe(trial, ratios)
            trial_loss = loss_of(trial, trial_fitted)
            if trial_loss[0] <= loss[0] + config.armijo * slope:
                accepted = (trial, trial_fitted, trial_loss)
                break
            step /= 2.0
        if accepted is None:
            if previous is None:
                break
            previous = None  # at a kink BB's step can fail: restart from a plain scaled step
            continue
        previous = (x, grad)
        improvement = loss[0] - accepted[2][0]
        x, fitted, loss = accepted
        if improvement <= config.tolerance * max(loss[0], 1e-300):
            history.append(DODEIteration(k + 1, *loss, seconds=time.perf_counter() - started))
            break
    return DODEResult(vehicles=x, prior=prior, estimated_counts=fitted.counts,
                      prior_counts=at_prior.counts, history=tuple(history),
                      estimated_speeds=fitted.speeds, prior_speeds=at_prior.speeds,
                      speed_weight=weight)


def r_squared(observed: np.ndarray, estimated: np.ndarray) -> float:
    """1 - sum (y - c)^2 / sum (y - mean y)^2 of counts (1: a perfect fit)."""
    observed = np.asarray(observed, dtype=float)
    spread = float(((observed - observed.mean()) ** 2).sum())
    residual = float(((observed - np.asarray(estimated)) ** 2).sum())
    return 1.0 - residual / spread if spread > 0 else float(residual == 0)
