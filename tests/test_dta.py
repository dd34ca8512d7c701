"""DTA solvers: closed-form UE and SO on a two-route network, and the bundled two-route."""

from __future__ import annotations

import numpy as np
import pytest

from transrl_sumo.ctm import CTMConfig
from transrl_sumo.dta import CTMLoader, SolverConfig, solve
from transrl_sumo.dta.costs import inverse_curve, link_travel_times
from transrl_sumo.scenario import resolve_scenario
from transrl_sumo.scenario.synthetic import (
    ANALYTIC_TTT_SO,
    ANALYTIC_TTT_UE,
    analytic_two_route,
)

LAMBDA, MU1, DELTA, H, T = 3000 / 3600, 1800 / 3600, 200.0, 1800.0, 300.0
T1 = (500 + 1500 + 500 + 500) / 25.0  # 120 s


def _analytic():
    scenario = analytic_two_route()
    vehicles = np.array([[LAMBDA * T] * 6 + [0.0] * 2])
    return scenario, vehicles


def test_closed_form_two_route_ue_and_so() -> None:
    """lambda = 3000 veh/h for H = 1800 s; route 1 free-flow T1 = 120 s with a bottleneck
    mu1 = 1800 veh/h; route 2 uncongested, T2 = T1 + Delta, Delta = 280 - 80 = 200 s.

    SO with route 1 fed at exactly mu1 (ratio 0.6 in every interval):
        1500 T1 + (lambda - mu1) H Delta = 180 000 + 120 000 = 300 000 veh·s;
    the true SO (per-interval ratios) lets a short queue form in the last interval (ratio 0.7
    there): 299 375 veh·s (derived in ``transrl_sumo/scenario/synthetic.py``; the gradient
    solver reaches it, ``tests/test_so_gradient.py``). MSA's approximate marginal cost stops
    at the 0.6 split, within 1 % of both.
    UE: everybody takes route 1 until its queue delay reaches Delta, at
    t* = Delta mu1 / (lambda - mu1) = 300 s (the end of interval 0), then 0.6 keeps the delay at
    Delta: interval 0 averages a delay of Delta / 2 over lambda T vehicles, later vehicles all
    cost T1 + Delta:
        TTT_UE = 1500 T1 + lambda T Delta / 2 + lambda (H - T) Delta
               = 180 000 + 25 000 + 250 000 = 455 000 veh·s.
    Route 2 is first used in interval 0 (SO) and interval 1 (UE)."""
    scenario, vehicles = _analytic()
    loader = CTMLoader(scenario, CTMConfig(dt=5.0))
    so = solve(loader, vehicles, SolverConfig(method="so", max_iterations=150))
    ue = solve(loader, vehicles, SolverConfig(method="due", max_iterations=150))
    capacity_split = 1500 * T1 + (LAMBDA - MU1) * H * DELTA
    a = MU1 * (DELTA / T - 0.5)  # the last interval's queue growth, veh/s
    last = (DELTA * (1 - (MU1 + a) / LAMBDA) * LAMBDA * T + T**2 * a / 2
            + T**2 * a**2 / (2 * MU1))
    ttt_so = capacity_split - (LAMBDA - MU1) * T * DELTA + last
    ttt_ue = 1500 * T1 + LAMBDA * T * DELTA / 2 + LAMBDA * (H - T) * DELTA
    assert capacity_split == pytest.approx(300_000.0)
    assert (ttt_so, ttt_ue) == (pytest.approx(ANALYTIC_TTT_SO), ANALYTIC_TTT_UE)
    assert so.ttt == pytest.approx(ttt_so, rel=0.01)
    assert ue.ttt == pytest.approx(ttt_ue, rel=0.01)

    def switch(ratios: np.ndarray) -> int:
        return int(np.flatnonzero(ratios[:6, 1] > 0.02)[0])

    assert abs(switch(so.ratios[0]) - 0) <= 1
    assert abs(switch(ue.ratios[0]) - 1) <= 1
    np.testing.assert_allclose(so.ratios[0][1:6, 0], MU1 / LAMBDA, atol=0.05)
    np.testing.assert_allclose(ue.ratios[0][1:6, 0], MU1 / LAMBDA, atol=0.05)
    # MSA bookkeeping: deterministic, gaps recorded, the best iterate returned
    again = solve(loader, vehicles, SolverConfig(method="so", max_iterations=150))
    assert again.ttt == so.ttt and len(again.history) == len(so.history)
    assert so.ttt == min(h.ttt for h in so.history)


def test_solver_stops_on_iteration_and_gap_limits() -> None:
    scenario, vehicles = _analytic()
    loader = CTMLoader(scenario, CTMConfig(dt=5.0))
    three = solve(loader, vehicles, SolverConfig(method="due", max_iterations=3))
    assert len(three.history) == 3 and not three.converged
    loose = solve(loader, vehicles, SolverConfig(method="due", max_iterations=100,
                                                 gap_tolerance=0.05))
    assert loose.converged and loose.history[-1].gap <= 0.05
    # iteration 0 is all-or-nothing on free-flow times: everybody in the route-1 point queue
    all_on_route_1 = 1500 * T1 + LAMBDA * H**2 * (LAMBDA / MU1 - 1) / 2
    assert three.history[0].ttt == pytest.approx(all_on_route_1, rel=0.02)


def test_so_beats_due_on_bundled_two_route() -> None:
    scenario = resolve_scenario("two-route")
    loader = CTMLoader(scenario)
    from transrl_sumo.demand import realise_demand

    vehicles = realise_demand(scenario, 0.0, None).counts
    so = solve(loader, vehicles, SolverConfig(method="so", max_iterations=60))
    ue = solve(loader, vehicles, SolverConfig(method="due", max_iterations=60))
    assert so.ttt < 0.9 * ue.ttt


def test_inverse_curve_by_hand() -> None:
    times = np.array([0.0, 10.0, 20.0, 30.0])
    curve = np.array([0.0, 2.0, 2.0, 6.0])
    np.testing.assert_allclose(inverse_curve(times, curve, np.array([1.0, 2.0, 4.0, 9.0])),
                               [5.0, 10.0, 25.0, 30.0])


def test_link_travel_times_equal_inverse_curve_link_by_link() -> None:
    """The compiled pass over all links gives, bit for bit, ``max(D^-1(A(t) - 1e-9) - t, fft)``
    link by link (flat stretches, an empty link, a link whose last vehicles never leave)."""
    from types import SimpleNamespace

    times = np.array([0.0, 5.0, 10.0, 15.0, 20.0])
    entered = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 1.0], [2.0, 0.0, 3.0], [3.5, 0.0, 3.0],
                        [4.0, 0.0, 3.0]])
    exited = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.5], [2.0, 0.0, 0.5],
                       [4.0, 0.0, 0.5]])
    fft = np.array([4.0, 7.0, 1.0])
    loading = SimpleNamespace(times=times, entered=entered, exited=exited, free_flow_time=fft)
    tau = link_travel_times(loading)
    for link in range(3):
        expected = np.maximum(inverse_curve(times, exited[:, link], entered[:, link] - 1e-9)
                              - times, fft[link])
        assert np.array_equal(tau[:, link], expected)
    # by hand, entry at 5 s: the 2nd vehicle leaves at 15 s; empty link: fft; the 1st vehicle
    # of link 2 never leaves: charged up to the end (20 s)
    np.testing.assert_allclose(tau[1], [10.0, 7.0, 15.0])
