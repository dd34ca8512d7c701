"""The ``dp`` reference: point-queue model by hand, the DP against brute-force enumeration of
closed-loop policies, an analytic no-congestion case, and a real-SUMO episode on two-route."""

from __future__ import annotations

import functools
import itertools

import numpy as np
import pytest

from tests.conftest import TINY
from transrl_sumo.demand import mean_rates
from transrl_sumo.errors import UsageError
from transrl_sumo.policies import make_policy
from transrl_sumo.policies.dp import (
    DPConfig,
    PointQueueParams,
    bottleneck_queue,
    demand_nodes,
    interval_outcomes,
    solve_dp,
    terminal_cost,
)
from transrl_sumo.policies.rollout import run_episode
from transrl_sumo.scenario import load_scenario, resolve_scenario
from transrl_sumo.sumo import EnvConfig, RoutingEnv

#: Round numbers: discharge 0.5 veh/s, breakdown certain from 2000 veh/h, none up to 1900.
HAND = PointQueueParams(route1_time=80.0, route1_time_slope=0.0, route2_time=180.0,
                        discharge=1800.0, route2_capacity=5000.0,
                        breakdown_flows=(1900.0, 2000.0), breakdown_probability=(0.0, 1.0))


def test_interval_outcomes_by_hand() -> None:
    # 20 veh queued, 0.4 veh/s in: clears after 200 s; delay 20 * 200 / 2; 120 veh x 80 s
    p, end, cost = interval_outcomes(20.0, 1.0, 1440.0, HAND, 300.0)
    assert p.tolist() == [1.0, 0.0] and end[0] == 0.0 and cost[0] == 120 * 80 + 2000
    # 10 veh queued, 0.6 veh/s in: grows by 0.1 veh/s to 40; delay 10*300 + 0.1*300^2/2
    p, end, cost = interval_outcomes(10.0, 1.0, 2160.0, HAND, 300.0)
    assert end[0] == pytest.approx(40.0) and cost[0] == pytest.approx(180 * 80 + 7500)
    # no queue, 2160 veh/h: certain breakdown at 150 s, queue 0.1 * 150, delay 15 * 150 / 2
    p, end, cost = interval_outcomes(0.0, 1.0, 2160.0, HAND, 300.0)
    assert p.tolist() == [0.0, 1.0]
    assert end[1] == pytest.approx(15.0) and cost[1] == pytest.approx(180 * 80 + 1125)
    # 1950 veh/h: half-way in the table; queue (1950 - 1800)/3600 * 150 = 6.25
    p, end, cost = interval_outcomes(0.0, 1.0, 1950.0, HAND, 300.0)
    assert p == pytest.approx([0.5, 0.5]) and end == pytest.approx([0.0, 6.25])
    assert cost[0] == pytest.approx(162.5 * 80) and cost[1] == pytest.approx(162.5 * 80 + 468.75)
    # half on each route, no queue, below discharge: free-flow times only
    p, end, cost = interval_outcomes(0.0, 0.5, 1440.0, HAND, 300.0)
    assert p.tolist() == [1.0, 0.0] and cost[0] == 60 * 80 + 60 * 180
    # 0.5 per 300 s is 0.75 per 600 s; no breakdown at or below the discharge rate
    assert HAND.breakdown(np.array([1950.0]), 600.0)[0] == pytest.approx(0.75)
    assert HAND.breakdown(np.array([1800.0]), 300.0)[0] == 0.0
    assert terminal_cost(np.array([30.0]), HAND)[0] == pytest.approx(900.0)  # 30^2 / (2 * 0.5)


def test_demand_nodes_integrate_the_clipped_gaussian() -> None:
    rates, weights = demand_nodes(2000.0, 0.1, 9)
    assert weights.sum() == pytest.approx(1.0)
    assert weights @ rates == pytest.approx(2000.0)
    assert weights @ (rates - 2000.0) ** 2 == pytest.approx(200.0 ** 2)
    rates, weights = demand_nodes(100.0, 1.0, 41)  # 16 % of the draws clipped at 0
    # E[max(X, 0)] for X ~ N(1, 1) is Phi(1) + phi(1)
    clipped_mean = 100.0 * (0.8413447460685429 + np.exp(-0.5) / np.sqrt(2 * np.pi))
    # (the kink at 0 slows the quadrature down: 0.3 % off with 41 points; at beta <= 0.2
    # the clipped mass is below 1e-6)
    assert rates.min() == 0.0 and weights @ rates == pytest.approx(clipped_mean, rel=5e-3)
    assert demand_nodes(500.0, 0.0, 9)[0].tolist() == [500.0]


# -- brute force ------------------------------------------------------------------------------

#: 3 intervals of 200 s, queue grid (0, 50, 100) veh, shares (0, 0.5, 1), 3 demand points; the
#: queue never leaves the grid (checked), so the DP's interpolation is a lottery over grid states
TINY_CONFIG = DPConfig(queue_step=50.0, queue_max=100.0, share_step=0.5, demand_nodes=3,
                       params=PointQueueParams(
                           route1_time=80.0, route1_time_slope=0.002, route2_time=100.0,
                           discharge=1800.0, route2_capacity=5000.0,
                           breakdown_flows=(1800.0, 2400.0),
                           breakdown_probability=(0.0, 0.9)))
TINY_MEAN = np.array([2100.0, 2250.0, 2000.0])
TINY_BETA, TINY_INTERVAL = 0.1, 200.0


@functools.cache
def _outcomes(queue: float, share: float, rate: float) -> list[tuple[float, float, float]]:
    probability, end, cost = interval_outcomes(queue, share, rate, TINY_CONFIG.params,
                                               TINY_INTERVAL)
    return list(zip(probability.tolist(), end.tolist(), cost.tolist(), strict=True))


def _grid_weights(grid: np.ndarray, x: float) -> dict[int, float]:
    """Linear-interpolation weights of ``x`` on the grid (x inside the grid)."""
    assert grid[0] <= x <= grid[-1] + 1e-9, f"{x} leaves the grid"
    i = min(int(np.searchsorted(grid, x, side="right")) - 1, len(grid) - 2)
    w = (x - grid[i]) / (grid[i + 1] - grid[i])
    return {i: 1.0 - w, i + 1: w}


def _policy_cost(actions: list[dict[int, float]], config: DPConfig) -> float:
    """Expected cost of a closed-loop policy (action per interval and grid state) from an
    empty queue, by forward propagation of the state distribution on the grid."""
    grid, params = config.queue_grid(), config.params
    mass = {0: 1.0}
    total = 0.0
    for k, mean in enumerate(TINY_MEAN):
        last = k == len(TINY_MEAN) - 1
        rates, weights = demand_nodes(mean, TINY_BETA, config.demand_nodes)
        following: dict[int, float] = {}
        for i, m in mass.items():
            for rate, w in zip(rates, weights, strict=True):
                for p, x, c in _outcomes(float(grid[i]), float(actions[k][i]), float(rate)):
                    total += m * w * p * c
                    if last:
                        total += m * w * p * float(terminal_cost(np.array([x]), params)[0])
                    else:
                        for j, v in _grid_weights(grid, x).items():
                            following[j] = following.get(j, 0.0) + m * w * p * v
        mass = following
    return total


def test_dp_equals_brute_force_over_closed_loop_policies() -> None:
    config = TINY_CONFIG
    solution = solve_dp(TINY_MEAN, TINY_BETA, TINY_INTERVAL, config)
    shares, states = config.share_grid(), range(len(config.queue_grid()))
    assert shares.tolist() == [0.0, 0.5, 1.0] and config.queue_grid().tolist() == [0, 50, 100]
    best: dict[float, float] = {}  # first action -> lowest cost of policies starting with it
    per_state = list(itertools.product(shares, repeat=len(states)))  # one action per state
    for first in shares:
        for later in itertools.product(per_state, repeat=len(TINY_MEAN) - 1):
            actions = [{0: first}] + [dict(zip(states, a, strict=True)) for a in later]
            cost = _policy_cost(actions, config)
            best[first] = min(best.get(first, np.inf), cost)
    optimum = min(best.values())
    assert solution.expected_cost == pytest.approx(optimum, rel=1e-12)
    winner = min(best, key=best.get)
    assert solution.shares[0, 0] == winner == 1.0
    assert sorted(best.values())[1] > optimum + 1.0  # the first action is not a near-tie
    # route 1 alone, then a split at the 2250 veh/h peak, everyone on route 2 once it broke down
    assert solution.shares[:, 0].tolist() == [1.0, 0.5, 1.0]
    assert solution.shares[1:, 1].tolist() == [0.0, 0.0]
    # so feedback pays: the best open-loop sequence (a share per interval whatever the queue)
    # costs more
    open_loop = min(_policy_cost([{i: a for i in states} for a in seq], config)
                    for seq in itertools.product(shares, repeat=len(TINY_MEAN)))
    assert open_loop > optimum + 100.0


def test_without_congestion_everyone_takes_route_1() -> None:
    params = PointQueueParams(route1_time=80.0, route1_time_slope=0.0, route2_time=180.0,
                              discharge=1e6, breakdown_flows=(1e6,), breakdown_probability=(0.0,))
    mean = mean_rates(resolve_scenario("two-route"))[0]
    solution = solve_dp(mean, 0.1, 300.0, DPConfig(params=params))
    assert np.all(solution.shares == 1.0)
    assert solution.expected_cost == pytest.approx(80.0 * mean.sum() * 300 / 3600, rel=1e-12)


def test_measured_model_diverts_at_the_peak_only() -> None:
    mean = mean_rates(resolve_scenario("two-route"))[0]  # 600 ... 2500 ... 600 veh/h
    solution = solve_dp(mean, 0.1, 300.0, DPConfig())
    free = solution.shares[:, 0]
    assert np.all(free[:3] == 1.0) and np.all(free[-2:] == 1.0)  # <= 1200 veh/h: no risk
    assert free[6] < 0.95  # 2500 veh/h: route 1 alone would break down
    queued = solution.shares[6, np.searchsorted(solution.queue_grid, 50.0)]
    assert queued < free[6]  # a standing queue is worth clearing faster


# -- SUMO -------------------------------------------------------------------------------------

def test_bottleneck_queue_read_from_sumo_grows_at_inflow_minus_discharge() -> None:
    scenario = resolve_scenario("two-route")
    policy = make_policy("dp", scenario)
    env = RoutingEnv(scenario, EnvConfig(beta=0.0))
    counts = np.zeros((1, scenario.timing.intervals), dtype=int)
    counts[0, :2] = 225  # 2700 veh/h, all on route 1: breaks down at once
    try:
        env.reset(seed=0, options={"counts": counts})
        env.step(np.array([1.0], dtype=np.float32))
        env.step(np.array([1.0], dtype=np.float32))
        queue = bottleneck_queue(env.session, "A/0", ("e_origin", "e_shared", "e_r1a"),
                                 policy.config.params.upstream_time)
        on_links = env.session.vehicles_by_route(("e_origin", "e_shared", "e_r1a"))
    finally:
        env.close()
    expected = (2700 - policy.config.params.discharge) / 3600 * (
        600 - policy.config.params.upstream_time)
    assert queue == pytest.approx(expected, rel=0.1)
    assert set(on_links) == {"A/0"} and on_links["A/0"] > queue  # plus the freely driving ones


def test_dp_runs_an_episode_on_two_route() -> None:
    scenario = resolve_scenario("two-route")
    policy = make_policy("dp", scenario)
    env = RoutingEnv(scenario, EnvConfig(beta=0.1))
    try:
        result = run_episode(env, policy, seed=0)
    finally:
        env.close()
    assert result.policy == "dp" and result.arrived == result.vehicles
    ratios = result.first_path_ratio
    assert len(ratios) == scenario.timing.intervals == len(policy.queues)
    assert ratios[0] == 1.0 and min(ratios) < 0.95  # route 1 alone off-peak, a split at the peak
    assert policy.queues[0] == 0.0


def test_dp_refuses_other_scenarios_and_runs_only_with_state() -> None:
    with pytest.raises(UsageError, match="policy dp models two-route"):
        make_policy("dp", load_scenario(TINY))
    policy = make_policy("dp", resolve_scenario("two-route"))
    with pytest.raises(UsageError, match="run it through run_episode"):
        policy.ratios(0, np.zeros(7, dtype=np.float32))
