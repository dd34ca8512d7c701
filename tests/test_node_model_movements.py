"""Turn (movement) capacities in the node model and the CTM: hand-computed flows (veh per
step), the closed forms when no capacity binds, and a full loading whose queue discharges at
the movement's capacity."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from transrl_sumo.ctm import CTMConfig, build_ctm, load
from transrl_sumo.ctm.fundamental import mismatch_factors
from transrl_sumo.ctm.node_model import capped_node_flows, general_node_flows
from transrl_sumo.errors import ScenarioError
from transrl_sumo.scenario.synthetic import synthetic_scenario

INF = np.inf


def _median(a: float, b: float, c: float) -> float:
    return sorted((a, b, c))[1]


# ------------------------------------------------------------------------- the node model


def test_diverge_capped_movement_reduces_the_other_turn_by_the_same_factor() -> None:
    """S = 10, beta = (0.6, 0.4), supplies 20 each (not binding), C_0 = 3: movement 0 limits
    the inflow to q = C / beta_0 = 5, so q = (3, 2): both turns at half their demand (6, 4)."""
    q = capped_node_flows(np.array([10.0]), np.array([[0.6, 0.4]]), np.array([10.0]),
                          np.array([20.0, 20.0]), np.array([[3.0, INF]]))
    np.testing.assert_allclose(q, [[3.0, 2.0]], rtol=1e-15)
    np.testing.assert_allclose(q[0] / np.array([6.0, 4.0]), [0.5, 0.5], rtol=1e-15)  # FIFO
    # without the capacity: the whole demand passes
    uncapped = general_node_flows(np.array([10.0]), np.array([[0.6, 0.4]]), np.array([10.0]),
                                  np.array([20.0, 20.0]))
    np.testing.assert_array_equal(uncapped, [[6.0, 4.0]])


def test_merge_capped_inflow_leaves_its_share_to_the_other() -> None:
    """Two inflows S = (6, 6), capacities (4, 4), one outflow R = 7. Uncapped, the median
    formula gives (3.5, 3.5). With C_00 = 2, inflow 0 passes 2 and inflow 1 takes the freed
    supply: min(S_1, R - 2) = 5."""
    s, turning, priority, r = np.array([6.0, 6.0]), np.ones((2, 1)), np.array([4.0, 4.0]), \
        np.array([7.0])
    uncapped = general_node_flows(s, turning, priority, r)
    np.testing.assert_allclose(uncapped[:, 0], [3.5, 3.5], rtol=1e-15)
    q = capped_node_flows(s, turning, priority, r, np.array([[2.0], [INF]]))
    np.testing.assert_allclose(q[:, 0], [2.0, 5.0], rtol=1e-15)
    # R = 8: inflow 1's whole demand now fits beside the capped one
    q = capped_node_flows(s, turning, priority, np.array([8.0]), np.array([[2.0], [INF]]))
    np.testing.assert_allclose(q[:, 0], [2.0, 6.0], rtol=1e-15)


def test_two_by_two_capped_turn_keeps_fifo_and_frees_supply() -> None:
    """S = (10, 10), capacities (10, 10), inflow 0 turns (0.5, 0.5), inflow 1 goes to A only;
    R = (10, 10). Uncapped, A is the bottleneck: a_A = 10 / 15, both inflows pass 20/3.
    With C_0A = 2 (factor 2 / 5 = 0.4 < 2/3): inflow 0 passes 4, i.e. (2, 2) (FIFO); A has
    8 left for inflow 1, factor 0.8 < 1: it passes 8."""
    s, priority, r = np.array([10.0, 10.0]), np.array([10.0, 10.0]), np.array([10.0, 10.0])
    turning = np.array([[0.5, 0.5], [1.0, 0.0]])
    uncapped = general_node_flows(s, turning, priority, r)
    np.testing.assert_allclose(uncapped, [[10 / 3, 10 / 3], [20 / 3, 0.0]], rtol=1e-14)
    q = capped_node_flows(s, turning, priority, r, np.array([[2.0, INF], [INF, INF]]))
    np.testing.assert_allclose(q, [[2.0, 2.0], [8.0, 0.0]], rtol=1e-15)


def test_capped_movement_is_invariant_to_more_demand() -> None:
    """An inflow limited by its movement passes the same however much more it demands."""
    turning = np.array([[0.5, 0.5], [1.0, 0.0]])
    priority, r = np.array([10.0, 10.0]), np.array([10.0, 10.0])
    movement = np.array([[2.0, INF], [INF, INF]])
    base = capped_node_flows(np.array([10.0, 10.0]), turning, priority, r, movement)
    for more in (12.0, 50.0, 1e4):
        raised = capped_node_flows(np.array([more, 10.0]), turning, priority, r, movement)
        np.testing.assert_allclose(raised, base, rtol=1e-12)


def test_sink_turn_is_not_held_back_by_another_inflows_bottleneck() -> None:
    """Inflow 0 goes to a full outflow (R = 1), inflow 1 to a sink (R = inf): inflow 1's
    whole demand passes; it must not be left at 0 once inflow 0 is settled and only the
    sink's infinite supply remains."""
    turning = np.array([[1.0, 0.0], [0.0, 1.0]])
    q = general_node_flows(np.array([5.0, 5.0]), turning, np.array([10.0, 10.0]),
                           np.array([1.0, INF]))
    np.testing.assert_array_equal(q, [[1.0, 0.0], [0.0, 5.0]])
    q = general_node_flows(np.array([5.0, 3.0]), turning, np.array([10.0, 10.0]),
                           np.array([INF, INF]))
    np.testing.assert_array_equal(q, [[5.0, 0.0], [0.0, 3.0]])
    # a capped movement of inflow 0 does not hold back inflow 1 either
    q = capped_node_flows(np.array([5.0, 5.0]), turning, np.array([10.0, 10.0]),
                          np.array([20.0, INF]), np.array([[1.0, INF], [INF, INF]]))
    np.testing.assert_allclose(q, [[1.0, 0.0], [0.0, 5.0]], rtol=1e-15)


def _random_node(rng: np.random.Generator):
    n_in, n_out = rng.integers(1, 4), rng.integers(1, 4)
    s = rng.uniform(0, 10, n_in)
    turning = rng.dirichlet(np.ones(n_out), size=n_in)
    priority = rng.uniform(0.5, 3, n_in)
    r = rng.uniform(0, 10, n_out)
    return s, turning, priority, r


def test_capacities_that_do_not_bind_change_no_bit() -> None:
    """inf everywhere, or capacities a little above the uncapped flows (below their demand,
    so the constraint is looked at): the flows are those of the uncapped model, bit for bit."""
    rng = np.random.default_rng(3)
    for _ in range(500):
        s, turning, priority, r = _random_node(rng)
        uncapped = general_node_flows(s, turning, priority, r)
        inf = np.full(turning.shape, INF)
        np.testing.assert_array_equal(capped_node_flows(s, turning, priority, r, inf), uncapped)
        above = uncapped * (1 + 1e-6) + 1e-9
        np.testing.assert_array_equal(capped_node_flows(s, turning, priority, r, above),
                                      uncapped)


def test_capacities_that_do_not_bind_give_the_closed_forms() -> None:
    """1x1 min(S, R), FIFO diverge min(S, min_j R_j / beta_j) beta_j and the merge median
    formula, with movement capacities above the flows (1.5x) or infinite."""
    rng = np.random.default_rng(4)
    for _ in range(300):
        s, r = rng.uniform(0, 10), rng.uniform(0, 10)
        for c in (INF, 1.5 * min(s, r) + 1e-9):
            q = capped_node_flows(np.array([s]), np.ones((1, 1)), np.ones(1), np.array([r]),
                                  np.array([[c]]))
            assert q[0, 0] == min(s, r)
        beta = rng.dirichlet(np.ones(3))
        rr = rng.uniform(0, 8, 3)
        expected = min(s, np.min(rr / beta)) * beta
        for c in (np.full((1, 3), INF), 1.5 * expected[None, :] + 1e-9):
            q = capped_node_flows(np.array([s]), beta[None, :], np.ones(1), rr, c)[0]
            np.testing.assert_allclose(q, expected, rtol=1e-12, atol=1e-12)
        ss, cap, rm = rng.uniform(0, 10, 2), rng.uniform(1, 5, 2), rng.uniform(0, 12)
        p = cap / cap.sum()
        merge = ss if ss.sum() <= rm else np.array([_median(ss[0], rm - ss[1], p[0] * rm),
                                                    _median(ss[1], rm - ss[0], p[1] * rm)])
        for c in (np.full((2, 1), INF), 1.5 * merge[:, None] + 1e-9):
            q = capped_node_flows(ss, np.ones((2, 1)), cap, np.array([rm]), c)[:, 0]
            np.testing.assert_allclose(q, merge, rtol=1e-12, atol=1e-12)


def test_binding_capacities_keep_demand_supply_fifo_and_maximality() -> None:
    rng = np.random.default_rng(5)
    bound = 0
    for _ in range(500):
        s, turning, priority, r = _random_node(rng)
        movement = np.where(rng.random(turning.shape) < 0.5, rng.uniform(0, 4, turning.shape),
                            INF)
        q = capped_node_flows(s, turning, priority, r, movement)
        demand = s[:, None] * turning
        assert np.all(q <= demand + 1e-9)
        assert np.all(q <= movement + 1e-9)
        assert np.all(q.sum(axis=0) <= r + 1e-9)
        ratio = q / demand  # FIFO: every turn of an inflow reduced alike
        np.testing.assert_allclose(ratio, ratio[:, :1] * np.ones((1, turning.shape[1])),
                                   rtol=1e-9)
        # maximal: an inflow is held back only by a full outflow or a full movement of its own
        for i in range(len(s)):
            if q[i].sum() < s[i] - 1e-9:
                full_out = (q.sum(axis=0) >= r - 1e-9) & (turning[i] > 0)
                full_move = q[i] >= movement[i] - 1e-9
                assert np.any(full_out | full_move)
                bound += bool(np.any(full_move))
    assert bound > 50  # the capacities did bind in many cases


# ------------------------------------------------------------------------ the whole CTM

DT = 5.0
DEMAND = [1500.0] * 3 + [0.0] * 3  # veh/h per 300-s interval: 375 vehicles
# (id, from, to, length m, speed m/s, lanes, capacity veh/h/lane)
STRAIGHT = [("up", "a", "b", 2000.0, 25.0, 1, 1800.0),
            ("down", "b", "c", 1000.0, 25.0, 1, 1800.0)]
DIVERGE = [("up", "a", "b", 2000.0, 25.0, 2, 1800.0),
           ("left", "b", "c", 1000.0, 25.0, 1, 1800.0),
           ("right", "b", "c", 1000.0, 25.0, 1, 1800.0),
           ("d", "c", "e", 500.0, 25.0, 2, 1800.0)]


def _run(links, paths, split, movements):
    scenario = replace(synthetic_scenario(links, paths, DEMAND), movement_params=movements)
    network = build_ctm(scenario, CTMConfig(dt=DT))
    vehicles = np.array([[v * 300 / 3600 for v in DEMAND]])
    result = load(network, vehicles, [np.tile(split, (len(DEMAND), 1))], record_cells=True)
    return network, result


def _steady_rate(network, result, link: str, end: float = 1200.0) -> np.ndarray:
    """veh/h entering ``link`` per step from 300 s to ``end`` s (a capped movement's queue
    stands from the start until about 80 + 375 veh / its rate, > 1400 s here)."""
    column = network.link_ids.index(link)
    per_step = np.diff(result.entered[:, column])
    return per_step[int(300 / DT):int(end / DT)] * 3600 / DT


def _check_conservation(result) -> None:
    in_network = result.occupancy.sum(axis=1)  # road cells and origin queues
    np.testing.assert_allclose(in_network, result.departed - result.arrived.sum(axis=1),
                               atol=1e-9)
    assert result.departed[-1] == pytest.approx(375.0, rel=1e-12)
    assert result.in_system_at_end == pytest.approx(0.0, abs=1e-9)


def test_straight_movement_capacity_sets_the_discharge() -> None:
    """1500 veh/h into a 1800 veh/h road whose only movement passes 900 veh/h: a queue
    forms on 'up' and 'down' is entered at exactly 900 veh/h while it stands."""
    network, result = _run(STRAIGHT, [["up", "down"]], [1.0], {("up", "down"): 900.0})
    np.testing.assert_allclose(_steady_rate(network, result, "down"), 900.0, rtol=1e-9)
    _check_conservation(result)
    up = network.link_ids.index("up")
    cells = slice(network.arrays.links.first_cell[up], network.arrays.links.last_cell[up] + 1)
    assert result.occupancy[:, cells].sum(axis=1).max() > 2000 * 1500 / 3600 / 25 + 50  # queue
    # the same network without the movement capacity passes the demand, 1500 veh/h
    network, free = _run(STRAIGHT, [["up", "down"]], [1.0], {})
    np.testing.assert_allclose(_steady_rate(network, free, "down", end=900.0), 1500.0,
                               rtol=1e-9)


def test_diverge_movement_capacity_holds_back_the_other_turn_fifo() -> None:
    """1500 veh/h split 50/50 at a diverge whose left turn passes 450 veh/h: FIFO of 'up'
    lets it discharge 450 / 0.5 = 900 veh/h, so the uncapped right turn also gets 450."""
    paths = [["up", "left", "d"], ["up", "right", "d"]]
    network, result = _run(DIVERGE, paths, [0.5, 0.5], {("up", "left"): 450.0})
    np.testing.assert_allclose(_steady_rate(network, result, "left"), 450.0, rtol=1e-9)
    np.testing.assert_allclose(_steady_rate(network, result, "right"), 450.0, rtol=1e-9)
    _check_conservation(result)
    # a capacity above the demand of its movement (750 veh/h) changes no number
    _, loose = _run(DIVERGE, paths, [0.5, 0.5], {("up", "left"): 800.0})
    _, plain = _run(DIVERGE, paths, [0.5, 0.5], {})
    np.testing.assert_array_equal(loose.entered, plain.entered)
    np.testing.assert_array_equal(loose.occupancy, plain.occupancy)


def test_movement_capacities_in_the_arrays() -> None:
    """450 veh/h = 0.625 veh per 5-s step for up -> left at node b, no block at the other
    nodes; a movement off every path (up -> right) is dropped, so node b is 1 x 1; with both
    paths node b is 1 x 2 and holds both; under a mismatch the capacity follows link 'up''s
    capacity factor."""
    given = {("up", "left"): 450.0, ("up", "right"): 100.0}
    scenario = replace(synthetic_scenario(DIVERGE, [["up", "left", "d"]], DEMAND),
                       movement_params=given)
    arrays = build_ctm(scenario, CTMConfig(dt=DT)).arrays.movements
    assert sorted(np.diff(arrays.ptr)) == [0, 0, 0, 1]  # nodes a, b, c, e
    np.testing.assert_array_equal(arrays.capacity, [450.0 * DT / 3600])
    network = build_ctm(scenario, CTMConfig(dt=DT, mismatch=(0.1, 0.2), mismatch_seed=7))
    factor = mismatch_factors(3, 0.1, 0.2, seed=7)[network.link_ids.index("up"), 1]
    np.testing.assert_allclose(network.arrays.movements.capacity,
                               [450.0 * DT / 3600 * factor], rtol=1e-15)
    both = replace(scenario, ods=(replace(scenario.ods[0], paths=(
        ("up", "left", "d"), ("up", "right", "d")), baseline=(1.0, 0.0)),))
    arrays = build_ctm(both, CTMConfig(dt=DT)).arrays.movements
    assert sorted(np.diff(arrays.ptr)) == [0, 0, 0, 2]
    assert sorted(arrays.capacity.tolist()) == [100.0 * DT / 3600, 450.0 * DT / 3600]


def test_movement_between_links_that_do_not_meet_is_refused() -> None:
    scenario = replace(synthetic_scenario(STRAIGHT, [["up", "down"]], DEMAND),
                       movement_params={("down", "up"): 900.0})
    with pytest.raises(ScenarioError, match="'down' does not end where 'up' starts"):
        build_ctm(scenario, CTMConfig(dt=DT))
