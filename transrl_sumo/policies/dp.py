"""``dp``: the stochastic optimum of a point-queue model of two-route, by dynamic programming.

The reference of Pi & Qian (2017, stochastic optimal control of routing under demand
uncertainty): the controlled OD's vehicles split between route 1 (fast, with the 2->1 lane drop
``e_r1b``) and route 2 (slow local streets); the split is chosen per control interval from the
bottleneck queue, optimally in expectation over the Gaussian demand. Like ``dso`` it is a
reference, not a deployable policy: **it reads the true queue from SUMO** at every interval
(:meth:`DPPolicy.observe_state`, called by :func:`~transrl_sumo.policies.rollout.run_episode`).
It does not know the demand still to come (the interval's own included: the share is chosen
before it is drawn), only its distribution (mean profile and the env's beta).

Point-queue abstraction (interval k of T s, route-1 share u, demand rate q veh/h, n = q T/3600
vehicles departing uniformly over the interval, route-1 flow lambda = u q):

* State x: the vertical queue at the lane drop, veh. In SUMO it is read as
  ``A(t - upstream_time) - D(t)``: route-1 vehicles scheduled by ``t - upstream_time`` minus
  those that entered ``e_r1b`` by t (vehicles on the upstream links or waiting to be inserted,
  less those scheduled in the last ``upstream_time`` s, which are still driving freely), and
  read as 0 up to ``queue_tolerance`` (noise from drivers' individual speeds). x = 0 is the
  free-flow regime, x > 0 a broken-down bottleneck.
* Queue (x > 0): it discharges at ``discharge`` veh/h, so x grows at lambda - discharge until it
  clears; once clear, the rest of the interval is free flow. Arrivals join the queue at once
  (no offset for the ~45 s drive to it: second order at T = 300 s).
* Capacity drop (x = 0): the lane drop carries more than ``discharge`` in free flow but breaks
  down at random: with probability p(lambda) per interval (measured table, interpolated,
  made non-decreasing) a queue starts at mid-interval and grows at lambda - discharge.
* Route 2 has no queue in the model; shares whose route-2 flow at the interval's mean demand
  plus ``route2_margin`` SDs exceeds ``route2_capacity`` (the single-lane turn off e_shared)
  are not offered. Spillback of a long route-1 queue over the diverge (which in SUMO also
  blocks route-2 vehicles) is not modelled either: states above ~80 veh (the storage of e_r1a)
  are optimistic; the optimal policy keeps far below them.
* Demand: q ~ N(mu_k, (beta mu_k)^2) clipped at 0, independently per interval
  (:mod:`transrl_sumo.demand`; the rounding to whole vehicles is ignored); expectations by
  Gauss-Hermite quadrature with ``demand_nodes`` points on the clipped draw.
* Cost per interval, veh·s, consistent with TTT (waiting counts): every vehicle's trip time
  without queueing, n (u tau1(lambda) + (1 - u) tau2) with tau1 = route1_time +
  route1_time_slope * lambda (dense-flow slowdown on the lane drop), plus the queue's
  integral over the interval. Terminal cost: the queue left at the horizon cleared at the
  discharge rate, x^2 / (2 discharge) (exact, not interpolated).

Backward induction over a queue grid (linear interpolation of the value between grid points,
extrapolated linearly above the grid) gives a policy table pi_k(x) -> u on a share grid; the
policy interpolates it at the queue it reads. The parameters were measured in SUMO with
``benchmarks/dp_two_route.py measure`` (see :class:`PointQueueParams`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from transrl_sumo.demand import MAX_BETA, mean_rates
from transrl_sumo.errors import UsageError
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.settings import SettingError, setting, validate
from transrl_sumo.sumo.session import SumoSession, route_id

if TYPE_CHECKING:
    from transrl_sumo.sumo.env import RoutingEnv

#: Length of the interval the breakdown probabilities were measured over, s.
BREAKDOWN_PERIOD = 300.0


def _table_problem(value: Any) -> str | None:
    if not isinstance(value, tuple) or not value or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)
            for v in value):
        return f"must be a non-empty tuple of finite numbers, got {value!r}"
    return None


@dataclass(frozen=True)
class PointQueueParams:
    """Point-queue parameters of two-route, measured in SUMO 1.28 on 2026-12-14 with
    ``python benchmarks/dp_two_route.py measure --seeds 8`` (SUMO seeds 0-7; 8 runs per flow,
    no breakdown in 40 runs at <= 1900 veh/h, 6 of 8 at 2000, all 8 at >= 2100).

    Attributes:
        route1_time: route-1 trip time without queue at zero flow, s (scheduled departure to
            arrival).
        route1_time_slope: increase of the route-1 trip time per veh/h of route-1 flow, s.
        route2_time: route-2 trip time, s.
        upstream_time: free-flow time from scheduled departure to the lane drop, s.
        discharge: queue discharge of the lane drop, veh/h.
        route2_capacity: most route 2 takes in (the single-lane turn), veh/h.
        breakdown_flows: route-1 flows of the breakdown table, veh/h (increasing).
        breakdown_probability: probability that the lane drop breaks down within 300 s that
            start without a queue, at each of ``breakdown_flows`` (measured at a route-1
            share of 0.85 under constant demand).
        queue_tolerance: a queue read from SUMO up to this is taken as 0, veh.
    """

    # measured: python benchmarks/dp_two_route.py measure --seeds 8 (2026-12-14, SUMO 1.28)
    route1_time: float = setting(80.67, help="route-1 trip time at zero flow, s", low=0.0)
    route1_time_slope: float = setting(
        0.00739, help="route-1 trip time per veh/h of route-1 flow, s", low=0.0)
    route2_time: float = setting(179.5, help="route-2 trip time, s", low=0.0)
    upstream_time: float = setting(43.3, help="free-flow time to the lane drop, s", low=0.0)
    discharge: float = setting(1750.0, help="queue discharge, veh/h", low=0.0, low_open=True)
    route2_capacity: float = setting(1562.0, help="route-2 capacity, veh/h", low=0.0,
                                     low_open=True)
    breakdown_flows: tuple[float, ...] = setting(
        (1795.0, 1897.0, 1999.0, 2101.0, 2203.0, 2295.0, 2397.0),
        help="flows of the breakdown table, veh/h", check=_table_problem)
    breakdown_probability: tuple[float, ...] = setting(
        (0.0, 0.0, 0.126, 0.217, 0.722, 0.911, 1.0),
        help="breakdown probability per 300 s", check=_table_problem)
    queue_tolerance: float = setting(5.0, help="queue read as 0 up to this, veh", low=0.0)

    def __post_init__(self) -> None:
        validate(self)
        flows, probs = np.array(self.breakdown_flows), np.array(self.breakdown_probability)
        if len(flows) != len(probs) or np.any(np.diff(flows) <= 0):
            raise SettingError(PointQueueParams, "breakdown_flows",
                               "must increase and have one breakdown_probability each")
        if np.any(probs < 0) or np.any(probs > 1):
            raise SettingError(PointQueueParams, "breakdown_probability", "must lie in [0, 1]")

    def breakdown(self, flow: np.ndarray, interval: float) -> np.ndarray:
        """Probability of a breakdown within ``interval`` s without queue at route-1 ``flow``
        (veh/h): the table interpolated and made non-decreasing, 0 where flow <= discharge."""
        probs = np.maximum.accumulate(np.array(self.breakdown_probability))
        per_period = np.interp(flow, np.array(self.breakdown_flows), probs)
        p = 1.0 - (1.0 - per_period) ** (interval / BREAKDOWN_PERIOD)
        return np.where(np.asarray(flow) > self.discharge, p, 0.0)

    def route1_trip(self, flow: np.ndarray) -> np.ndarray:
        """Route-1 trip time without queue at route-1 ``flow`` (veh/h), s."""
        return self.route1_time + self.route1_time_slope * np.asarray(flow)


@dataclass(frozen=True)
class DPConfig:
    """Discretisation of the DP and the model it solves.

    Defaults chosen on the model alone (no SUMO run): against a grid of 1.25 veh and 61
    demand points the expected TTT moves by 0.01 veh·h and no share by more than one step;
    fewer than ~21 demand points let the kinks of the breakdown table move the peak share.

    Attributes:
        queue_step: spacing of the queue grid, veh.
        queue_max: top of the queue grid, veh (values above it are extrapolated linearly).
        share_step: spacing of the route-1 share grid (0, step, ..., 1).
        demand_nodes: Gauss-Hermite points per interval for the demand expectation.
        route2_margin: SDs of demand above the mean at which route 2 must stay within its
            capacity for a share to be offered.
        bottleneck: the lane-drop edge of route 1 (path 0 of the controlled OD).
        params: the point-queue parameters.
    """

    queue_step: float = setting(2.5, help="queue grid spacing, veh", low=0.0, low_open=True)
    queue_max: float = setting(500.0, help="top of the queue grid, veh", low=0.0,
                               low_open=True)
    share_step: float = setting(0.025, help="route-1 share grid spacing", low=0.0, high=1.0,
                                low_open=True)
    demand_nodes: int = setting(41, help="Gauss-Hermite points for the demand", low=1, high=100)
    route2_margin: float = setting(1.0, help="demand SDs route 2 must absorb", low=0.0)
    bottleneck: str = "e_r1b"
    params: PointQueueParams = field(default_factory=PointQueueParams)

    def __post_init__(self) -> None:
        validate(self)

    def queue_grid(self) -> np.ndarray:
        """0, step, 2 step, ... up to ``queue_max`` (at least two points), veh."""
        points = max(int(np.floor(self.queue_max / self.queue_step + 1e-9)), 1) + 1
        return np.arange(points) * self.queue_step

    def share_grid(self) -> np.ndarray:
        """0, step, 2 step, ..., 1 (1 always included)."""
        n = 1.0 / self.share_step
        if abs(n - round(n)) < 1e-9:
            return np.linspace(0.0, 1.0, round(n) + 1)
        return np.append(np.arange(0.0, 1.0 - 1e-9, self.share_step), 1.0)


def demand_nodes(mean: float, beta: float, nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Rates (veh/h) and weights (summing to 1) integrating a function of
    ``max(N(mean, (beta mean)^2), 0)`` by Gauss-Hermite quadrature (one node if beta = 0)."""
    if beta == 0 or mean == 0:
        return np.array([float(mean)]), np.array([1.0])
    z, w = np.polynomial.hermite_e.hermegauss(nodes)
    return np.maximum(mean * (1.0 + beta * z), 0.0), w / w.sum()


def interval_outcomes(queue: Any, share: Any, rate: Any, params: PointQueueParams,
                      interval: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The two outcomes of one interval of the point-queue model (arrays broadcast together,
    the outcome on a new last axis).

    Args:
        queue: vertical queue at the start, veh (0 = free-flow regime).
        share: route-1 share in [0, 1].
        rate: demand, veh/h.
        params: the model's parameters.
        interval: length, s.

    Returns:
        ``(probability, queue at the end (veh), cost (veh·s))``, each with a last axis of 2:
        outcome 0 is "no breakdown" (or, with a queue, its deterministic evolution), outcome 1
        "breakdown at mid-interval" (probability 0 when a queue already stands).
    """
    queue, share, rate = (np.asarray(a, dtype=float) for a in (queue, share, rate))
    flow = share * rate  # quantities of the flow alone keep their (smaller) shape
    vehicles = rate * interval / 3600.0
    free_flow = vehicles * (share * params.route1_trip(flow) + (1.0 - share) * params.route2_time)
    growth = (flow - params.discharge) / 3600.0  # veh/s
    # queued regime: grows (or shrinks) linearly until it clears
    end_queued = np.maximum(queue + growth * interval, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        clear = np.minimum(np.where(growth < 0, queue / -growth, np.inf), interval)  # s
    delay_queued = np.where(clear >= interval, queue * interval + growth * interval ** 2 / 2,
                            queue * clear / 2)
    # free-flow regime: a breakdown at mid-interval starts a queue growing for interval / 2
    half = interval / 2
    end_broken = np.maximum(growth, 0.0) * half
    delay_broken = end_broken * half / 2
    queued = queue > 0
    p_break = np.where(queued, 0.0, params.breakdown(flow, interval))
    shape = np.broadcast_shapes(queue.shape, share.shape, rate.shape)

    def outcomes(first: np.ndarray, second: np.ndarray) -> np.ndarray:
        return np.stack([np.broadcast_to(first, shape), np.broadcast_to(second, shape)], axis=-1)

    probability = outcomes(1.0 - p_break, p_break)
    end = outcomes(np.where(queued, end_queued, 0.0), end_broken)
    cost = free_flow[..., None] + outcomes(np.where(queued, delay_queued, 0.0), delay_broken)
    return probability, end, cost


def terminal_cost(queue: np.ndarray, params: PointQueueParams) -> np.ndarray:
    """Delay of clearing a queue of ``queue`` veh at the discharge rate without arrivals,
    veh·s."""
    return np.asarray(queue, dtype=float) ** 2 / (2.0 * params.discharge / 3600.0)


def interpolate(step: float, values: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Piecewise-linear ``values`` on the grid 0, step, 2 step, ... at ``x`` >= 0, extrapolated
    linearly (the last segment's slope) above the top."""
    position = np.asarray(x, dtype=float) / step
    i = np.minimum(position.astype(np.intp), len(values) - 2)
    w = position - i
    return values[i] * (1.0 - w) + values[i + 1] * w


@dataclass(frozen=True)
class DPSolution:
    """The solved DP.

    Attributes:
        queue_grid: queue values of the table, veh, shape (n,).
        share_grid: the route-1 shares offered, shape (m,).
        shares: optimal route-1 share per interval and queue, shape (intervals, n).
        values: expected cost to go per interval (intervals + 1 for the terminal) and queue,
            veh·s, shape (intervals + 1, n).
        feasible: shares offered per interval (route-2 capacity), shape (intervals, m).
    """

    queue_grid: np.ndarray
    share_grid: np.ndarray
    shares: np.ndarray
    values: np.ndarray
    feasible: np.ndarray

    @property
    def expected_cost(self) -> float:
        """Expected TTT of the model from an empty network under the optimal policy, veh·s."""
        return float(self.values[0, 0])

    def share(self, interval: int, queue: float) -> float:
        """Route-1 share for ``interval`` at queue ``queue`` (veh), interpolated in the table."""
        return float(np.interp(queue, self.queue_grid, self.shares[interval]))


def solve_dp(mean: np.ndarray, beta: float, interval: float, config: DPConfig) -> DPSolution:
    """Backward induction of the point-queue model (module docstring).

    Args:
        mean: mean demand per interval, veh/h, shape (intervals,).
        beta: demand coefficient of variation (SD = beta * mean).
        interval: interval length, s.
        config: grids and model parameters.
    """
    if not 0 <= beta <= MAX_BETA:
        raise UsageError(f"dp: beta must lie in [0, {MAX_BETA:g}], got {beta!r}")
    params = config.params
    grid, shares = config.queue_grid(), config.share_grid()
    intervals = len(mean)
    values = np.zeros((intervals + 1, len(grid)))
    policy = np.zeros((intervals, len(grid)))
    feasible = np.zeros((intervals, len(shares)), dtype=bool)
    values[intervals] = terminal_cost(grid, params)
    for k in range(intervals - 1, -1, -1):
        rates, weights = demand_nodes(float(mean[k]), beta, config.demand_nodes)
        probability, end, cost = interval_outcomes(
            grid[:, None, None], shares[None, :, None], rates[None, None, :], params, interval)
        future = terminal_cost(end, params) if k == intervals - 1 \
            else interpolate(config.queue_step, values[k + 1], end)
        expected = np.einsum("xuzo,z->xu", probability * (cost + future), weights)
        route2_peak = (1.0 - shares) * mean[k] * (1.0 + config.route2_margin * beta)
        feasible[k] = (route2_peak <= params.route2_capacity) | (shares == shares.max())
        expected[:, ~feasible[k]] = np.inf
        best = np.argmin(expected, axis=1)
        policy[k] = shares[best]
        values[k] = expected[np.arange(len(grid)), best]
    return DPSolution(queue_grid=grid, share_grid=shares, shares=policy, values=values,
                      feasible=feasible)


def bottleneck_queue(session: SumoSession, route: str, upstream_links: tuple[str, ...],
                     upstream_time: float) -> float:
    """Vertical queue at the lane drop now, veh: vehicles of ``route`` on ``upstream_links``
    or waiting to be inserted, less those scheduled within the last ``upstream_time`` s
    (still driving freely towards it); at least 0. Reads SUMO's true state."""
    now = session.now
    upstream = session.vehicles_by_route(upstream_links).get(route, 0)
    recent = sum(1 for _, r, t in session.vehicles
                 if r == route and now - upstream_time < t < now)
    return float(max(upstream - recent, 0))


class DPPolicy:
    """The DP optimum of the point-queue model of two-route (module docstring): a reference
    that reads the true bottleneck queue from SUMO at every interval (oracle-like state, not
    the future demand). The DP is solved once per beta, the env's, on the first interval."""

    name = "dp"

    def __init__(self, scenario: Scenario, config: DPConfig | None = None) -> None:
        self.config = config or DPConfig()
        ods = scenario.controlled_ods
        if len(scenario.ods) != 1 or len(ods) != 1 or ods[0].n_paths != 2 \
                or self.config.bottleneck not in ods[0].paths[0] \
                or self.config.bottleneck in ods[0].paths[1]:
            raise UsageError(
                f"policy dp models two-route: one controlled OD with two paths, the first "
                f"through the lane drop {self.config.bottleneck!r}; scenario "
                f"{scenario.name!r} does not have that shape")
        path = ods[0].paths[0]
        self._upstream = tuple(path[:path.index(self.config.bottleneck)])
        self._route = route_id(ods[0].id, 0)
        self._mean = mean_rates(scenario)[0]
        self._interval = float(scenario.timing.interval)
        self._solutions: dict[float, DPSolution] = {}
        self._solution: DPSolution | None = None
        self._queue: float | None = None
        #: the queue read (veh) at the start of each interval of the current (or last) episode
        self.queues: list[float] = []

    def solution(self, beta: float) -> DPSolution:
        """The DP solved for demand variation ``beta`` (memoised)."""
        if beta not in self._solutions:
            self._solutions[beta] = solve_dp(self._mean, beta, self._interval, self.config)
        return self._solutions[beta]

    def reset(self, scenario: Scenario, info: dict[str, Any]) -> None:
        self._queue = None
        self.queues = []

    def observe_state(self, env: RoutingEnv) -> None:
        """Read the bottleneck queue from the live SUMO session of ``env`` (see
        :func:`bottleneck_queue`); :func:`run_episode` calls it before every interval."""
        self._solution = self.solution(env.config.beta)
        self._queue = bottleneck_queue(env.session, self._route, self._upstream,
                                       self.config.params.upstream_time)
        self.queues.append(self._queue)

    def ratios(self, interval: int, observation: np.ndarray) -> list[np.ndarray]:
        if self._queue is None or self._solution is None:
            raise UsageError("policy dp reads the queue from SUMO before each interval: run it "
                             "through run_episode (simulate/evaluate), not as a teacher")
        queue = self._queue if self._queue > self.config.params.queue_tolerance else 0.0
        self._queue = None  # each interval needs a fresh reading
        share = self._solution.share(interval, queue)
        return [np.array([share, 1.0 - share])]
