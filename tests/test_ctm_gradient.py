"""The exact TTT gradient of the CTM loading (``transrl_sumo/ctm/gradient.py``), checked
against central finite differences of :func:`transrl_sumo.ctm.load` itself.

The loading is piecewise smooth (rational in its inputs through the occupancy shares, with
kinks at the min operators), so a central difference has an O(h^2) error on a smooth piece
and a larger one where a kink lies within h (the turn-capacity point has one within 1e-4 of
its first ratio: 4.5e-6 relative there at h = 1e-4, 1e-10 at h = 1e-5): with h = 1e-5
(ratios) or 1e-4 (vehicles) the gradient agrees to 1e-6 relative at every point here. At a
zero ratio or a zero demand the gradient is the right derivative: checked by a one-sided
difference with Richardson extrapolation, ``2 D(h/2) - D(h)``. A torch re-implementation
(``tests/ctm_torch_reference.py``) checks the adjoint against autograd to 1e-9.
"""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import pytest

from tests.conftest import TINY
from transrl_sumo.ctm import CTMConfig, CTMNetwork, build_ctm, load
from transrl_sumo.ctm.gradient import (
    count_gradient,
    default_checkpoint_every,
    departure_matrix,
    ttt_gradient,
)
from transrl_sumo.ctm.loading import departures_per_step
from transrl_sumo.demand import realise_demand
from transrl_sumo.scenario import resolve_scenario
from transrl_sumo.scenario.model import SignalTiming
from transrl_sumo.scenario.synthetic import synthetic_scenario as hand_scenario

# A diverge whose branch 'a' ends in a 600 veh/h bottleneck 'a2' that spills back through 'a'
# over the diverge (as in tests/test_ctm.py::test_fifo_at_a_blocked_diverge).
SPILLBACK = [("in", "n0", "n1", 500.0, 25.0, 2, 1800.0), ("a", "n1", "n2", 250.0, 25.0, 1, 1800.0),
             ("a2", "n2", "n4", 500.0, 25.0, 1, 600.0), ("b", "n1", "n3", 500.0, 25.0, 2, 1800.0),
             ("b2", "n3", "n4", 500.0, 25.0, 2, 1800.0),
             ("out", "n4", "n5", 500.0, 25.0, 3, 1800.0)]
SPILLBACK_PATHS = [["in", "a", "a2", "out"], ["in", "b", "b2", "out"]]
# A diverge and merge of two one-lane branches, 1500 veh/h in: free flow everywhere (unless a
# turn capacity is added).
DIVERGE = [("up", "a", "b", 2000.0, 25.0, 2, 1800.0), ("left", "b", "c", 1000.0, 25.0, 1, 1800.0),
           ("right", "b", "c", 1000.0, 25.0, 1, 1800.0), ("d", "c", "e", 500.0, 25.0, 2, 1800.0)]
DIVERGE_PATHS = [["up", "left", "d"], ["up", "right", "d"]]
SPLITS = np.array([[0.5, 0.5], [0.45, 0.55], [0.6, 0.4], [0.3, 0.7]])


@functools.cache
def _case(name: str) -> tuple[CTMNetwork, np.ndarray, list[np.ndarray]]:
    """(network, vehicles, ratios) of a named test point (ratios away from 0 and 1)."""
    if name == "free-flow":
        scenario = hand_scenario(DIVERGE, DIVERGE_PATHS, [1500.0] * 3, clearance=1800)
        return build_ctm(scenario), np.array([[125.0, 110.0, 90.0]]), [SPLITS[:3].copy()]
    if name == "turn-capacity":
        scenario = replace(hand_scenario(DIVERGE, DIVERGE_PATHS, [1500.0] * 3, clearance=1800),
                           movement_params={("up", "left"): 450.0})
        return build_ctm(scenario), np.array([[125.0, 110.0, 90.0]]), [SPLITS[:3].copy()]
    if name == "signal":  # the turn-capacity case with both turns through a signal, green
        # 25 s of 60 s (steps partly green), and a second signal where the branches merge
        base = replace(hand_scenario(DIVERGE, DIVERGE_PATHS, [1500.0] * 3, clearance=1800),
                       movement_params={("up", "left"): 450.0})
        green = SignalTiming(0.0, (25.0, 35.0), (1.0, 0.0))
        signals = {("up", "left"): green, ("up", "right"): green,
                   ("left", "d"): SignalTiming(12.0, (30.0, 20.0, 10.0), (0.0, 1.0, 0.5))}
        scenario = replace(base, network=replace(base.network, signals=signals))
        return build_ctm(scenario), np.array([[125.0, 110.0, 90.0]]), [SPLITS[:3].copy()]
    if name == "merge-weight":  # the branches merge into one lane, 'right' weighing 2 there
        links = [*DIVERGE[:3], ("d", "c", "e", 500.0, 25.0, 1, 1800.0)]
        scenario = replace(hand_scenario(links, DIVERGE_PATHS, [1500.0] * 3, clearance=1800),
                           movement_weights={("right", "d"): 2.0})
        return build_ctm(scenario), np.array([[125.0, 110.0, 90.0]]), [SPLITS[:3].copy()]
    if name == "spillback":
        scenario = hand_scenario(SPILLBACK, SPILLBACK_PATHS, [2400.0] * 4, clearance=3600)
        return build_ctm(scenario), np.array([[200.0, 180.0, 220.0, 150.0]]), [SPLITS.copy()]
    if name == "capacity-drop":  # the spillback case, 'a2' discharging 540 veh/h from a queue
        scenario = hand_scenario(SPILLBACK, SPILLBACK_PATHS, [2400.0] * 4, clearance=3600)
        params = dict(scenario.link_params)
        params["a2"] = replace(params["a2"], discharge_capacity=540.0)
        network = build_ctm(replace(scenario, link_params=params))
        return network, np.array([[200.0, 180.0, 220.0, 150.0]]), [SPLITS.copy()]
    rng = np.random.default_rng(3)
    if name == "tiny-crash":
        scenario = resolve_scenario(TINY)
        network = build_ctm(scenario, CTMConfig(incidents=("crash",)))
    else:  # a bundled network: corridor (two ODs, merges) or two-route
        scenario = resolve_scenario(name)
        network = build_ctm(scenario)
    vehicles = realise_demand(scenario, 0.0, None).counts.astype(float)
    ratios = [rng.dirichlet(np.full(od.n_paths, 3.0), size=scenario.timing.intervals)
              for od in scenario.ods]
    return network, vehicles, ratios


def _ttt(network, vehicles, ratios) -> float:
    return load(network, vehicles, ratios).ttt


def _shifted(ratios: list[np.ndarray], od: int, i: int, p: int, h: float) -> list[np.ndarray]:
    out = [r.copy() for r in ratios]
    out[od][i, p] += h
    return out


def _shifted_vehicles(vehicles: np.ndarray, od: int, i: int, h: float) -> np.ndarray:
    out = vehicles.copy()
    out[od, i] += h
    return out


@pytest.mark.parametrize("name", ["free-flow", "turn-capacity", "merge-weight", "signal",
                                  "spillback", "capacity-drop", "tiny-crash", "two-route",
                                  "corridor"])
def test_forward_equals_the_loading(name: str) -> None:
    network, vehicles, ratios = _case(name)
    expected = load(network, vehicles, ratios).ttt
    assert ttt_gradient(network, vehicles, ratios).ttt == pytest.approx(expected, rel=1e-9,
                                                                        abs=1e-9)


def test_free_flow_gradient_is_the_path_travel_time() -> None:
    """No queue: every vehicle takes its free-flow time in the CTM, 2000 / 25 + 1000 / 25 +
    500 / 25 = 140 s on either path (one cell per 5-s step), so dTTT / d vehicles = 140 s and
    dTTT / d ratio = 140 s x the interval's vehicles."""
    network, vehicles, ratios = _case("free-flow")
    gradient = ttt_gradient(network, vehicles, ratios)
    np.testing.assert_allclose(gradient.vehicles, 140.0, rtol=1e-12)
    np.testing.assert_allclose(gradient.ratios[0], 140.0 * vehicles[0][:, None] * np.ones((1, 2)),
                               rtol=1e-12)


def test_the_spillback_case_spills_back_over_the_diverge() -> None:
    """At the test point, the queue of 'a2' (600 veh/h = 0.833 veh per 5-s step) fills 'a'
    and holds back 'b' at the diverge (FIFO): in 150-310 s both branches enter at the same
    rate, falling towards 0.833 veh per step, although the 50:50 demand is 1.667 each and 'b'
    has two free lanes."""
    network, vehicles, ratios = _case("spillback")
    result = load(network, vehicles, ratios)
    a, b = network.link_ids.index("a"), network.link_ids.index("b")
    flow_a, flow_b = np.diff(result.entered[:, a]), np.diff(result.entered[:, b])
    window = slice(30, 62)
    assert flow_a[window].max() < 1.2 and flow_a[61] == pytest.approx(600 / 3600 * 5, rel=2e-3)
    np.testing.assert_allclose(flow_b[window], flow_a[window], rtol=1e-9)


@pytest.mark.parametrize("name", ["free-flow", "turn-capacity", "merge-weight", "signal",
                                  "spillback", "tiny-crash", "corridor"])
def test_gradient_equals_central_differences(name: str) -> None:
    network, vehicles, ratios = _case(name)
    gradient = ttt_gradient(network, vehicles, ratios)
    h = 1e-5
    for od in range(len(ratios)):
        intervals, n_paths = ratios[od].shape
        for i in range(0, intervals, max(1, intervals // 3)):
            for p in range(n_paths):
                fd = (_ttt(network, vehicles, _shifted(ratios, od, i, p, h))
                      - _ttt(network, vehicles, _shifted(ratios, od, i, p, -h))) / (2 * h)
                assert gradient.ratios[od][i, p] == pytest.approx(fd, rel=1e-6), (od, i, p)
            fd = (_ttt(network, _shifted_vehicles(vehicles, od, i, 1e-4), ratios)
                  - _ttt(network, _shifted_vehicles(vehicles, od, i, -1e-4), ratios)) / 2e-4
            assert gradient.vehicles[od, i] == pytest.approx(fd, rel=1e-6), (od, i)


def test_the_capacity_drop_binds_in_its_case() -> None:
    """With the drop, 'a2' is entered at 540 veh/h (0.75 veh per step) while 'a' is queued, so
    the TTT is higher than without it."""
    network, vehicles, ratios = _case("capacity-drop")
    result = load(network, vehicles, ratios)
    a2 = network.link_ids.index("a2")
    np.testing.assert_allclose(np.diff(result.entered[:, a2])[60:120], 540 / 3600 * 5,
                               rtol=1e-9)
    plain = load(*_case("spillback"))
    assert result.ttt > plain.ttt + 1000.0


def test_with_a_capacity_drop_the_gradient_is_a_one_sided_derivative() -> None:
    """The drop switches on when an upstream cell exceeds critical occupancy: a jump, not a
    kink, and the queue holds the last cell of 'a' at that threshold, so the point lies on
    switches. The loading then has a jump at the point for ratio (0, 0) (the right difference
    grows as 1 / h: TTT jumps by 389 veh·s) and a kink for ratio (3, 0); the gradient is the
    derivative of the piece the kernel's branches pick: it equals a one-sided difference
    (h = 1e-7) there, and the central one where the point is inside a piece (ratio (1, 1))."""
    network, vehicles, ratios = _case("capacity-drop")
    gradient = ttt_gradient(network, vehicles, ratios)
    base = _ttt(network, vehicles, ratios)
    h = 1e-7
    sides = {}
    for i, p in [(0, 0), (1, 1), (3, 0)]:
        right = (_ttt(network, vehicles, _shifted(ratios, 0, i, p, h)) - base) / h
        left = (base - _ttt(network, vehicles, _shifted(ratios, 0, i, p, -h))) / h
        sides[i, p] = (left, right)
        g = gradient.ratios[0][i, p]
        assert min(abs(g - left), abs(g - right)) < 1e-6 * abs(g), (i, p, g, left, right)
    left, right = sides[0, 0]
    assert (right - left) * h == pytest.approx(389.0, rel=0.02)  # the jump, veh·s
    left, right = sides[3, 0]
    assert right - left == pytest.approx(965.0, rel=0.01)  # the kink, veh·s per unit ratio


def test_at_a_zero_ratio_and_a_zero_demand_the_gradient_is_the_right_derivative() -> None:
    """Spillback case with interval 2 all on path 0 and no demand in interval 3: the gradient
    of the unused path's ratio and of the empty interval's vehicles is that of the first
    vehicles put there (right derivative), not 0."""
    network, _, _ = _case("spillback")
    vehicles = np.array([[200.0, 180.0, 220.0, 0.0]])
    ratios = [SPLITS.copy()]
    ratios[0][2] = [1.0, 0.0]
    gradient = ttt_gradient(network, vehicles, ratios)
    base = _ttt(network, vehicles, ratios)

    def richardson(f, h: float) -> float:
        d1, d2 = (f(h) - base) / h, (f(h / 2) - base) / (h / 2)
        return 2 * d2 - d1

    right = richardson(lambda h: _ttt(network, vehicles, _shifted(ratios, 0, 2, 1, h)), 1e-4)
    assert gradient.ratios[0][2, 1] > 1e5
    assert gradient.ratios[0][2, 1] == pytest.approx(right, rel=1e-7)
    right = richardson(lambda h: _ttt(network, _shifted_vehicles(vehicles, 0, 3, h), ratios),
                       1e-3)
    assert gradient.vehicles[0, 3] > 0
    assert gradient.vehicles[0, 3] == pytest.approx(right, rel=1e-7)


def test_checkpoint_interval_does_not_change_the_gradient() -> None:
    """K = 1 (every state stored), K = 7, 31 and K = all steps (one segment) give the same
    bits."""
    network, vehicles, ratios = _case("spillback")
    every = ttt_gradient(network, vehicles, ratios, checkpoint_every=1)
    default = ttt_gradient(network, vehicles, ratios)
    assert default.checkpoint_every == 1  # 961 states of a few dozen slots: far below 1 GiB
    assert default_checkpoint_every(960, 36) == 1
    assert default_checkpoint_every(960, 2**20) == 31  # 7.5 GiB of states: ceil(sqrt(960))
    for k in (7, 31, 10**6):
        other = ttt_gradient(network, vehicles, ratios, checkpoint_every=k)
        assert other.ttt == every.ttt
        np.testing.assert_array_equal(other.departures, every.departures)
    np.testing.assert_array_equal(default.departures, every.departures)
    with pytest.raises(ValueError, match="checkpoint_every must be at least 1, got 0"):
        ttt_gradient(network, vehicles, ratios, checkpoint_every=0)


@pytest.mark.parametrize("name", ["spillback", "tiny-crash", "corridor"])
def test_paths_not_wanted_leave_the_other_derivatives_unchanged(name: str) -> None:
    """A path without departures that is not ``wanted`` is left out of both passes: every other
    derivative is unchanged (to rounding) and its own reads 0 (the full pass gives it one)."""
    network, vehicles, ratios = _case(name)
    ratios = [r.copy() for r in ratios]
    od = max(i for i, r in enumerate(ratios) if r.shape[1] > 1)
    ratios[od][:, -1] = 0.0  # the OD's last path unused: no departures
    ratios[od] /= ratios[od].sum(axis=1, keepdims=True)
    dropped = np.flatnonzero((network.path_od == od)
                             & (network.path_index == ratios[od].shape[1] - 1))
    wanted = np.ones(network.n_paths, dtype=bool)
    wanted[dropped] = False
    wanted[0] = False  # not wanted but with departures: kept, its derivatives exact
    full = ttt_gradient(network, vehicles, ratios)
    part = ttt_gradient(network, vehicles, ratios, wanted=wanted)
    assert part.ttt == full.ttt
    keep = np.setdiff1d(np.arange(network.n_paths), dropped)
    np.testing.assert_allclose(part.departures[:, keep], full.departures[:, keep],
                               rtol=1e-12, atol=1e-9)
    assert np.all(part.departures[:, dropped] == 0.0)
    assert np.abs(full.departures[:, dropped]).max() > 1.0  # s per vehicle: not trivially 0
    assert np.all(part.ratios[od][:, -1] == 0.0) and np.abs(full.ratios[od][:, -1]).max() > 0
    with pytest.raises(ValueError, match="wanted must have shape"):
        ttt_gradient(network, vehicles, ratios, wanted=wanted[:-1])


def test_departure_matrix_is_the_map_of_departures_per_step() -> None:
    network, vehicles, ratios = _case("tiny-crash")
    departures = departures_per_step(network, vehicles, ratios)
    matrix = departure_matrix(network)
    for g in range(network.n_paths):
        od, p = network.path_od[g], network.path_index[g]
        np.testing.assert_allclose(departures[:, g], matrix @ (vehicles[od] * ratios[od][:, p]),
                                   rtol=1e-12, atol=1e-12)


def test_the_merge_weight_binds_in_its_case() -> None:
    """At the test point the merge is weight-limited: 'd' (one lane, 1800 veh/h = 2.5 veh per
    5-s step) takes left + 2 x right = 2.5 per step for many steps while both branches queue,
    so it passes less than 2.5; without the weight TTT is lower."""
    network, vehicles, ratios = _case("merge-weight")
    result = load(network, vehicles, ratios)
    left, right = (np.diff(result.exited[:, network.link_ids.index(x)]) for x in ("left", "right"))
    binding = np.isclose(left + 2.0 * right, 2.5, rtol=1e-9) & (right > 0.1)
    assert binding.sum() >= 20
    assert np.all(left[binding] + right[binding] < 2.5 - 0.1)
    plain = build_ctm(replace(network.scenario, movement_weights={}))
    assert load(plain, vehicles, ratios).ttt < result.ttt - 1000.0


@pytest.mark.parametrize("name", ["turn-capacity", "merge-weight", "signal", "spillback",
                                  "tiny-crash"])
def test_adjoint_equals_autograd_of_the_torch_reference(name: str) -> None:
    """The step-by-step torch re-implementation (``tests/ctm_torch_reference.py``) has the
    loading's TTT to 1e-9, and its autograd gradient equals the compiled adjoint to 1e-9.
    (It is slow: "free-flow" and "two-route" pass too, in 30 s and 65 s on a contended
    machine, and are left out of the suite.)"""
    from tests.ctm_torch_reference import ttt_torch

    network, vehicles, ratios = _case(name)
    ttt, v, r = ttt_torch(network, vehicles, ratios)
    assert float(ttt) == pytest.approx(load(network, vehicles, ratios).ttt, rel=1e-9)
    ttt.backward()
    gradient = ttt_gradient(network, vehicles, ratios)
    np.testing.assert_allclose(gradient.vehicles, v.grad.numpy(), rtol=1e-9)
    for od in range(len(ratios)):
        scale = np.abs(gradient.ratios[od]).max()
        np.testing.assert_allclose(gradient.ratios[od], r[od].grad.numpy(), rtol=1e-9,
                                   atol=1e-9 * scale)


# --- gradients of link counts -----------------------------------------------------------------


def _count_weights(network: CTMNetwork, window: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random weights on the counts entered / exited over windows of ``window`` steps of every
    road link (weight +w at the window's end row, -w at its start row)."""
    from transrl_sumo.ctm.network import cutoff_steps

    rows = cutoff_steps(network.scenario.timing, network.config.dt) + 1
    columns = len(network.arrays.links.first_cell)
    rng = np.random.default_rng(seed)
    entered, exited = np.zeros((rows, columns)), np.zeros((rows, columns))
    for weights in (entered, exited):
        for link in range(network.n_links):
            for r0 in range(0, rows - window, window):
                w = rng.normal()
                weights[r0 + window, link] += w
                weights[r0, link] -= w
    return entered, exited


def _weighted_counts(network, vehicles, ratios, entered_w, exited_w) -> float:
    result = load(network, vehicles, ratios)
    pad = len(entered_w) - len(result.entered)  # rows after the network emptied: the last ones
    entered = np.vstack([result.entered, np.repeat(result.entered[-1:], pad, axis=0)])
    exited = np.vstack([result.exited, np.repeat(result.exited[-1:], pad, axis=0)])
    return float((entered_w * entered).sum() + (exited_w * exited).sum())


@pytest.mark.parametrize("name", ["spillback", "turn-capacity", "tiny-crash", "corridor"])
def test_count_gradient_equals_central_differences(name: str) -> None:
    """J = weighted counts entered and exited per 60-step window on every link; the queue of
    the spillback case crosses the diverge, so its counts depend on the other branch's
    ratios."""
    network, vehicles, ratios = _case(name)
    entered_w, exited_w = _count_weights(network, 60, seed=1)
    gradient = count_gradient(network, vehicles, ratios, entered_w, exited_w)
    scale = 1.0
    errors = []
    for od in range(len(ratios)):
        intervals, n_paths = ratios[od].shape
        for i in range(0, intervals, max(1, intervals // 3)):
            for p in range(n_paths):
                plus = _weighted_counts(network, vehicles, _shifted(ratios, od, i, p, 1e-5),
                                        entered_w, exited_w)
                minus = _weighted_counts(network, vehicles, _shifted(ratios, od, i, p, -1e-5),
                                         entered_w, exited_w)
                fd = (plus - minus) / 2e-5
                errors.append(abs(fd - gradient.ratios[od][i, p]))
                scale = max(scale, abs(fd))
            plus = _weighted_counts(network, _shifted_vehicles(vehicles, od, i, 1e-4), ratios,
                                    entered_w, exited_w)
            minus = _weighted_counts(network, _shifted_vehicles(vehicles, od, i, -1e-4), ratios,
                                     entered_w, exited_w)
            fd = (plus - minus) / 2e-4
            errors.append(abs(fd - gradient.vehicles[od, i]))
            scale = max(scale, abs(fd))
    assert max(errors) / scale < 1e-6


def test_count_gradient_of_total_entries_is_conservation() -> None:
    """Every vehicle of path 'left' enters 'left' once, none of the other path does: the total
    entered on 'left' is sum_i vehicles_i x ratio_i(left), so its derivative with respect to
    ratio_i(left) is vehicles_i, to ratio_i(right) 0, to vehicles_i the ratio; counted within
    the cut-off whatever the congestion (the turn-capacity case queues at the diverge)."""
    from transrl_sumo.ctm.network import cutoff_steps

    for name in ("free-flow", "turn-capacity"):
        network, vehicles, ratios = _case(name)
        rows = cutoff_steps(network.scenario.timing, network.config.dt) + 1
        weights = np.zeros((rows, len(network.arrays.links.first_cell)))
        weights[-1, network.link_ids.index("left")] = 1.0
        gradient = count_gradient(network, vehicles, ratios, entered_weights=weights)
        np.testing.assert_allclose(gradient.ratios[0][:, 0], vehicles[0], rtol=1e-9)
        np.testing.assert_allclose(gradient.ratios[0][:, 1], 0.0, atol=1e-9)
        np.testing.assert_allclose(gradient.vehicles[0], ratios[0][:, 0], rtol=1e-9)
    with pytest.raises(ValueError, match="exited_weights must have shape"):
        count_gradient(network, vehicles, ratios, exited_weights=np.zeros((3, 3)))
