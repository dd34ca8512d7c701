"""``[vehicle]``: the car of a scenario (e.g. an imported SUMO scenario's own vType), in SUMO
and in the CTM's default jam density, on the real SUMO."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from tests.conftest import tiny_toml
from transrl_sumo.ctm.fundamental import newell_capacity
from transrl_sumo.ctm.network import link_fundamental_diagram
from transrl_sumo.errors import ScenarioError
from transrl_sumo.scenario import load_scenario
from transrl_sumo.scenario.model import VehicleType
from transrl_sumo.sumo import EnvConfig, RoutingEnv
from transrl_sumo.sumo.options import simulation_options
from transrl_sumo.sumo_home import sumo_binary

SHORT_CAR = """
[vehicle]
length = 4.3
min_gap = 1.5
tau = 1.2
sigma = 0.3
"""


def test_a_scenario_without_the_table_keeps_sumos_default_car(make_scenario) -> None:
    scenario = load_scenario(make_scenario())
    assert scenario.vehicle == VehicleType() and scenario.vehicle.is_default
    assert scenario.vehicle.jam_density == pytest.approx(133.333, abs=1e-3)
    fd = link_fundamental_diagram(scenario, "b1")  # no [links.b1]: the road type's values
    lanes = scenario.network.edges["b1"].lanes
    assert fd.jam_density == 133.3 * lanes / 1000  # the road type's 133.3, as before


def test_the_cars_length_gap_and_headway_reach_sumo_and_the_ctm(make_scenario, tmp_path) -> None:
    directory = make_scenario(tiny_toml() + SHORT_CAR)
    scenario = load_scenario(directory)
    car = scenario.vehicle
    assert (car.length, car.min_gap, car.tau, car.sigma) == (4.3, 1.5, 1.2, 0.3)
    assert car.accel == VehicleType().accel  # a key not given: SUMO's default
    # the CTM: one vehicle per 5.8 m and lane where the scenario gives no jam density,
    # Newell's cap with the car's headway (b1: a street whose road type caps nothing)
    fd = link_fundamental_diagram(scenario, "b1")
    lanes = scenario.network.edges["b1"].lanes
    assert fd.jam_density == pytest.approx(lanes / 5.8)
    speed = scenario.network.edges["b1"].speed - 0.75
    assert fd.capacity <= newell_capacity(speed, 1000 / 5.8, 1.2) * lanes / 3600 + 1e-12
    # SUMO: every inserted vehicle is that car
    env = RoutingEnv(scenario, EnvConfig(beta=0.0))
    env.reset(seed=0, options={"demand": "mean"})
    env.step(np.array([0.5], dtype=np.float32))
    sim = env.session._require()
    ids = sim.vehicle.getIDList()
    assert ids
    for vehicle in ids:
        assert sim.vehicle.getTypeID(vehicle) == "transrl_car"
        assert sim.vehicle.getLength(vehicle) == 4.3
        assert sim.vehicle.getMinGap(vehicle) == 1.5
        assert sim.vehicle.getTau(vehicle) == 1.2
        assert sim.vehicle.getImperfection(vehicle) == pytest.approx(0.3)
    done = False
    while not done:
        _, _, done, _, info = env.step(np.array([0.5], dtype=np.float32))
    session = env.session
    routes = tmp_path / "replay.rou.xml"
    session.write_route_file(routes)
    env.close()
    text = routes.read_text()
    assert '<vType id="transrl_car" length="4.3" minGap="1.5"' in text
    # the exported episode replayed by the sumo binary: the same TTT (so the same car)
    stats = tmp_path / "stats.xml"
    subprocess.run([sumo_binary("sumo"), "-n", str(scenario.network.net_file), "-r",
                    str(routes), "--begin", "0", "--step-length", "1", "--seed", "0",
                    "--no-step-log", "true", "--statistic-output", str(stats),
                    "--tripinfo-output", str(tmp_path / "trips.xml"),
                    *simulation_options(scenario.simulation)], check=True, capture_output=True)
    from tests.sumo_stats import trip_statistics

    replay = trip_statistics(stats)
    assert replay["totalTravelTime"] + replay["totalDepartDelay"] == pytest.approx(info["ttt"])
    # and the car matters: SUMO's default car on the same demand and split gives another TTT
    default = RoutingEnv(load_scenario(make_scenario()), EnvConfig(beta=0.0))
    default.reset(seed=0, options={"demand": "mean"})
    done = False
    while not done:
        _, _, done, _, other = default.step(np.array([0.5], dtype=np.float32))
    default.close()
    assert other["ttt"] != pytest.approx(info["ttt"], rel=1e-3)


@pytest.mark.parametrize("line, message", [
    ("length = 0.1", "vehicle.length must be in [0.5, 50] m, got 0.1"),
    ("sigma = 1.5", "vehicle.sigma must be in [0, 1], got 1.5"),
    ("colour = 3", "vehicle: unknown key 'colour'"),
    ("tau = \"1\"", "vehicle.tau must be a number"),
])
def test_a_bad_vehicle_table_is_one_line(make_scenario, line: str, message: str) -> None:
    directory = make_scenario(tiny_toml() + f"\n[vehicle]\n{line}\n")
    with pytest.raises(ScenarioError, match="scenario.toml") as failure:
        load_scenario(directory)
    assert message in str(failure.value) and "\n" not in str(failure.value)


@pytest.mark.parametrize("table, length, gap", [("", 5.0, 2.5), (SHORT_CAR, 4.3, 1.5)],
                         ids=["default car", "short car"])
def test_sumos_standing_queue_has_the_ctms_jam_spacing(make_scenario, table: str,
                                                       length: float, gap: float) -> None:
    """The CTM's default jam density is one vehicle per length + min_gap and lane: in SUMO a
    queue behind a crawling exit (``out`` at 0.05 m/s) stands with those gaps, to 5 %."""
    scenario = load_scenario(make_scenario(tiny_toml() + table))
    env = RoutingEnv(scenario, EnvConfig(beta=0.0))
    env.reset(seed=0, options={"demand": "mean"})
    sim = env.session._require()
    sim.edge.setMaxSpeed("out", 0.05)
    for _ in range(3):
        env.step(np.array([1.0], dtype=np.float32))
    standing = sorted(((sim.vehicle.getLanePosition(v), sim.vehicle.getSpeed(v))
                       for v in sim.lane.getLastStepVehicleIDs("a_0")), reverse=True)
    env.close()
    pairs = zip(standing, standing[1:], strict=False)
    gaps = [ahead - behind - length for (ahead, s0), (behind, s1) in pairs
            if s0 < 0.1 and s1 < 0.1]
    assert len(gaps) >= 30
    assert gap <= float(np.mean(gaps)) <= 1.05 * gap + 0.05
    fd = link_fundamental_diagram(scenario, "b1")  # a link without its own jam density
    spacing = 1000.0 / (133.3 if table == "" else scenario.vehicle.jam_density)
    assert fd.jam_density == pytest.approx(scenario.network.edges["b1"].lanes / spacing)
