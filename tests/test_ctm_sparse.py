"""The sparse (cell, path) state and the short-link rule of the CTM (every test checks numbers).

The sparse kernel must give exactly what the dense ``n[cell, path]`` kernel it replaced gives
(``tests/ctm_dense_reference.py`` keeps that kernel verbatim); a link shorter than v dt is one
cell of length v dt (``transrl_sumo/ctm/network.py``): vehicles are conserved, FIFO holds, and
its free-flow time is dt.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from tests.conftest import TINY, corridor_as_recorded
from tests.ctm_dense_reference import load_dense
from transrl_sumo.ctm import CTMConfig, CTMResult, build_ctm, load
from transrl_sumo.ctm.loading import departures_per_step, only_paths_with_demand
from transrl_sumo.demand import realise_demand
from transrl_sumo.dta.costs import link_travel_times
from transrl_sumo.dta.ctm_loader import CTMLoader
from transrl_sumo.scenario import resolve_scenario
from transrl_sumo.scenario.synthetic import synthetic_scenario as hand_scenario


def _assert_same(sparse: CTMResult, dense: CTMResult) -> None:
    """Bit for bit: TTT and every output array."""
    assert sparse.ttt == dense.ttt
    for name in ("times", "entered", "exited", "departed", "arrived", "occupancy"):
        a, b = getattr(sparse, name), getattr(dense, name)
        assert (a is None and b is None) or np.array_equal(a, b), name


def _random_ratios(scenario, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.dirichlet(np.ones(od.n_paths), size=scenario.timing.intervals)
            for od in scenario.ods]


@functools.cache
def _bundled(name: str):
    """A bundled network; the corridor as the dense kernel can run it (no movements)."""
    if name == "corridor":
        return corridor_as_recorded()
    return resolve_scenario(TINY if name == "tiny" else name)


@pytest.mark.parametrize("name, config", [
    ("tiny", CTMConfig(incidents=("crash",))),
    ("two-route", CTMConfig(mismatch=(0.1, 0.2), mismatch_seed=4)),
    ("corridor", CTMConfig()),
    ("corridor", CTMConfig(dt=2.0, mismatch=(0.1, 0.2), mismatch_seed=2)),
])
def test_sparse_state_equals_the_dense_one_on_the_bundled_networks(name, config) -> None:
    scenario = _bundled(name)
    network = build_ctm(scenario, config)
    vehicles = realise_demand(scenario, 0.3, 5).counts
    ratios = _random_ratios(scenario, 9)
    # one path without demand: its slots are dropped from the loading, nothing else changes
    ratios[0][:, 1] += ratios[0][:, 0]
    ratios[0][:, 0] = 0.0
    _assert_same(load(network, vehicles, ratios, record_cells=True),
                 load_dense(network, vehicles, ratios, record_cells=True))


def test_slots_are_the_cells_each_path_uses() -> None:
    """two-route: each path's slots are its origin queue plus the cells of its links; the
    dense state had cells x paths values."""
    scenario = _bundled("two-route")
    network = build_ctm(scenario)
    first, last = network.arrays.links.first_cell, network.arrays.links.last_cell
    per_path = [1 + sum(int(last[e] - first[e] + 1) for e in links[1:])
                for links in network.path_links]
    assert network.n_slots == sum(per_path)
    assert network.n_slots < network.n_cells * network.n_paths
    slots = network.arrays.slots
    for p in range(network.n_paths):
        assert (slots.path == p).sum() == per_path[p]
    # paths without demand lose their slots for the loading
    kept = only_paths_with_demand(network.arrays, np.array([True, False]))
    assert len(kept.slots.path) == per_path[0] and (kept.slots.path == 0).all()


# --- short links ------------------------------------------------------------------------------
# 'up' 500 m and 'down' 250 m at 25 m/s are exactly 4 and 2 cells of v dt = 125 m at dt = 5 s;
# 's' is 50 m: 2 s of free flow, shorter than one step.
SHORT = [("up", "a", "b", 500.0, 25.0, 1, 1800.0), ("s", "b", "c", 50.0, 25.0, 1, 1800.0),
         ("down", "c", "d", 250.0, 25.0, 1, 1800.0)]


def test_a_short_link_is_one_cell_of_one_step() -> None:
    """Free flow, 360 veh/h: every cell has send ratio 1, so a vehicle crosses one cell per
    step: 4 + 1 + 2 cells = 35 s from departure to arrival (the true free-flow time is
    20 + 2 + 10 = 32 s: the rule adds dt - 50 / 25 = 3 s). TTT = 35 s x 30 vehicles."""
    scenario = hand_scenario(SHORT, [["up", "s", "down"]], [360.0, 0.0], clearance=600)
    network = build_ctm(scenario, CTMConfig(dt=5.0))
    assert network.short_links == ("s",)
    s = network.link_ids.index("s")
    assert network.link_free_flow_time[s] == 5.0
    cells = network.arrays.cells
    c = network.arrays.links.first_cell[s]
    assert cells.send[c] == 1.0 and cells.storage[c] == pytest.approx(125.0 / 7.5)
    vehicles = np.array([[30.0, 0.0]])
    result = load(network, vehicles, [np.ones((2, 1))])
    assert result.arrived[-1].sum() == pytest.approx(30.0, abs=1e-12)
    assert result.ttt == pytest.approx(35.0 * 30.0, rel=1e-12)
    loading = CTMLoader(scenario, CTMConfig(dt=5.0)).load(vehicles, [np.ones((2, 1))])
    tau = link_travel_times(loading)
    np.testing.assert_allclose(tau[10:50, s], 5.0, atol=1e-6)  # entries during 50-250 s


# A diverge right after the short link 's' (40 m): branch 'a' ends in a 600 veh/h bottleneck
# that spills back through 'a' and 's' onto 'in'; branch 'b' is free.
DIVERGE = [("in", "n0", "n1", 500.0, 25.0, 2, 1800.0), ("s", "n1", "n2", 40.0, 25.0, 2, 1800.0),
           ("a", "n2", "n3", 250.0, 25.0, 1, 1800.0), ("a2", "n3", "n5", 500.0, 25.0, 1, 600.0),
           ("b", "n2", "n4", 500.0, 25.0, 2, 1800.0), ("b2", "n4", "n5", 500.0, 25.0, 2, 1800.0),
           ("out", "n5", "n6", 500.0, 25.0, 3, 1800.0)]


def test_a_short_link_conserves_vehicles_and_keeps_fifo_at_a_blocked_diverge() -> None:
    """Conservation to 1e-9 at every step (per path too), and FIFO: once 'a' is full, what
    leaves the short link towards each branch keeps the arriving 50:50 mix, so flow to 'b' is
    throttled to the flow to 'a'. The dense kernel gives the same numbers."""
    paths = [["in", "s", "a", "a2", "out"], ["in", "s", "b", "b2", "out"]]
    scenario = hand_scenario(DIVERGE, paths, [2400.0] * 4, clearance=7200)
    network = build_ctm(scenario, CTMConfig(dt=5.0))
    assert network.short_links == ("s",)
    vehicles = np.array([[200.0] * 4])
    ratios = [np.full((4, 2), 0.5)]
    result = load(network, vehicles, ratios, record_cells=True)
    np.testing.assert_allclose(result.departed - result.arrived.sum(axis=1),
                               result.occupancy.sum(axis=1), atol=1e-9)
    np.testing.assert_allclose(result.arrived[-1], [400.0, 400.0], atol=1e-9)
    a, b = network.link_ids.index("a"), network.link_ids.index("b")
    flow_a, flow_b = np.diff(result.entered[:, a]), np.diff(result.entered[:, b])
    late = slice(120, 200)  # 600-1000 s: the queue from a2 has reached the diverge
    assert flow_a[late].mean() < 0.9 * 2400 / 3600 * 5 / 2  # a is throttled
    np.testing.assert_allclose(flow_b[late], flow_a[late], rtol=1e-6)  # ... and so is b
    s = network.link_ids.index("s")
    np.testing.assert_array_less(np.diff(result.exited[:, s]), 2 * 1800 / 3600 * 5 + 1e-9)
    _assert_same(result, load_dense(network, vehicles, ratios, record_cells=True))


def test_departures_per_step_feed_only_paths_with_demand() -> None:
    """The compaction keys on departures: a path with a zero ratio has no departure."""
    scenario = hand_scenario(DIVERGE, [["in", "s", "a", "a2", "out"],
                                       ["in", "s", "b", "b2", "out"]], [1000.0] * 2)
    network = build_ctm(scenario)
    departures = departures_per_step(network, np.array([[80.0, 80.0]]),
                                     [np.array([[1.0, 0.0], [1.0, 0.0]])])
    assert departures[:, 0].sum() == pytest.approx(160.0) and not departures[:, 1].any()
