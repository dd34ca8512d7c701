"""The bundled ``anaheim`` scenario (networks/anaheim, imported from the TNTP Anaheim data).

Checked against the TNTP source files (tests/data/import/tntp-anaheim, copied unchanged): per-OD
demand totals = trips x the stated scale, the signal rule recomputed from the link rows; the
controlled ODs' freeway/arterial alternatives, the observed links and the incidents against
the built network; a short SUMO run (the first interval, meso) against SUMO's tripinfo output.
Full episodes are in benchmarks/anaheim_episode.py (about a minute each).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import transrl_sumo  # noqa: F401  (registers the gym ids)
from transrl_sumo.scenario import resolve_scenario
from transrl_sumo.scenario.registry import bundled_networks, scenario_directory
from transrl_sumo.sumo import SumoOptions, SumoSession

SOURCE = Path(__file__).parent / "data" / "import" / "tntp-anaheim"
FT = 0.3048  # m
#: --demand-scale of the import (networks/anaheim/README.md)
SCALE = 0.4
#: TNTP zones are nodes 1..38 (<FIRST THRU NODE> 39)
ZONES = {str(z) for z in range(1, 39)}
#: --freeway-speed of the import, m/s
FREEWAY_SPEED = 17.9


@pytest.fixture(scope="module")
def anaheim():
    return resolve_scenario("anaheim")


def _links() -> list[list[str]]:
    text = (SOURCE / "Anaheim_net.tntp").read_text().split("<END OF METADATA>", 1)[1]
    return [line.replace(";", "").split() for line in text.splitlines()
            if line.strip() and not line.strip().startswith("~")]


def _trips() -> dict[str, float]:
    """OD id 'o-d' -> trips of the peak hour (intrazonal and zero entries left out)."""
    text = (SOURCE / "Anaheim_trips.tntp").read_text().split("<END OF METADATA>", 1)[1]
    trips, origin = {}, None
    for line in text.splitlines():
        match = re.match(r"\s*Origin\s+(\d+)", line)
        if match:
            origin = match.group(1)
            continue
        for dest, flow in re.findall(r"(\d+)\s*:\s*([\d.]+)", line):
            if dest != origin and float(flow) > 0:
                trips[f"{origin}-{dest}"] = float(flow)
    return trips


def _connector(edge) -> bool:
    return bool({edge.from_node, edge.to_node} & ZONES) or edge.id.startswith(("orig_", "dest_"))


def _freeway_share(scenario, path: tuple[str, ...]) -> float:
    real = [scenario.network.edges[e] for e in path if not _connector(scenario.network.edges[e])]
    return (sum(e.length for e in real if e.speed >= FREEWAY_SPEED)
            / sum(e.length for e in real))


def test_listed_and_registered(anaheim) -> None:
    assert "anaheim" in [n.name for n in bundled_networks()]
    spec = gym.spec("transrl_sumo/Anaheim-v0")
    assert spec.kwargs == {"scenario": "anaheim"}
    env = gym.make("transrl_sumo/Anaheim-v0")
    try:  # 14 observed links: time, 14 flows, 14 speeds; k - 1 sticks per controlled OD
        assert env.observation_space.shape == (29,)
        assert env.action_space.shape == (sum(od.n_paths - 1 for od in anaheim.controlled_ods),)
    finally:
        env.close()


def test_demand_totals_are_the_source_matrix_times_the_scale(anaheim) -> None:
    trips = _trips()
    assert sum(trips.values()) == pytest.approx(104_694.4, abs=0.5)
    interval = anaheim.timing.interval
    assert anaheim.timing.horizon == 3600 and interval == 300
    totals = {od.id: sum(od.demand) * interval / 3600 for od in anaheim.ods}
    assert set(totals) == set(trips)
    for od_id, flow in trips.items():
        assert totals[od_id] == pytest.approx(flow * SCALE, rel=1e-9, abs=1e-9), od_id
    # the peak profile m (1 - 0.5 cos 2 pi t / H), interval means: over the first 300 s the
    # mean of cos is sin(pi/6) / (pi/6) = 3 / pi, over 1500..1800 s it is -3 / pi
    od = anaheim.od("4-2")
    assert max(od.demand) / min(od.demand) == pytest.approx(
        (1 + 1.5 / np.pi) / (1 - 1.5 / np.pi), rel=1e-9)


def test_signal_rule_counts(anaheim) -> None:
    upstream: dict[str, set[str]] = {}
    freeway: set[str] = set()
    for tail, head, _, length, fft, *_ in _links():
        upstream.setdefault(head, set()).add(tail)
        if not {tail, head} & ZONES and float(length) * FT / (float(fft) * 60) >= FREEWAY_SPEED:
            freeway |= {tail, head}
    expected = {n for n, tails in upstream.items()
                if n not in ZONES and n not in freeway and len(tails) >= 3}
    assert len(expected) == 119 and len(freeway) == 200
    nodes = ET.parse(scenario_directory("anaheim") / "net.nod.xml").getroot()
    assert {n.get("id") for n in nodes.iter("node") if n.get("type") == "traffic_light"} == \
        expected
    built = ET.parse(anaheim.network.net_file).getroot()
    assert {t.get("id") for t in built.iter("tlLogic")} == expected


def test_controlled_ods_have_freeway_and_arterial_paths(anaheim) -> None:
    controlled = anaheim.controlled_ods
    assert len(controlled) == 14
    for od in controlled:
        shares = [_freeway_share(anaheim, p) for p in od.paths]
        assert len(od.paths) >= 2 and len(set(od.paths)) == len(od.paths)
        assert max(shares) >= 0.6 and max(shares) - min(shares) >= 0.3, (od.id, shares)


def test_observed_links_lie_on_controlled_paths(anaheim) -> None:
    observed = anaheim.observed_links
    on_paths = {e for od in anaheim.controlled_ods for p in od.paths for e in p}
    assert len(observed) == len(set(observed)) == 14
    assert set(observed) <= on_paths
    assert not any(_connector(anaheim.network.edges[e]) for e in observed)


def _lanes(net_file: Path, edge: str, end: str) -> dict[str, set[int]]:
    """``end="from"``: next edge -> lanes of ``edge`` connected to it; ``"to"``: previous edge
    -> lanes of ``edge`` it is connected to (the built network's connections)."""
    other, lane = ("to", "fromLane") if end == "from" else ("from", "toLane")
    found: dict[str, set[int]] = {}
    for connection in ET.parse(net_file).getroot().iter("connection"):
        if connection.get(end) == edge and not connection.get(other, "").startswith(":"):
            found.setdefault(connection.get(other), set()).add(int(connection.get(lane)))
    return found


def test_incidents_a_and_b_are_on_the_freeway_upstream_of_diverges(anaheim) -> None:
    incidents = {i.id: i for i in anaheim.incidents}
    assert set(incidents) == {"A", "B"}
    edges = anaheim.network.edges
    for incident in incidents.values():
        edge = edges[incident.link]
        assert edge.speed >= FREEWAY_SPEED and not _connector(edge)
        assert 0 < incident.speed < edge.speed and 0 < incident.lanes_closed < edge.lanes
        assert any(incident.link in p for od in anaheim.controlled_ods for p in od.paths)
        # the lanes left open (closed from the right, index 0) still reach every next edge
        # and are reached from every previous one (else SUMO refuses routes over the link)
        for end in ("from", "to"):
            for lanes in _lanes(anaheim.network.net_file, incident.link, end).values():
                assert max(lanes) >= incident.lanes_closed, (incident.id, end)
    a, b = incidents["A"], incidents["B"]
    # A is upstream of a major diverge: its next link ends where two freeway ramps leave
    (nxt,) = edges[a.link].successors
    leaving = [edges[e] for e in edges[nxt].successors]
    assert len(leaving) >= 2 and all(e.speed >= FREEWAY_SPEED for e in leaving)
    assert (a.lanes_closed, b.lanes_closed) == (3, 2)
    # A is the severe one: more lanes closed, a lower speed, for longer
    assert a.speed < b.speed and a.end - a.start > b.end - b.start


def test_first_interval_in_meso_ttt_equals_sumo_tripinfo(anaheim, tmp_path) -> None:
    simulation = anaheim.simulation
    assert simulation.mode == "meso" and simulation.meso_lane_queue  # lane closures need it
    assert (simulation.meso_tau_ff, simulation.meso_tau_fj) == (1.7, 1.7)
    interval = anaheim.timing.interval
    trips = tmp_path / "trips.xml"
    session = SumoSession(anaheim, SumoOptions(extra_args=("--tripinfo-output", str(trips))))
    session.start(seed=0)
    counts = [round(od.demand[0] * interval / 3600) for od in anaheim.ods]
    session.insert_interval(0, counts, [od.baseline for od in anaheim.ods])
    session.advance(interval)
    ttt, arrived, vehicles = session.ledger.ttt, session.ledger.arrived, list(session.vehicles)
    session.close()
    arrivals = {t.get("id"): float(t.get("arrival"))
                for t in ET.parse(trips).getroot().iter("tripinfo")}
    assert len(vehicles) == sum(counts) > 1500 and len(arrivals) == arrived > 10
    assert ttt == sum(arrivals.get(v, interval) - depart for v, _, depart in vehicles)
