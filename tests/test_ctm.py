"""Analytic verification of the path-based CTM (UXsim style: every test checks numbers)."""

from __future__ import annotations

import numpy as np
import pytest

from transrl_sumo.ctm import CTMConfig, build_ctm, load
from transrl_sumo.ctm.fundamental import mismatch_factors
from transrl_sumo.dta.costs import link_travel_times
from transrl_sumo.dta.ctm_loader import CTMLoader
from transrl_sumo.errors import ScenarioError
from transrl_sumo.scenario import resolve_scenario
from transrl_sumo.scenario.synthetic import JAM_DENSITY as JAM
from transrl_sumo.scenario.synthetic import synthetic_scenario as hand_scenario

# up: 3000 m, 2 lanes (3600 veh/h); bn: 1 lane (1800 veh/h); down: 2 lanes. All 25 m/s.
BOTTLENECK = [("up", "a", "b", 3000.0, 25.0, 2, 1800.0),
              ("bn", "b", "c", 1000.0, 25.0, 1, 1800.0),
              ("down", "c", "d", 500.0, 25.0, 2, 1800.0)]
LAMBDA, MU, H = 2700.0 / 3600, 1800.0 / 3600, 900.0  # veh/s, veh/s, s


def _bottleneck_run(record: bool = False):
    scenario = hand_scenario(BOTTLENECK, [["up", "bn", "down"]], [2700.0] * 3 + [0.0] * 3)
    network = build_ctm(scenario, CTMConfig(dt=5.0))
    vehicles = np.array([[2700.0 * 300 / 3600] * 3 + [0.0] * 3])
    return scenario, network, load(network, vehicles, [np.ones((6, 1))], record_cells=record)


def test_bottleneck_ttt_equals_point_queue() -> None:
    """Demand lambda for H into a bottleneck mu < lambda (queue fits on 'up'). Point queue:
    the queue clears at t_c = lambda H / mu; total delay = area between A(t) = lambda t and
    D(t) = mu t = lambda H^2 (lambda / mu - 1) / 2 = 0.75 * 900^2 * 0.5 / 2 = 151 875 veh·s.
    Free-flow time: lambda H = 675 vehicles x 4500 m / 25 m/s = 121 500 veh·s."""
    _, _, result = _bottleneck_run()
    delay = LAMBDA * H**2 * (LAMBDA / MU - 1) / 2
    free_flow = LAMBDA * H * 4500.0 / 25.0
    assert result.departed[-1] == pytest.approx(675.0)
    assert result.ttt == pytest.approx(free_flow + delay, rel=0.01)


def test_bottleneck_queue_delay_grows_as_the_point_queue() -> None:
    """A vehicle entering 'up' at t in [0, H] reaches the bottleneck at t + 120 s, behind
    lambda t - mu t queued vehicles: its travel time on 'up' is 120 + (lambda / mu - 1) t."""
    scenario, network, _ = _bottleneck_run()
    loading = CTMLoader(scenario, CTMConfig(dt=5.0)).load(
        np.array([[2700.0 * 300 / 3600] * 3 + [0.0] * 3]), [np.ones((6, 1))])
    tau = link_travel_times(loading)
    up = network.link_ids.index("up")
    for t in (25.0, 300.0, 600.0, 895.0):
        expected = 3000.0 / 25.0 + (LAMBDA / MU - 1) * t
        assert tau[int(t / 5.0), up] == pytest.approx(expected, abs=5.0), t
    # after the queue has cleared (t_c = lambda H / mu = 1350 s at the bottleneck): free flow
    assert tau[int(1400 / 5.0), up] == pytest.approx(120.0, abs=1e-6)


def test_shockwave_speed_of_the_queue_tail() -> None:
    """Upstream state q1 = lambda, k1 = q1 / v; queue state q2 = mu on the congested branch,
    k2 = kj - q2 / w with w = Q / (kj - Q / v). The tail moves at (q2 - q1) / (k2 - k1)."""
    _, network, result = _bottleneck_run(record=True)
    up = network.link_ids.index("up")
    first, last = network.link_first_cell[up], network.link_last_cell[up]
    cell_length = 3000.0 / (last - first + 1)
    density = result.occupancy[:, first:last + 1] / cell_length  # veh/m
    v, q_cap, kj = 25.0, 2 * 1800.0 / 3600, 2 * JAM / 1000
    w = q_cap / (kj - q_cap / v)
    k1, k2 = LAMBDA / v, kj - MU / w
    expected = (MU - LAMBDA) / (k2 - k1)  # m/s, negative: upstream
    threshold = (k1 + k2) / 2
    times, tails = [], []
    for step in range(len(density)):
        congested = np.flatnonzero(density[step] > threshold)
        t = step * 5.0
        if len(congested) and 300.0 <= t <= 850.0:
            times.append(t)
            tails.append(congested[0] * cell_length)
    slope = np.polyfit(times, tails, 1)[0]
    assert expected == pytest.approx(-2.03, abs=0.01)
    assert slope == pytest.approx(expected, rel=0.05)


def test_conservation_on_two_route() -> None:
    scenario = resolve_scenario("two-route")
    network = build_ctm(scenario)
    rng = np.random.default_rng(0)
    vehicles = rng.uniform(50, 250, (1, scenario.timing.intervals))
    ratios = [rng.dirichlet(np.ones(2), size=scenario.timing.intervals)]
    result = load(network, vehicles, ratios, record_cells=True)
    in_network = result.occupancy.sum(axis=1)
    np.testing.assert_allclose(result.departed - result.arrived.sum(axis=1), in_network,
                               atol=1e-9)
    assert result.arrived[-1].sum() == pytest.approx(vehicles.sum(), abs=1e-9)
    # per path: arrivals equal the path's departures
    expected = [(vehicles[0] * ratios[0][:, p]).sum() for p in range(2)]
    np.testing.assert_allclose(result.arrived[-1], expected, atol=1e-9)


def test_fifo_at_a_blocked_diverge() -> None:
    """Diverge 'in' -> 'a' (1 lane) | 'b' (2 lanes); a downstream bottleneck on 'a' spills back
    to the diverge. FIFO: once 'a' is full, what leaves 'in' toward each branch keeps the
    arriving 50:50 mix, so flow to 'b' is throttled to flow to 'a'."""
    links = [("in", "n0", "n1", 500.0, 25.0, 2, 1800.0),
             ("a", "n1", "n2", 250.0, 25.0, 1, 1800.0),
             ("a2", "n2", "n4", 500.0, 25.0, 1, 600.0),
             ("b", "n1", "n3", 500.0, 25.0, 2, 1800.0),
             ("b2", "n3", "n4", 500.0, 25.0, 2, 1800.0),
             ("out", "n4", "n5", 500.0, 25.0, 3, 1800.0)]
    paths = [["in", "a", "a2", "out"], ["in", "b", "b2", "out"]]
    scenario = hand_scenario(links, paths, [2400.0] * 4, clearance=7200)
    network = build_ctm(scenario, CTMConfig(dt=5.0))
    vehicles = np.array([[200.0] * 4])
    result = load(network, vehicles, [np.full((4, 2), 0.5)])
    a, b = network.link_ids.index("a"), network.link_ids.index("b")
    flow_a = np.diff(result.entered[:, a])
    flow_b = np.diff(result.entered[:, b])
    late = slice(120, 200)  # 600-1000 s: the queue from a2 has reached the diverge
    assert flow_a[late].mean() < 0.9 * 2400 / 3600 * 5 / 2  # a is throttled
    np.testing.assert_allclose(flow_b[late], flow_a[late], rtol=1e-6)  # ... and so is b


def test_mismatch_is_seeded_and_within_range() -> None:
    f1 = mismatch_factors(50, 0.1, 0.2, seed=3)
    np.testing.assert_array_equal(f1, mismatch_factors(50, 0.1, 0.2, seed=3))
    deviation = np.abs(f1 - 1)
    assert deviation.min() >= 0.1 and deviation.max() <= 0.2
    assert (f1 > 1).any() and (f1 < 1).any()
    scenario = resolve_scenario("two-route")
    plain = build_ctm(scenario)
    mismatched = build_ctm(scenario, CTMConfig(mismatch=(0.1, 0.2), mismatch_seed=3))
    ratio = np.array([m.capacity / p.capacity for m, p in zip(mismatched.link_fd, plain.link_fd,
                                                                 strict=True)])
    assert np.all((np.abs(ratio - 1) >= 0.1 - 1e-12) & (np.abs(ratio - 1) <= 0.2 + 1e-12))


def test_bad_inputs_give_clear_errors() -> None:
    scenario = hand_scenario(BOTTLENECK, [["up", "bn", "down"]], [1000.0] * 2)
    with pytest.raises(ScenarioError, match=r"dt = 30 s breaks the CFL condition on link "
                                            r"'down' \(500.0 m < v\*dt = 750.0 m\); use dt <= 20"):
        build_ctm(scenario, CTMConfig(dt=30.0))
    zero = [("up", "a", "b", 3000.0, 25.0, 2, 0.0)] + BOTTLENECK[1:]
    with pytest.raises(ScenarioError, match="'up': capacity and free-flow speed must be > 0"):
        build_ctm(hand_scenario(zero, [["up", "bn", "down"]], [1000.0]))
    with pytest.raises(ScenarioError, match="'up' does not end where 'down' starts"):
        build_ctm(hand_scenario(BOTTLENECK, [["up", "down"]], [1000.0]))


def _with_drop(scenario, link: str, discharge: float):
    import dataclasses

    params = dict(scenario.link_params)
    params[link] = dataclasses.replace(params[link], discharge_capacity=discharge)
    return dataclasses.replace(scenario, link_params=params)


@pytest.mark.parametrize("demand", [2000.0, 2700.0])
def test_capacity_drop_bottleneck(demand: float) -> None:
    """'bn' carries 2150 veh/h in free flow but discharges 1780 veh/h from a queue.
    Demand 2000 veh/h (below 2150) passes without delay; demand 2700 veh/h breaks it down, and
    the queue then empties at mu_d = 1780 veh/h: delay = lambda H^2 (lambda / mu_d - 1) / 2."""
    links = [("up", "a", "b", 3000.0, 25.0, 2, 1800.0), ("bn", "b", "c", 1000.0, 25.0, 1, 2150.0),
             ("down", "c", "d", 500.0, 25.0, 2, 1800.0)]
    scenario = _with_drop(hand_scenario(links, [["up", "bn", "down"]], [demand] * 3 + [0.0] * 3),
                          "bn", 1780.0)
    network = build_ctm(scenario, CTMConfig(dt=5.0))
    vehicles = np.array([[demand * 300 / 3600] * 3 + [0.0] * 3])
    result = load(network, vehicles, [np.ones((6, 1))])
    lam, mu_d = demand / 3600, 1780.0 / 3600
    free_flow = lam * H * 4500.0 / 25.0
    if demand < 2150:
        assert result.ttt == pytest.approx(free_flow, rel=0.005)
    else:
        delay = lam * H**2 * (lam / mu_d - 1) / 2
        assert result.ttt == pytest.approx(free_flow + delay, rel=0.02)
