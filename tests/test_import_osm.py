"""`transrl-sumo import osm`: OpenStreetMap extracts read with osmium, converted by netconvert.

Fixture: tests/data/import/osm-helsinki-cut/helsinki-cut.osm.pbf, a bounding box of central
Helsinki cut from ../shared/data/osm-helsinki with tests/data/import/cut_osm.py (map data
© OpenStreetMap contributors, ODbL 1.0): footways, service roads and so on, and primary,
secondary and tertiary roads with maxspeed and lanes tags, signals and turn restrictions.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import osmium
import pytest
import sumolib

from tests.sumo_stats import trip_statistics
from transrl_sumo.cli import main
from transrl_sumo.importers.osm import OSM_OPTIONS
from transrl_sumo.policies import make_policy
from transrl_sumo.policies.rollout import run_episode
from transrl_sumo.scenario import load_scenario
from transrl_sumo.sumo import EnvConfig, RoutingEnv, SumoOptions
from transrl_sumo.sumo_home import sumo_binary

CUT = Path(__file__).parent / "data" / "import" / "osm-helsinki-cut" / "helsinki-cut.osm.pbf"
ROADS = {"motorway", "trunk", "primary", "secondary", "tertiary"}


def _import(out: Path, source: Path = CUT, *options: str) -> int:
    return main(["import", "osm", str(source), *options, "--out", str(out)])


@pytest.fixture(scope="module")
def helsinki(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("imported") / "helsinki"
    assert _import(out, CUT, "--demand-scale", "2", "--horizon", "900",
                   "--clearance", "1800") == 0
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> sumolib.net.Net:
    """The net a SUMO user gets: the road ways (filtered here, independently of the importer)
    converted by netconvert with the importer's options."""
    work = tmp_path_factory.mktemp("reference")
    ways, refs = set(), set()
    for way in osmium.FileProcessor(str(CUT), osmium.osm.WAY):
        if way.tags.get("highway", "").removesuffix("_link") in ROADS:
            ways.add(way.id)
            refs.update(n.ref for n in way.nodes)
    filtered = work / "roads.osm.xml"
    writer = osmium.SimpleWriter(str(filtered))
    for obj in osmium.FileProcessor(str(CUT)):
        if (obj.is_node() and obj.id in refs) or (obj.is_way() and obj.id in ways):
            writer.add(obj)
        elif obj.is_relation() and obj.tags.get("type") == "restriction" and all(
                m.type != "w" or m.ref in ways for m in obj.members):
            writer.add(obj)
    writer.close()
    net = work / "roads.net.xml"
    subprocess.run([sumo_binary("netconvert"), "--osm-files", str(filtered), *OSM_OPTIONS,
                    "-o", str(net)], check=True, capture_output=True)
    return sumolib.net.readNet(str(net))


def _way_tags() -> dict[int, dict[str, str]]:
    return {w.id: dict(w.tags) for w in osmium.FileProcessor(str(CUT), osmium.osm.WAY)}


def test_round_trip_ttt_equals_sumo_statistics(helsinki: Path, tmp_path: Path) -> None:
    scenario = load_scenario(helsinki)
    stats_file = tmp_path / "stats.xml"
    env = RoutingEnv(scenario, EnvConfig(beta=0.0, sumo=SumoOptions(
        extra_args=("--statistic-output", str(stats_file)))))
    try:
        result = run_episode(env, make_policy("shortest", scenario), seed=2, mean_demand=True)
    finally:
        env.close()
    stats = trip_statistics(stats_file)
    assert result.vehicles == stats["count"] == result.arrived > 0
    assert stats["teleports_total"] == 0
    assert result.ttt == pytest.approx(stats["totalTravelTime"] + stats["totalDepartDelay"],
                                       abs=1e-6)


def test_lengths_lanes_and_signals_match_netconvert_on_the_roads(
        helsinki: Path, reference: sumolib.net.Net) -> None:
    scenario = load_scenario(helsinki)
    assert set(scenario.network.edges) == {e.getID() for e in reference.getEdges()}
    for edge in reference.getEdges():
        mine = scenario.network.edges[edge.getID()]
        assert mine.length == pytest.approx(edge.getLength(), abs=0.005), edge.getID()
        assert (mine.lanes, mine.speed) == (edge.getLaneNumber(), edge.getSpeed())
    built = sumolib.net.readNet(str(scenario.network.net_file))
    signals = {t.getID() for t in reference.getTrafficLights()}
    assert signals and {t.getID() for t in built.getTrafficLights()} == signals


def test_speeds_and_lanes_follow_the_osm_tags(helsinki: Path) -> None:
    """maxspeed (km/h) -> m/s; lanes of a one-way road, lanes:forward/backward, or half the
    lanes of a two-way road."""
    tags = _way_tags()
    checked = 0
    for edge in load_scenario(helsinki).network.edges.values():
        match = re.fullmatch(r"(-?)(\d+)(#\d+)?", edge.id)
        assert match, edge.id
        way = tags[int(match.group(2))]
        assert way["highway"].removesuffix("_link") in ROADS
        assert edge.speed == round(float(way["maxspeed"]) / 3.6, 2), edge.id
        side = "lanes:backward" if match.group(1) else "lanes:forward"
        if side in way:
            lanes = int(way[side])
        elif "lanes" in way:
            lanes = int(way["lanes"]) // (1 if way.get("oneway") == "yes" else 2)
        else:
            continue
        assert edge.lanes == lanes, edge.id
        checked += 1
    assert checked >= 40


def test_fringe_demand_and_readme(helsinki: Path) -> None:
    scenario = load_scenario(helsinki)
    totals: dict[str, float] = {}
    for od in scenario.ods:
        totals[od.origin] = totals.get(od.origin, 0.0) + sum(od.demand) * 300 / 3600
    for origin, vehicles in totals.items():  # 75 veh/h per lane x 2, over 900 s
        assert vehicles == pytest.approx(
            75 * scenario.network.edges[origin].lanes * 2 * 900 / 3600), origin
    assert scenario.controlled_ods and len(scenario.observed_links) > 0
    readme = (helsinki / "README.md").read_text()
    assert "© OpenStreetMap contributors, ODbL 1.0" in readme
    assert "--tls.guess-signals true" in readme and "8 fringe zones" in readme


def test_routes_file_gives_the_demand(helsinki: Path, tmp_path: Path) -> None:
    od = load_scenario(helsinki).ods[0]
    trips = tmp_path / "user.trips.xml"
    trips.write_text(
        "<routes>\n"
        + "".join(f'    <trip id="t{i}" depart="{60 * i}" from="{od.origin}" '
                  f'to="{od.destination}"/>\n' for i in range(5))
        + f'    <flow id="f" begin="300" end="600" number="7" from="{od.origin}" '
        f'to="{od.destination}"/>\n</routes>\n')
    out = tmp_path / "routed"
    assert _import(out, CUT, "--routes", str(trips)) == 0
    scenario = load_scenario(out)
    assert [(o.id, o.demand) for o in scenario.ods] == [(od.id, (5 * 12.0, 7 * 12.0))]


def test_an_osm_xml_file_imports_like_the_pbf(helsinki: Path, tmp_path: Path) -> None:
    xml = tmp_path / "cut.osm.xml"
    writer = osmium.SimpleWriter(str(xml))
    for obj in osmium.FileProcessor(str(CUT)):
        writer.add(obj)
    writer.close()
    out = tmp_path / "from-xml"
    assert _import(out, xml, "--demand-scale", "2", "--horizon", "900",
                   "--clearance", "1800") == 0
    for name in ("net.nod.xml", "net.edg.xml", "net.con.xml", "net.tll.xml", "net.typ.xml"):
        assert (out / name).read_bytes() == (helsinki / name).read_bytes(), name


def _bad_file(tmp_path: Path, case: str) -> tuple[Path, tuple[str, ...], str]:
    if case == "missing":
        return tmp_path / "nowhere.osm.pbf", (), "no such file"
    if case == "garbage pbf":
        path = tmp_path / "garbage.osm.pbf"
        path.write_bytes(b"this is not a protocol buffer\x00\x01\x02" * 10)
        return path, (), "cannot read it as OSM data (PBF error: "
    if case == "empty extract":
        path = tmp_path / "empty.osm.xml"
        path.write_text('<?xml version="1.0"?>\n<osm version="0.6"></osm>\n')
        return path, (), "empty extract: no nodes and no ways"
    if case == "no roads of the classes":
        return CUT, ("--road-classes", "motorway,trunk"), (
            "no drivable roads: none of its 2267 ways has a highway class of motorway, trunk")
    if case == "not an osm name":
        path = tmp_path / "map.txt"
        path.write_text("x")
        return path, (), "not an OSM file name"
    raise AssertionError(case)


@pytest.mark.parametrize("case", ["missing", "garbage pbf", "empty extract",
                                  "no roads of the classes", "not an osm name"])
def test_bad_input_is_one_line_and_writes_nothing(case: str, tmp_path: Path, capsys) -> None:
    source, options, message = _bad_file(tmp_path, case)
    out = tmp_path / "out"
    assert _import(out, source, *options) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"transrl-sumo: error: {source}: ") and message in err, err
    assert err.count("\n") == 1 and not out.exists()
    assert not any(p.name.startswith(".out") for p in tmp_path.iterdir())


def test_routes_with_an_unknown_edge_are_refused(tmp_path: Path, capsys) -> None:
    trips = tmp_path / "bad.trips.xml"
    trips.write_text('<routes>\n    <trip id="t0" depart="0" from="no_such_edge" '
                     'to="also_not"/>\n</routes>\n')
    out = tmp_path / "out"
    assert _import(out, CUT, "--routes", str(trips)) == 2
    err = capsys.readouterr().err
    assert err == (f"transrl-sumo: error: {trips}: line 2: unknown edge 'no_such_edge' (not in "
                   "the network)\n")
    assert not out.exists()
