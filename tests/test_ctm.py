"""Analytic verification of the path-based CTM (UXsim style: every test checks numbers)."""

from __future__ import annotations

import dataclasses
import functools
import hashlib

import numpy as np
import pytest

from tests.conftest import TINY, corridor_as_recorded, tiny_toml
from tests.ctm_dense_reference import dense_turn_out
from transrl_sumo.ctm import CTMConfig, CTMNetwork, CTMResult, build_ctm, load
from transrl_sumo.ctm.fundamental import mismatch_factors
from transrl_sumo.ctm.network import MAX_LOADING_BYTES, check_network_memory
from transrl_sumo.demand import realise_demand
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
    first, last = network.arrays.links.first_cell[up], network.arrays.links.last_cell[up]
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


def test_a_backward_wave_faster_than_free_flow_sets_the_cell_length() -> None:
    """v = 5 m/s, Q = 1800 veh/h/lane, kj = 133.3 veh/km/lane: kc = 100 veh/km/lane and
    w = Q / (kj - kc) = 15 m/s > v (a slow urban link). The CFL condition then needs cells of
    w dt = 75 m (3 free-flow steps: 1/3 of a cell may leave per step), which the model uses
    instead of refusing the link. Checks: cell lengths; the queue tail's shockwave
    (mu - lambda) / (k2 - k1) = -3.0 m/s; TTT against the point queue (free flow 607 500 +
    delay 151 875 veh·s) within 5 %: a cell 3 free-flow steps long smooths the platoons on
    their way to the bottleneck (measured -3.9 % at dt = 5 s, -1.7 % at dt = 1 s)."""
    slow = [(i, a, b, length, 5.0, lanes, cap) for (i, a, b, length, _, lanes, cap) in BOTTLENECK]
    scenario = hand_scenario(slow, [["up", "bn", "down"]], [2700.0] * 3 + [0.0] * 3)
    network = build_ctm(scenario, CTMConfig(dt=5.0))
    up = network.link_ids.index("up")
    fd = network.link_fd[up]
    assert (fd.v, fd.w) == (5.0, pytest.approx(15.0))
    links = network.arrays.links
    assert [links.last_cell[network.link_ids.index(i)] - links.first_cell[network.link_ids.index(i)]
            + 1 for i in ("up", "bn", "down")] == [40, 13, 6]  # floor(length / 75 m)
    send, recv = network.arrays.cells.send, network.arrays.cells.recv
    assert send[links.first_cell[up]] == pytest.approx(1 / 3)
    assert recv[links.first_cell[up]] == pytest.approx(1.0)
    result = load(network, np.array([[2700.0 * 300 / 3600] * 3 + [0.0] * 3]),
                  [np.ones((6, 1))], record_cells=True)
    assert result.departed[-1] == pytest.approx(675.0)
    assert result.ttt == pytest.approx(LAMBDA * H * 4500.0 / 5.0
                                       + LAMBDA * H**2 * (LAMBDA / MU - 1) / 2, rel=0.05)
    first, last = links.first_cell[up], links.last_cell[up]
    density = result.occupancy[:, first:last + 1] / 75.0  # veh/m
    kj = 2 * JAM / 1000
    k1, k2 = LAMBDA / 5.0, kj - MU / 15.0
    times, tails = [], []
    for step in range(len(density)):
        congested = np.flatnonzero(density[step] > (k1 + k2) / 2)
        if len(congested) and 700.0 <= step * 5.0 <= 1100.0:
            times.append(step * 5.0)
            tails.append(congested[0] * 75.0)
    assert (MU - LAMBDA) / (k2 - k1) == pytest.approx(-3.0)
    assert np.polyfit(times, tails, 1)[0] == pytest.approx(-3.0, rel=0.05)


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


def test_a_slow_street_keeps_a_diagram_that_exists_also_under_a_mismatch() -> None:
    """A 10 km/h living street (2.78 m/s limit, model speed 2.03 m/s) of the local road type:
    its default capacity is Newell's v / (v tau + 1 / kj) = 766.7 veh/h/lane, not the type's
    1550 (kc = 1550 / 2.03 = 212 veh/km would exceed kj = 133.3); a mismatch that slows and
    widens it keeps its critical density at most the unperturbed one (it is above kj / 2),
    so every draw still builds. The corridor's and two-route's links are never capped."""
    from transrl_sumo.ctm.fundamental import newell_capacity
    from transrl_sumo.ctm.network import link_fundamental_diagram

    links = [("st", "a", "b", 300.0, 2.78, 1, 0.0), ("out", "b", "c", 300.0, 13.89, 1, 0.0)]
    base = hand_scenario(links, [["st", "out"]], [300.0])
    scenario = dataclasses.replace(base, link_params={})  # the road type's defaults
    fd = link_fundamental_diagram(scenario, "st")
    assert fd.capacity * 3600 == pytest.approx(newell_capacity(2.03, 133.3)) == pytest.approx(
        766.7, abs=0.1)
    assert fd.critical_density < fd.jam_density
    for seed in range(10):
        network = build_ctm(scenario, CTMConfig(mismatch=(0.1, 0.2), mismatch_seed=seed))
        perturbed = network.link_fd[network.link_ids.index("st")]
        assert perturbed.critical_density <= fd.critical_density + 1e-12
        assert perturbed.critical_density < perturbed.jam_density
    for name in ("two-route", "corridor"):  # capacity x its factor, exactly
        plain = build_ctm(resolve_scenario(name))
        for seed in range(3):
            factors = mismatch_factors(len(plain.link_ids), 0.1, 0.2, seed=seed)[:, 1]
            drawn = build_ctm(resolve_scenario(name), CTMConfig(mismatch=(0.1, 0.2),
                                                                mismatch_seed=seed))
            assert [d.capacity for d in drawn.link_fd] == [
                p.capacity * f for p, f in zip(plain.link_fd, factors, strict=True)]


def test_bad_inputs_give_clear_errors() -> None:
    scenario = hand_scenario(BOTTLENECK, [["up", "bn", "down"]], [1000.0] * 2)
    # dt = 30 s: 'down' (500 m < v dt = 750 m) is short: one cell, free-flow time 30 s, not 20
    coarse = build_ctm(scenario, CTMConfig(dt=30.0))
    assert coarse.short_links == ("down",)
    down = coarse.link_ids.index("down")
    assert coarse.link_free_flow_time[down] == 30.0
    assert coarse.arrays.links.first_cell[down] == coarse.arrays.links.last_cell[down]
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


# --- bit-for-bit regression of the loading --------------------------------------------------
# REFERENCE was recorded with the code before the CTMArrays / build_ctm restructure (commit
# 286a840): per case, TTT as float.hex, then a digest of the bytes of every loading array
# (times, entered, exited, departed, arrived, and occupancy where recorded) and a digest of
# every array of the built network. Any change of a single bit in any of them fails the test.

REFERENCE: dict[str, tuple[str, str, str]] = {
    "tiny-plain-half":
        ("0x1.58db150e67d37p+12", "bda5d1dc9a89fa0b", "5c3d6b60723ee093"),  # 5517.692641
    "tiny-plain-all-a":
        ("0x1.05d531dec032bp+12", "89dcd1f0e659c537", "5c3d6b60723ee093"),  # 4189.324675
    "tiny-plain-varying":
        ("0x1.533eccf7b7137p+12", "5bbf36926e63055b", "5c3d6b60723ee093"),  # 5427.925041
    "tiny-crash-half":
        ("0x1.ffd485e5013d2p+12", "29819339a19b0b88", "8e2a0932397a3cc6"),  # 8189.282689
    "tiny-crash-all-a":
        ("0x1.05d531dec032bp+12", "89dcd1f0e659c537", "8e2a0932397a3cc6"),  # 4189.324675
    "tiny-crash-varying":
        ("0x1.9706c5abecbdcp+12", "080b6f3ad0577357", "8e2a0932397a3cc6"),  # 6512.423260
    "tiny-mismatch-half":
        ("0x1.63bbd203be3d9p+12", "b4f975085348831d", "2c3bfc5b566f064c"),  # 5691.738773
    "tiny-mismatch-all-a":
        ("0x1.363017557d02dp+12", "f35cddf82d0e5f32", "2c3bfc5b566f064c"),  # 4963.005697
    "tiny-mismatch-varying":
        ("0x1.6135857eb196ep+12", "11e9ab502846ddd0", "2c3bfc5b566f064c"),  # 5651.345092
    "tiny-dt2-half":
        ("0x1.58db150e6823ep+12", "83e0b73a0c1a9d3d", "9c5f62f33769292e"),  # 5517.692641
    "tiny-dt2-all-a":
        ("0x1.05d531dec0b2ep+12", "df68cb586a179d49", "9c5f62f33769292e"),  # 4189.324675
    "tiny-dt2-varying":
        ("0x1.533eccf7b75eep+12", "497ca1d4e0ea2ddf", "9c5f62f33769292e"),  # 5427.925041
    "two-route-plain-fixed":
        ("0x1.7012a9491a6b6p+17", "c90b4dd2ad2bd581", "2c50054741d4cfe1"),  # 188453.322543
    "two-route-plain-all-1":
        ("0x1.2d7498372d050p+18", "c92a7c1e2151ab14", "2c50054741d4cfe1"),  # 308690.378368
    "two-route-plain-half-random":
        ("0x1.7cb9321bbe869p+17", "43821cbdc1ef3cd9", "2c50054741d4cfe1"),  # 194930.391472
    "two-route-plain-varying":
        ("0x1.9878ceacf8ba5p+17", "e345dbcbe8813b4b", "2c50054741d4cfe1"),  # 209137.614654
    "two-route-mismatch-fixed":
        ("0x1.31eb4e3ff22a5p+18", "a1cc9499104bcc41", "92d29308144cad26"),  # 313261.222653
    "two-route-mismatch-all-1":
        ("0x1.07351dc7dd00cp+19", "1787443ce7c68b4d", "92d29308144cad26"),  # 539048.930647
    "two-route-mismatch-half-random":
        ("0x1.935f4cc282342p+17", "49843084b436b5d3", "92d29308144cad26"),  # 206526.599686
    "two-route-mismatch-varying":
        ("0x1.b90955676e136p+17", "281d6c40bdde21ba", "92d29308144cad26"),  # 225810.667219
    "two-route-dt2-fixed":
        ("0x1.7036b82ed66bap+17", "82cc2d422c9960bd", "7440642b38f9aedc"),  # 188525.438929
    "two-route-dt2-all-1":
        ("0x1.2d93289bd20ccp+18", "22b944bbb0e414e2", "7440642b38f9aedc"),  # 308812.634511
    "two-route-dt2-half-random":
        ("0x1.7cb9321bbeaa3p+17", "d65bcda330e03f2d", "7440642b38f9aedc"),  # 194930.391472
    "two-route-dt2-varying":
        ("0x1.988823776afa2p+17", "3c02737d91823246", "7440642b38f9aedc"),  # 209168.277082
    "corridor-plain-fixed":
        ("0x1.8c7fae47948d0p+19", "3933364ee79616a6", "e12da5d24a8badc2"),  # 812029.446238
    "corridor-plain-uniform-random":
        ("0x1.865d387742ceap+23", "62f9e0c422e55364", "e12da5d24a8badc2"),  # 12791452.232932
    "corridor-plain-varying":
        ("0x1.af877b4b3432fp+23", "0de7e310885b617b", "e12da5d24a8badc2"),  # 14140349.646883
    "corridor-mismatch-fixed":
        ("0x1.e82454e38633bp+19", "84382be2cfb14f6b", "77dfd7c9ead2b7bb"),  # 999714.652774
    "corridor-mismatch-uniform-random":
        ("0x1.9bfa6b9486ebcp+23", "2219cda833644830", "77dfd7c9ead2b7bb"),  # 13499701.790092
    "corridor-mismatch-varying":
        ("0x1.b9c3a4b9bc032p+23", "63bcb7213a921389", "77dfd7c9ead2b7bb"),  # 14475730.362763
    "bottleneck":
        ("0x1.0af7c00000001p+18", "6e737209f5cd2f04", "c39d29a0c2357305"),  # 273375.000000
}


def _digest(array: np.ndarray) -> str:
    """16 hex digits of SHA-256 over dtype, shape and bytes."""
    array = np.ascontiguousarray(array)
    data = str(array.dtype).encode() + str(array.shape).encode() + array.tobytes()
    return hashlib.sha256(data).hexdigest()[:16]


def _combined(arrays: list[np.ndarray]) -> str:
    """Digest of the digests of ``arrays``, in order."""
    joined = "".join(_digest(a) for a in arrays).encode()
    return _digest(np.frombuffer(joined, dtype=np.uint8))


def _network_arrays(network: CTMNetwork) -> list[np.ndarray]:
    """Every numeric array of the network, in the order the reference was recorded in."""
    a = network.arrays
    return [*a.cells, a.links.internal_up, a.links.internal_down, *a.nodes, dense_turn_out(a),
            a.links.first_cell, a.links.last_cell, network.link_free_flow_time, network.path_od,
            network.path_index, a.paths.queue, *a.incidents, np.concatenate(network.path_links)]


def _result_arrays(result: CTMResult) -> list[np.ndarray]:
    arrays = [result.times, result.entered, result.exited, result.departed, result.arrived]
    return arrays + ([result.occupancy] if result.occupancy is not None else [])


def _constant(intervals: int, shares: list[float]) -> np.ndarray:
    return np.tile(np.asarray(shares, dtype=float), (intervals, 1))


def _varying(intervals: int, k: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).dirichlet(np.ones(k), size=intervals)


@functools.cache
def _reference_cases() -> dict[str, tuple]:
    """Case name -> (scenario, config, vehicles, ratios, record_cells)."""
    cases: dict[str, tuple] = {}
    tiny = resolve_scenario(TINY)
    n = tiny.timing.intervals
    vehicles = realise_demand(tiny, 0.0, None).counts
    for name, config in [("plain", CTMConfig()), ("crash", CTMConfig(incidents=("crash",))),
                         ("mismatch", CTMConfig(mismatch=(0.1, 0.2), mismatch_seed=3)),
                         ("dt2", CTMConfig(dt=2.0))]:
        for split, ratios in [("half", _constant(n, [0.5, 0.5])),
                              ("all-a", _constant(n, [1.0, 0.0])), ("varying", _varying(n, 2, 1))]:
            cases[f"tiny-{name}-{split}"] = (tiny, config, vehicles, [ratios], True)
    two = resolve_scenario("two-route")
    n = two.timing.intervals
    mean, drawn = realise_demand(two, 0.0, None).counts, realise_demand(two, 0.2, 7).counts
    for name, config in [("plain", CTMConfig()),
                         ("mismatch", CTMConfig(mismatch=(0.1, 0.2), mismatch_seed=1)),
                         ("dt2", CTMConfig(dt=2.0))]:
        for split, vehicles, ratios in [("fixed", mean, _constant(n, [0.85, 0.15])),
                                        ("all-1", mean, _constant(n, [1.0, 0.0])),
                                        ("half-random", drawn, _constant(n, [0.5, 0.5])),
                                        ("varying", mean, _varying(n, 2, 2))]:
            cases[f"two-route-{name}-{split}"] = (two, config, vehicles, [ratios],
                                                  split == "fixed")
    corridor = corridor_as_recorded()
    n = corridor.timing.intervals
    mean = realise_demand(corridor, 0.0, None).counts
    drawn = realise_demand(corridor, 0.2, 11).counts
    for name, config in [("plain", CTMConfig()),
                         ("mismatch", CTMConfig(mismatch=(0.1, 0.2), mismatch_seed=5))]:
        fixed = [_constant(n, [0.8, 0.2, 0.0]), _constant(n, [0.5, 0.5, 0.0, 0.0])]
        uniform = [_constant(n, [1 / 3] * 3), _constant(n, [0.25] * 4)]
        varying = [_varying(n, 3, 3), _varying(n, 4, 4)]
        for split, vehicles, ratios in [("fixed", mean, fixed), ("uniform-random", drawn, uniform),
                                        ("varying", mean, varying)]:
            cases[f"corridor-{name}-{split}"] = (corridor, config, vehicles, ratios,
                                                 split == "fixed")
    bottleneck = hand_scenario(BOTTLENECK, [["up", "bn", "down"]], [2700.0] * 3 + [0.0] * 3)
    cases["bottleneck"] = (bottleneck, CTMConfig(dt=5.0),
                           np.array([[2700.0 * 300 / 3600] * 3 + [0.0] * 3]), [np.ones((6, 1))],
                           True)
    return cases


@pytest.mark.parametrize("case", sorted(REFERENCE))
def test_loading_is_bit_identical_to_the_recorded_reference(case: str) -> None:
    scenario, config, vehicles, ratios, record = _reference_cases()[case]
    network = build_ctm(scenario, config)
    result = load(network, vehicles, ratios, record_cells=record)
    ttt_hex, results_digest, network_digest = REFERENCE[case]
    assert _combined(_network_arrays(network)) == network_digest
    assert result.ttt.hex() == ttt_hex, (result.ttt, float.fromhex(ttt_hex))
    assert _combined(_result_arrays(result)) == results_digest
    # the same loading again in this process: deterministic
    again = load(network, vehicles, ratios, record_cells=record)
    for a, b in zip(_result_arrays(result), _result_arrays(again), strict=True):
        assert np.array_equal(a, b)


# --- memory guard ---------------------------------------------------------------------------


def test_a_horizon_too_long_for_memory_is_a_scenario_error(make_scenario) -> None:
    """The longest episode scenario.toml accepts (7 days: 604 560 s of clearance after the
    tiny scenario's 240 s) at dt = 0.005 s: 120 960 000 steps x (2 x 6 count columns + 2 paths)
    of float64 = 12.6 GiB, above the limit; the error names the file, size and remedy."""
    directory = make_scenario(tiny_toml(clearance="clearance = 604560"))
    scenario = resolve_scenario(directory)
    with pytest.raises(ScenarioError, match=r"CTM would need 12\.6 GiB for 120960000 steps x "
                                            r"6 links \(origin queues included\), 2 paths "
                                            r"\(limit 8 GiB\); raise dt or shorten "
                                            r"timing\.clearance") as error:
        build_ctm(scenario, CTMConfig(dt=0.005))
    assert error.value.path == directory / "scenario.toml"
    with pytest.raises(ScenarioError, match="CTM would need"):
        CTMLoader(scenario, CTMConfig(dt=0.005))
    # dt = 0.01 s: 6.3 GiB, under the limit; recording the cells too is refused when loading,
    # before anything is allocated
    network = build_ctm(scenario, CTMConfig(dt=0.01))
    check_network_memory(network, record_cells=False)
    with pytest.raises(ScenarioError, match=rf"GiB for 60480000 steps x .*, "
                                            rf"{network.n_cells} cells"):
        load(network, np.zeros((1, 4)), [np.full((4, 2), 0.5)], record_cells=True)
    # a scenario built in code has no bound on its clearance: 10^9 s at dt = 5 s
    huge = hand_scenario(BOTTLENECK, [["up", "bn", "down"]], [1000.0] * 2, clearance=10**9)
    with pytest.raises(ScenarioError, match=r"13\.4 GiB for 200000120 steps x 4 links "
                                            r"\(origin queues included\), 1 path \("):
        build_ctm(huge)
    assert MAX_LOADING_BYTES == 8 * 2**30
