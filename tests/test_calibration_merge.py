"""``transrl-sumo calibrate`` measures a zipper merge's weight, and an independent SUMO run
at another ramp flow confirms it.

The network (the corridor's node 6 in small): ``main`` (3 lanes) and the on-ramp ``ramp``
(1 lane) meet at a zipper node Z and continue on ``down`` (2 lanes, CTM capacity 1830
veh/h/lane as the corridor's 6_8). The calibration's merge probes saturate ``main`` and feed
``ramp`` at 25 % and 50 % of its CTM capacity. The check is the ``sumo`` binary itself: a
saturating ``<flow>`` on ``main`` and 750 veh/h on ``ramp`` (a rate the probes did not use),
arrivals at the end of ``down`` per flow from SUMO's vehroute output; the CTM's weighted
supply with the calibrated
weight, ``R - w q_ramp``, must give the main stream's discharge within 5 % and closer than
the unweighted one (``R - q_ramp``). (Measured: the zipper's cost grows with the ramp flow,
430 + 3280 and 845 + 2595 veh/h in the probes; at 600 veh/h the unweighted supply was as
close, 1.3 % against 2.3 %: a linear weight fits the upper half of the range.)
"""

from __future__ import annotations

import subprocess
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from transrl_sumo.calibration import CalibrationConfig, plan_calibration, run_calibration
from transrl_sumo.calibration.estimate import merge_estimate
from transrl_sumo.calibration.probes import make_merge_probes, merges, path_movements
from transrl_sumo.calibration.simulate import MergeReading, ProbeReading
from transrl_sumo.ctm.network import link_fundamental_diagram
from transrl_sumo.scenario import load_scenario
from transrl_sumo.sumo_home import sumo_binary

NODES = """<nodes>
  <node id="a" x="-1500" y="0" type="priority"/>
  <node id="w" x="-1000" y="0" type="priority"/>
  <node id="r0" x="-600" y="-300" type="priority"/>
  <node id="Z" x="0" y="0" type="zipper"/>
  <node id="e" x="800" y="0" type="priority"/>
</nodes>
"""
EDGES = """<edges>
  <edge id="feed" from="a" to="w" numLanes="3" speed="29.0" priority="5"/>
  <edge id="main" from="w" to="Z" numLanes="3" speed="29.0" priority="5"/>
  <edge id="ramp" from="r0" to="Z" numLanes="1" speed="20.0" priority="2"/>
  <edge id="down" from="Z" to="e" numLanes="2" speed="29.0" priority="5"/>
</edges>
"""
CONNECTIONS = """<connections>
  <connection from="main" to="down" fromLane="0" toLane="0"/>
  <connection from="main" to="down" fromLane="1" toLane="1"/>
  <connection from="main" to="down" fromLane="2" toLane="1"/>
  <connection from="ramp" to="down" fromLane="0" toLane="0"/>
</connections>
"""
SCENARIO = """name = "zipper"

[timing]
interval = 300
intervals = 2
clearance = 600

[[od]]
id = "M"
origin = "feed"
destination = "down"
demand = [2000.0, 2000.0]
paths = [["feed", "main", "down"]]

[[od]]
id = "R"
origin = "ramp"
destination = "down"
demand = [400.0, 400.0]
paths = [["ramp", "down"]]

[links.down]
capacity = 1830.0
"""
SUPPLY = 2 * 1830.0  # veh/h, the CTM's capacity of down
RAMP_FLOW = 750.0  # veh/h in the independent run (the probes fed 427.5 and 855)


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    directory = tmp_path_factory.mktemp("zipper") / "zipper"
    directory.mkdir()
    (directory / "net.nod.xml").write_text(NODES)
    (directory / "net.edg.xml").write_text(EDGES)
    (directory / "net.con.xml").write_text(CONNECTIONS)
    (directory / "scenario.toml").write_text(SCENARIO)
    report = run_calibration(plan_calibration(directory, CalibrationConfig(seeds=(1, 2),
                                                                           workers=1)))
    assert report.merges[("ramp", "down")].written
    return directory, tomllib.loads(report.file.read_text())


def independent_merge(net_file: Path, seed: int, start: int = 300, window: int = 1200
                      ) -> tuple[float, float]:
    """(main, ramp) veh/h arriving at the end of ``down`` over ``[start, start + window)``,
    3 x 3600 veh/h offered on ``feed``-``main``, ``RAMP_FLOW`` on ``ramp`` (SUMO's vehroute
    output, vehicles by flow id)."""
    work = net_file.parent / f"independent_{seed}"
    work.mkdir(exist_ok=True)
    (work / "r.rou.xml").write_text(
        '<routes>\n  <route id="m" edges="feed main down"/>\n'
        '  <route id="r" edges="ramp down"/>\n'
        f'  <flow id="fm" route="m" begin="0" end="{start + window}" vehsPerHour="10800" '
        'departLane="best" departSpeed="max"/>\n'
        f'  <flow id="fr" route="r" begin="0" end="{start + window}" '
        f'vehsPerHour="{RAMP_FLOW}" departLane="best" departSpeed="max"/>\n</routes>\n')
    subprocess.run([sumo_binary("sumo"), "-n", str(net_file), "-r", "r.rou.xml",
                    "--begin", "0", "--end", str(start + window + 120),
                    "--step-length", "1", "--seed", str(seed), "--time-to-teleport", "-1",
                    "--vehroute-output", "vr.xml", "--vehroute-output.exit-times", "true",
                    "--no-step-log", "true", "--no-warnings", "true"],
                   cwd=work, check=True, capture_output=True)
    counts = {"fm": 0, "fr": 0}
    for vehicle in ET.parse(work / "vr.xml").iter("vehicle"):
        arrival = vehicle.get("arrival")
        if arrival is not None and start <= float(arrival) < start + window:
            counts[vehicle.get("id").split(".")[0]] += 1
    return counts["fm"] * 3600.0 / window, counts["fr"] * 3600.0 / window


def test_the_zipper_merge_weight_predicts_an_independent_run(calibrated) -> None:
    directory, data = calibrated
    weights = {(m["from"], m["to"]): m["weight"] for m in data["movements"] if "weight" in m}
    assert set(weights) == {("ramp", "down")}
    weight = weights[("ramp", "down")]
    assert 1.1 < weight < 2.5  # a ramp vehicle costs the zipper more than one vehicle
    scenario = load_scenario(directory)
    assert scenario.movement_weights == {("ramp", "down"): weight}
    main, ramp = independent_merge(scenario.network.net_file, seed=3)
    assert ramp == pytest.approx(RAMP_FLOW, rel=0.05)  # the ramp flow passed
    assert SUPPLY - weight * ramp == pytest.approx(main, rel=0.05)
    assert abs(SUPPLY - ramp - main) > abs(SUPPLY - weight * ramp - main)  # unweighted: worse


def _reading(minor: float, major: float, window: int = 3600) -> MergeReading:
    """A merge probe's reading with these flows, veh/h (counts over ``window`` s)."""
    return MergeReading(major=ProbeReading(round(major * window / 3600), window),
                        minor=ProbeReading(round(minor * window / 3600), window))


def test_merge_weight_is_the_least_squares_fit_through_the_supply() -> None:
    """R = 3660: (425, 2965) and (795, 2555) give w = (425 x 695 + 795 x 1105) / (425^2 +
    795^2) = 1.4364 -> 1.44 (the corridor's 7_6 -> 6_8 probes)."""
    readings = {427.5: [_reading(425, 2965)] * 2, 855.0: [_reading(795, 2555)] * 2}
    estimate = merge_estimate(readings, 3660.0, major_alone=3805.0)
    assert estimate.written and estimate.weight == 1.44
    assert estimate.points == ((427.5, 425.0, 2965.0), (855.0, 795.0, 2555.0))


@pytest.mark.parametrize(("readings", "major_alone", "reason"), [
    ({427.5: [_reading(15, 1875)], 855.0: [_reading(10, 1920)]}, 1880.0, "(priority)"),
    ({427.5: [_reading(420, 865)], 855.0: [_reading(650, 865)]}, 870.0,
     "the major movement alone passed 870 veh/h, below the outgoing link's 3660"),
    ({427.5: [_reading(425, 3250)], 855.0: [_reading(850, 2820)]}, 3700.0, "at most 1"),
])
def test_merge_weight_not_written(readings, major_alone, reason) -> None:
    estimate = merge_estimate(readings, 3660.0, major_alone)
    assert not estimate.written and reason in estimate.reason
    assert (estimate.weight is None) == ("at most 1" not in reason)


def test_merges_take_the_largest_capacity_as_major(calibrated) -> None:
    directory, _ = calibrated
    scenario = load_scenario(directory, calibration=False)
    movements = path_movements(scenario)
    assert merges(scenario, movements) == (("main", ("ramp",), "down"),)
    probes = make_merge_probes(scenario, movements, {}, 360.0)
    capacity = link_fundamental_diagram(scenario, "ramp").capacity * 3600
    assert [p.rate for p in probes] == [round(0.25 * capacity, 1), round(0.5 * capacity, 1)]
    assert {p.streams[0].rate for p in probes} == {None}
    assert all(p.streams[1].route == ("ramp", "down") and p.window == 360 for p in probes)
