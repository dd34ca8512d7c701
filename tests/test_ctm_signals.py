"""Fixed-time signals in the CTM: SUMO's timing read exactly, red time held at the stop line.

A movement through a static signal passes in CTM step t at ``C_sat g_t`` (g_t: its share of
green in the step, C_sat: its measured mean capacity / its green share, or the link's capacity
without one). Checks: the timing equals what libsumo reports second by second (offsets
included); the D/D/1 delay of a signalised approach under light demand; a saturated approach's
mean discharge equals the measured capacity; meso without junction control (SUMO ignores the
signals there) keeps the constant capacities.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from transrl_sumo.ctm import CTMConfig, build_ctm, load
from transrl_sumo.scenario.model import PASSING_STATES, SignalTiming, SimulationSettings
from transrl_sumo.scenario.network import read_network
from transrl_sumo.scenario.synthetic import synthetic_scenario

GRID = Path(__file__).parent / "data" / "import" / "sumo-rl-2x2" / "2x2.net.xml"


def _sumo_states(net_file: Path, seconds: int) -> dict[tuple[str, str], list[float]]:
    """Per movement, the share of its lane connections SUMO lets pass in each second
    [t, t + 1), read from libsumo after the step (the state the step ran with)."""
    import libsumo

    libsumo.start(["sumo", "-n", str(net_file), "--no-step-log", "true", "--no-warnings",
                   "true"])
    try:
        links: dict[tuple[str, str], list[tuple[str, int]]] = {}
        for tl in libsumo.trafficlight.getIDList():
            for index, group in enumerate(libsumo.trafficlight.getControlledLinks(tl)):
                for in_lane, out_lane, _ in group:
                    movement = (in_lane.rsplit("_", 1)[0], out_lane.rsplit("_", 1)[0])
                    links.setdefault(movement, []).append((tl, index))
        shares: dict[tuple[str, str], list[float]] = {m: [] for m in links}
        for _ in range(seconds):
            libsumo.simulationStep()
            states = {tl: libsumo.trafficlight.getRedYellowGreenState(tl)
                      for tl in libsumo.trafficlight.getIDList()}
            for movement, members in links.items():
                shares[movement].append(sum(states[tl][i] in PASSING_STATES
                                            for tl, i in members) / len(members))
        return shares
    finally:
        libsumo.close()


@pytest.mark.parametrize("offset", [0, 17])
def test_signal_timing_equals_sumos_second_by_second(offset: int, tmp_path: Path) -> None:
    """sumo-rl's 2x2 grid (4 static programs, 48 turns), as shipped and with every offset set
    to 17 s: each movement's timing gives, for every second of 400, SUMO's own state."""
    net_file = tmp_path / "grid.net.xml"
    net_file.write_text(GRID.read_text().replace('offset="0"', f'offset="{offset}"'))
    signals = read_network(net_file).signals
    truth = _sumo_states(net_file, 400)
    assert set(signals) == set(truth) and len(signals) == 48  # 4 junctions x 12 turns
    assert {t.offset for t in signals.values()} == {float(offset)}
    for movement, shares in truth.items():
        mine = [signals[movement].green_between(t, t + 1) for t in range(400)]
        assert mine == pytest.approx(shares, abs=1e-12), movement
        assert 0 < signals[movement].green_share < 1


# in: 1000 m at 20 m/s, 1 lane of 1800 veh/h, ending at a signal (30 s green, 30 s red);
# out: 500 m, 2 lanes, never binding.
LINKS = [("in", "a", "b", 1000.0, 20.0, 1, 1800.0), ("out", "b", "c", 500.0, 20.0, 2, 1800.0)]
TIMING = SignalTiming(offset=0.0, durations=(30.0, 30.0), green=(1.0, 0.0))


def _signalised(demand: float, intervals: int = 6, capacity: float | None = None):
    scenario = synthetic_scenario(LINKS, [["in", "out"]], [demand] * intervals + [0.0] * 2)
    network = dataclasses.replace(scenario.network, signals={("in", "out"): TIMING})
    movements = {("in", "out"): capacity} if capacity is not None else {}
    return dataclasses.replace(scenario, network=network, movement_params=movements)


def _run(scenario, record: bool = False):
    network = build_ctm(scenario, CTMConfig(dt=5.0))
    vehicles = np.array([[d * 300 / 3600 for d in scenario.ods[0].demand]])
    return network, load(network, vehicles, [np.ones((len(vehicles[0]), 1))],
                         record_cells=record)


def test_red_time_gives_the_deterministic_queueing_delay() -> None:
    """Uniform arrivals lambda = 600 veh/h for 1800 s (30 cycles of 60 s, the first vehicles
    reach the stop line after 50 s, i.e. in a red), saturation s = 1800 veh/h in green: each
    cycle queues lambda r = 5 vehicles in the red, which clear t0 = lambda r / (s - lambda) =
    15 s into the green; delay per cycle = lambda r (r + t0) / 2 = 112.5 veh·s, so the TTT is
    300 vehicles x 75 s of free flow + 30 x 112.5 = 25 875 veh·s (the CTM within 3 %). The
    same scenario without the signal: free flow only, 22 500 veh·s."""
    _, timed = _run(_signalised(600.0))
    assert timed.departed[-1] == pytest.approx(300.0)
    assert timed.ttt == pytest.approx(300 * 75.0 + 30 * 112.5, rel=0.03)
    scenario = _signalised(600.0)
    plain = dataclasses.replace(scenario, network=dataclasses.replace(scenario.network,
                                                                      signals={}))
    assert _run(plain)[1].ttt == pytest.approx(300 * 75.0, rel=0.01)


def test_a_saturated_approach_discharges_its_measured_mean_capacity() -> None:
    """2000 veh/h into a movement measured at 600 veh/h (mean over whole cycles): 1200 veh/h in
    its 30 s greens (C_sat = 600 / 0.5), nothing in its reds, 10 vehicles per 60 s cycle."""
    network, result = _run(_signalised(2000.0, capacity=600.0))
    k = network.link_ids.index("out")
    entered = result.entered[:, k]  # cumulative, one row per 5 s step
    steps = [int(t / 5) for t in range(600, 1800, 60)]  # cycle starts while the queue stands
    per_cycle = np.diff(entered[steps])
    assert per_cycle == pytest.approx(np.full(len(per_cycle), 10.0), rel=1e-9)
    flows = np.diff(entered[steps[0]:steps[0] + 13])  # one cycle, veh per 5 s step
    assert flows[:6] == pytest.approx(np.full(6, 1200 * 5 / 3600))  # green
    assert flows[6:12] == pytest.approx(np.zeros(6))  # red


def test_turns_of_one_link_on_different_phases_keep_constant_capacities() -> None:
    """A diverge whose two turns have green at different times (a protected turn): with the
    link's FIFO the CTM would hold both whenever one is red, so neither is timed; a link
    whose turns share their phases is."""
    links = [("up", "a", "b", 1000.0, 20.0, 2, 1800.0), ("l", "b", "c", 500.0, 20.0, 1, 1800.0),
             ("r", "b", "d", 500.0, 20.0, 1, 1800.0), ("l2", "c", "e", 500.0, 20.0, 1, 1800.0),
             ("r2", "d", "e", 500.0, 20.0, 1, 1800.0)]
    scenario = synthetic_scenario(links, [["up", "l", "l2"], ["up", "r", "r2"]], [600.0] * 2)
    other = SignalTiming(offset=0.0, durations=(30.0, 30.0), green=(0.0, 1.0))
    split = {("up", "l"): TIMING, ("up", "r"): other, ("l", "l2"): TIMING}
    network = build_ctm(dataclasses.replace(scenario, network=dataclasses.replace(
        scenario.network, signals=split)), CTMConfig(dt=5.0))
    assert network.arrays.movements.green.shape[0] == 1  # only l -> l2
    assert (network.arrays.movements.signal >= 0).sum() == 1


def test_meso_without_junction_control_keeps_constant_capacities() -> None:
    """SUMO's meso lets every stream pass a junction unless --meso-junction-control: the
    model then has no signal timing (the same flows as without the signal)."""
    scenario = _signalised(600.0)
    meso = dataclasses.replace(scenario, simulation=SimulationSettings(mode="meso"))
    network = build_ctm(meso, CTMConfig(dt=5.0))
    assert network.arrays.movements.green.shape[0] == 0
    assert (network.arrays.movements.signal < 0).all()
    controlled = dataclasses.replace(scenario, simulation=SimulationSettings(
        mode="meso", meso_junction_control=True))
    assert build_ctm(controlled, CTMConfig(dt=5.0)).arrays.movements.green.shape[0] == 1


def test_timed_signals_enter_the_model_fingerprint_only() -> None:
    """A micro scenario with signals: the CTM times them, so results made on the model before
    (which did not) must not be reused: the scenario fingerprint marks it; the truth
    fingerprint (what SUMO simulates) and a meso scenario without junction control do not."""
    from tests.conftest import TINY
    from transrl_sumo.scenario import load_scenario
    from transrl_sumo.scenario.fingerprint import scenario_fingerprint, truth_fingerprint

    plain = load_scenario(TINY)  # no signal
    scenario = dataclasses.replace(plain, network=dataclasses.replace(
        plain.network, signals={("a", "b1"): TIMING}))
    assert scenario_fingerprint(scenario) != scenario_fingerprint(plain)
    assert truth_fingerprint(scenario) == truth_fingerprint(plain)
    meso = SimulationSettings(mode="meso")
    assert scenario_fingerprint(dataclasses.replace(scenario, simulation=meso)) == \
        scenario_fingerprint(dataclasses.replace(plain, simulation=meso))
