"""The general node model against the closed forms of its special cases (veh per step)."""

from __future__ import annotations

import numpy as np

from transrl_sumo.ctm.node_model import general_node_flows


def _median(a: float, b: float, c: float) -> float:
    return sorted((a, b, c))[1]


def test_one_to_one_is_min_of_sending_and_receiving() -> None:
    for s, r in [(3.0, 5.0), (5.0, 3.0), (0.0, 1.0), (2.0, 0.0)]:
        q = general_node_flows(np.array([s]), np.ones((1, 1)), np.ones(1), np.array([r]))
        assert q[0, 0] == min(s, r)


def test_fifo_diverge_closed_form() -> None:
    rng = np.random.default_rng(0)
    for _ in range(500):
        s = rng.uniform(0, 10)
        beta = rng.dirichlet(np.ones(3))
        r = rng.uniform(0, 8, 3)
        q = general_node_flows(np.array([s]), beta[None, :], np.ones(1), r)[0]
        expected = min(s, np.min(r / beta))
        np.testing.assert_allclose(q.sum(), expected, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(q / q.sum(), beta, rtol=1e-9)  # q_j / q = beta_j exactly


def test_merge_with_capacity_priorities_is_the_median_formula() -> None:
    rng = np.random.default_rng(1)
    for _ in range(500):
        s = rng.uniform(0, 10, 2)
        cap = rng.uniform(1, 5, 2)
        r = rng.uniform(0, 12)
        q = general_node_flows(s, np.ones((2, 1)), cap, np.array([r]))[:, 0]
        p = cap / cap.sum()
        if s.sum() <= r:
            expected = s
        else:
            expected = np.array([_median(s[0], r - s[1], p[0] * r),
                                 _median(s[1], r - s[0], p[1] * r)])
        np.testing.assert_allclose(q, expected, rtol=1e-9, atol=1e-9)


def test_invariance_raising_a_supply_limited_demand_changes_nothing() -> None:
    # inflow 0 is supply-constrained (its share of the one outflow is binding)
    turning = np.array([[1.0, 0.0], [0.5, 0.5]])
    priority = np.array([2.0, 1.0])
    receiving = np.array([4.0, 10.0])
    base = general_node_flows(np.array([6.0, 2.0]), turning, priority, receiving)
    assert base[0, 0] < 6.0  # indeed supply-limited
    for more in (7.0, 12.0, 100.0):
        raised = general_node_flows(np.array([more, 2.0]), turning, priority, receiving)
        np.testing.assert_allclose(raised, base, rtol=1e-12)


def test_general_node_respects_demand_supply_and_fifo() -> None:
    rng = np.random.default_rng(2)
    for _ in range(300):
        n_in, n_out = rng.integers(1, 4), rng.integers(1, 4)
        s = rng.uniform(0, 10, n_in)
        turning = rng.dirichlet(np.ones(n_out), size=n_in)
        priority = rng.uniform(0.5, 3, n_in)
        r = rng.uniform(0, 10, n_out)
        q = general_node_flows(s, turning, priority, r)
        assert np.all(q <= s[:, None] * turning + 1e-9)  # no more than the demand per turn
        assert np.all(q.sum(axis=0) <= r + 1e-9)  # no more than the supply
        ratio = q / (s[:, None] * turning)  # FIFO: every turn of an inflow reduced alike
        np.testing.assert_allclose(ratio, ratio[:, :1] * np.ones((1, n_out)), rtol=1e-9)
        # maximal: an inflow is held back only by an outflow that is full
        for i in range(n_in):
            if q[i].sum() < s[i] - 1e-9:
                full = q.sum(axis=0) >= r - 1e-9
                assert np.any(full & (turning[i] > 0))
