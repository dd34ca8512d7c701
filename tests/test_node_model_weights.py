"""Merge weights in the node model and the CTM: a vehicle of movement (i, j) uses w_ij of
outflow j's supply. Hand-computed flows (veh per step), the unweighted model when every weight
is 1 (bit for bit), the properties of the generic class (weighted supply, FIFO, maximality,
invariance) with random weights, and a loading whose merge discharges what the weighted
supply constraint gives."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from transrl_sumo.ctm import CTMConfig, build_ctm, load
from transrl_sumo.ctm.node_model import capped_node_flows
from transrl_sumo.scenario.synthetic import synthetic_scenario

INF = np.inf


def test_weighted_merge_both_supply_constrained() -> None:
    """Main (priority 3) and ramp (priority 1, weight 2) into R = 10: the reduction factor is
    10 / (3 x 1 + 1 x 2) = 2, so main passes 6, the ramp 2, and 6 + 2 x 2 = 10."""
    q = capped_node_flows(np.array([20.0, 20.0]), np.ones((2, 1)), np.array([3.0, 1.0]),
                          np.array([10.0]), np.full((2, 1), INF), np.array([[1.0], [2.0]]))
    np.testing.assert_allclose(q[:, 0], [6.0, 2.0], rtol=1e-15)


def test_weighted_merge_with_a_demand_constrained_ramp() -> None:
    """A ramp of 1.5 veh (below its share 2) passes whole and uses 3 of the 10: main gets 7."""
    q = capped_node_flows(np.array([20.0, 1.5]), np.ones((2, 1)), np.array([3.0, 1.0]),
                          np.array([10.0]), np.full((2, 1), INF), np.array([[1.0], [2.0]]))
    np.testing.assert_allclose(q[:, 0], [7.0, 1.5], rtol=1e-15)


def test_weight_on_a_diverge_holds_back_the_whole_inflow_fifo() -> None:
    """One inflow of 10, half to each outflow; the left turn weighs 4 into a supply of 8:
    left passes at most 2, so by FIFO the inflow passes 4, 2 to each side."""
    q = capped_node_flows(np.array([10.0]), np.array([[0.5, 0.5]]), np.array([10.0]),
                          np.array([8.0, INF]), np.full((1, 2), INF), np.array([[4.0, 1.0]]))
    np.testing.assert_allclose(q[0], [2.0, 2.0], rtol=1e-15)


def test_weights_of_one_change_no_bit() -> None:
    rng = np.random.default_rng(11)
    for _ in range(500):
        s, turning, priority, r, movement = _random_node(rng)
        plain = capped_node_flows(s, turning, priority, r, movement)
        ones = capped_node_flows(s, turning, priority, r, movement, np.ones(turning.shape))
        np.testing.assert_array_equal(ones, plain)


def _random_node(rng):
    n_in, n_out = rng.integers(1, 4), rng.integers(1, 4)
    s = rng.uniform(0, 10, n_in) * (rng.random(n_in) < 0.9)
    turning = rng.dirichlet(np.ones(n_out), size=n_in)
    priority = rng.uniform(0.5, 3, n_in)
    r = rng.uniform(0, 10, n_out)
    movement = np.where(rng.random(turning.shape) < 0.3, rng.uniform(0, 4, turning.shape), INF)
    return s, turning, priority, r, movement


def test_random_weights_keep_weighted_supply_fifo_maximality_and_invariance() -> None:
    rng = np.random.default_rng(12)
    held_by_weighted_supply = 0
    for _ in range(500):
        s, turning, priority, r, movement = _random_node(rng)
        weight = rng.uniform(0.5, 3.0, turning.shape)
        q = capped_node_flows(s, turning, priority, r, movement, weight)
        demand = s[:, None] * turning
        used = (weight * q).sum(axis=0)
        assert np.all(q <= demand + 1e-9)
        assert np.all(q <= movement + 1e-9)
        assert np.all(used <= r + 1e-9)
        has = s > 0
        ratio = q[has] / demand[has]  # FIFO: every turn of an inflow reduced alike
        np.testing.assert_allclose(ratio, ratio[:, :1] * np.ones((1, turning.shape[1])),
                                   rtol=1e-9)
        for i in range(len(s)):
            if q[i].sum() < s[i] - 1e-9:
                # held back only by a full (weighted) outflow it turns to or its own movement
                full_out = (used >= r - 1e-9) & (turning[i] > 0)
                full_move = q[i] >= movement[i] - 1e-9
                assert np.any(full_out | full_move)
                held_by_weighted_supply += bool(np.any(full_out & ~full_move))
                # invariance: more demand of a supply-constrained inflow changes no flow
                more = s.copy()
                more[i] *= 1.7
                np.testing.assert_allclose(
                    capped_node_flows(more, turning, priority, r, movement, weight), q,
                    rtol=1e-9, atol=1e-12)
    assert held_by_weighted_supply > 50


# ------------------------------------------------------------------------ the whole CTM

DT = 5.0
# (id, from, to, length m, speed m/s, lanes, capacity veh/h/lane): two one-lane roads into
# one lane of 1800 veh/h
MERGE = [("up", "a", "b", 2000.0, 25.0, 2, 1800.0),
         ("left", "b", "c", 1000.0, 25.0, 1, 1800.0),
         ("right", "b", "c", 1000.0, 25.0, 1, 1800.0),
         ("d", "c", "e", 500.0, 25.0, 1, 1800.0)]
PATHS = [["up", "left", "d"], ["up", "right", "d"]]
DEMAND = [2400.0] * 3 + [0.0] * 3  # 600 vehicles


def _rates(weights: dict, split: list[float]) -> tuple[np.ndarray, np.ndarray, object]:
    scenario = replace(synthetic_scenario(MERGE, PATHS, DEMAND), movement_weights=weights)
    network = build_ctm(scenario, CTMConfig(dt=DT))
    vehicles = np.array([[v * 300 / 3600 for v in DEMAND]])
    result = load(network, vehicles, [np.tile(split, (len(DEMAND), 1))])
    window = slice(int(400 / DT), int(800 / DT))  # both branches queue at the merge

    def rate(link: str) -> np.ndarray:
        column = network.link_ids.index(link)
        return np.diff(result.exited[:, column])[window] * 3600 / DT

    return rate("left"), rate("right"), result


def test_a_weighted_merge_discharges_what_the_weighted_supply_allows() -> None:
    """2400 veh/h split 50/50 onto two branches merging into 1800 veh/h. Unweighted, the
    merge passes 900 + 900. With the right branch weighing 2, the equal priorities (both
    1800) give a factor 1800 / (1 + 2): 600 veh/h from each branch, 600 + 2 x 600 = 1800;
    the merge passes 1200 veh/h instead of 1800; vehicles are conserved."""
    left, right, plain = _rates({}, [0.5, 0.5])
    np.testing.assert_allclose(left, 900.0, rtol=1e-9)
    np.testing.assert_allclose(right, 900.0, rtol=1e-9)
    left, right, weighted = _rates({("right", "d"): 2.0}, [0.5, 0.5])
    np.testing.assert_allclose(left, 600.0, rtol=1e-9)
    np.testing.assert_allclose(right, 600.0, rtol=1e-9)
    assert weighted.arrived.sum(axis=1)[-1] == pytest.approx(600.0, rel=1e-12)
    assert weighted.in_system_at_end == pytest.approx(0.0, abs=1e-9)
    assert weighted.ttt > plain.ttt


def test_a_weight_on_an_unused_branch_changes_nothing() -> None:
    _, _, plain = _rates({}, [1.0, 0.0])
    _, _, weighted = _rates({("right", "d"): 2.0}, [1.0, 0.0])
    np.testing.assert_array_equal(weighted.exited, plain.exited)


def test_weights_in_the_arrays() -> None:
    """One block at node c (2 x 1), weight 2 for right -> d and 1 for left -> d, infinite
    capacities; a mismatch leaves the weight as it is."""
    scenario = replace(synthetic_scenario(MERGE, PATHS, DEMAND),
                       movement_weights={("right", "d"): 2.0})
    for config in (CTMConfig(dt=DT), CTMConfig(dt=DT, mismatch=(0.1, 0.2), mismatch_seed=3)):
        arrays = build_ctm(scenario, config).arrays.movements
        assert sorted(np.diff(arrays.ptr)) == [0, 0, 0, 2]
        assert sorted(arrays.weight.tolist()) == [1.0, 2.0]
        assert np.all(np.isinf(arrays.capacity))
