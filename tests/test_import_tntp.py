"""`transrl-sumo import tntp`: the TNTP reader, the importer core and the round trip in SUMO.

The hand-made fixture tests/data/import/tntp-tiny (feet, minutes, veh/h): zones 1, 2, 3 (FIRST
THRU NODE 4); OD 1 -> 2 has a fast route 4-5-7 with a one-lane bottleneck 5-7 and a slow route
4-6-7; a faster shortcut 4-3-7 crosses zone 3 and must never be used by 1 -> 2.
"""

from __future__ import annotations

import json
import math
import shlex
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from tests.sumo_stats import trip_statistics
from transrl_sumo.cli import main
from transrl_sumo.ctm.network import link_fundamental_diagram
from transrl_sumo.demand import realise_demand
from transrl_sumo.importers.registry import FORMATS
from transrl_sumo.policies import make_policy
from transrl_sumo.policies.rollout import run_episode
from transrl_sumo.scenario import load_scenario
from transrl_sumo.sumo import EnvConfig, RoutingEnv, SumoOptions

DATA = Path(__file__).parent / "data" / "import"
TINY = DATA / "tntp-tiny"
FT = 0.3048  # m
#: link -> (length ft, free-flow time min, capacity veh/h, lanes by the 1800 veh/h/lane rule)
LINKS = {"1_4": (2640, 0.5, 5400, 3), "4_5": (5280, 1.0, 3600, 2), "5_7": (5280, 1.0, 1800, 1),
         "4_6": (5280, 2.0, 2000, 1), "6_7": (5280, 2.0, 2700, 2), "7_2": (2640, 0.5, 5400, 3),
         "4_3": (2640, 0.25, 1800, 1), "3_7": (2640, 0.25, 4500, 3)}
#: OD -> trips (veh) in tiny_trips.tntp
TRIPS = {"1-2": 1500.0, "1-3": 200.0, "3-2": 100.0}
#: the round trip's options: 3 intervals of 300 s, 40 % of the trips
ROUND_TRIP = ("--horizon", "900", "--demand-scale", "0.4", "--clearance", "1800",
              "--connector-lanes", "capacity")


def _import(out: Path, *options: str, net: Path = TINY / "tiny_net.tntp",
            trips: Path = TINY / "tiny_trips.tntp", nodes: Path | None = TINY / "tiny_node.tntp"
            ) -> int:
    node_option = () if nodes is None else ("--nodes", str(nodes))
    return main(["import", "tntp", str(net), str(trips), *node_option, *options,
                 "--out", str(out)])


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("imported") / "tiny"
    assert _import(out, *ROUND_TRIP) == 0
    return out


def test_round_trip_ttt_equals_sumo_statistics(tiny: Path, tmp_path: Path) -> None:
    scenario = load_scenario(tiny)
    stats_file = tmp_path / "stats.xml"
    env = RoutingEnv(scenario, EnvConfig(beta=0.0, sumo=SumoOptions(
        extra_args=("--statistic-output", str(stats_file)))))
    try:  # half of 1 -> 2 on each route: both routes and the bottleneck carry traffic
        result = run_episode(env, make_policy("constant:0.5,0.5", scenario), seed=3,
                             mean_demand=True)
    finally:
        env.close()
    stats = trip_statistics(stats_file)
    assert result.vehicles == 600 + 80 + 40 == stats["count"] == result.arrived
    assert stats["teleports_total"] == 0
    assert result.ttt == pytest.approx(stats["totalTravelTime"] + stats["totalDepartDelay"],
                                       abs=1e-6)


def test_lengths_speeds_lanes_and_ctm_capacities_follow_the_lane_rule(tiny: Path) -> None:
    scenario = load_scenario(tiny)
    for link, (length_ft, fft_min, capacity, lanes) in LINKS.items():
        edge = scenario.network.edges[link]
        assert edge.lanes == lanes, link
        assert edge.length == pytest.approx(round(length_ft * FT, 2), abs=1e-9)
        assert edge.speed == pytest.approx(round(length_ft * FT / (fft_min * 60), 2), abs=1e-9)
        # CTM capacity per lane = TNTP capacity / lanes: the link keeps its capacity exactly
        assert link_fundamental_diagram(scenario, link).capacity * 3600 == pytest.approx(capacity)
    assert scenario.link_params["6_7"].capacity == 1350.0  # 2700 / round(1.5, half up) = 2
    assert scenario.link_params["3_7"].capacity == 1500.0  # 4500 / round(2.5, half up) = 3


def test_demand_totals_and_peak_profile(tiny: Path) -> None:
    scenario = load_scenario(tiny)
    assert {od.id for od in scenario.ods} == set(TRIPS)  # 2 -> 1 (zero), 2 -> 2 (intrazonal)
    for od in scenario.ods:
        vehicles = sum(od.demand) * scenario.timing.interval / 3600
        assert vehicles == pytest.approx(TRIPS[od.id] * 0.4)
    # mean 600 veh / 900 s = 2400 veh/h; interval means of 1 - 0.5 cos(2 pi t / H)
    shoulder, peak = 1 - 3 * math.sqrt(3) / (8 * math.pi), 1 + 3 * math.sqrt(3) / (4 * math.pi)
    assert scenario.od("1-2").demand == pytest.approx((2400 * shoulder, 2400 * peak,
                                                       2400 * shoulder))
    counts = realise_demand(scenario, 0.0, None).counts.sum(axis=1)
    assert dict(zip([od.id for od in scenario.ods], counts.tolist(), strict=True)) == {
        "1-2": 600, "1-3": 80, "3-2": 40}


def test_paths_never_pass_through_a_zone(tiny: Path) -> None:
    scenario = load_scenario(tiny)
    edges = scenario.network.edges
    zones = {"1", "2", "3"}
    for od in scenario.ods:
        for path in od.paths:
            inner = [edges[e].to_node for e in path[1:-2]]  # after the origin zone, before dest
            assert not zones & set(inner), (od.id, path)
    # the shortcut 4-3-7 (1.0 min) is faster than 4-5-7 (2.0 min) but crosses zone 3
    assert scenario.od("1-2").paths == (
        ("orig_1", "1_4", "4_5", "5_7", "7_2", "dest_2"),
        ("orig_1", "1_4", "4_6", "6_7", "7_2", "dest_2"))


def test_controlled_and_observed_selection(tmp_path: Path) -> None:
    out = tmp_path / "two-observed"
    assert _import(out, "--observe", "2") == 0
    scenario = load_scenario(out)
    assert [od.id for od in scenario.controlled_ods] == ["1-2"]  # the only OD with 2 paths
    # 4_5 and 5_7 carry 1 -> 2's shortest path; 4_3 and 3_7 are busier but on no controlled path
    assert scenario.observed_links == ("4_5", "5_7")


def test_readme_command_repeats_the_import_and_replaces_it(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    shutil.copytree(tiny, out)
    readme = (out / "README.md").read_text()
    command = readme.split("```sh\n", 1)[1].split("\n```", 1)[0]
    words = shlex.split(command)
    words[words.index("--out") + 1] = str(out)
    before = (out / "scenario.toml").read_text()
    (out / "scenario.toml").write_text(before.replace("controlled = true", "controlled = false"))
    assert words[:2] == ["transrl-sumo", "import"] and main(words[1:]) == 0
    assert (out / "scenario.toml").read_text() == before  # replaced, identical to the first
    assert "Lanes = max(1, round(capacity / 1800 veh/h/lane))" in readme
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again"]  # no temporary left


def test_a_foreign_out_directory_is_refused(tmp_path: Path, capsys) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    assert _import(out) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not empty and not written by `transrl-sumo import`" in err
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def test_without_node_file_a_layout_keeps_the_lengths(tmp_path: Path) -> None:
    out = tmp_path / "laid-out"
    assert _import(out, nodes=None) == 0
    scenario = load_scenario(out)
    assert scenario.network.edges["4_5"].length == pytest.approx(1609.34, abs=1e-9)
    assert "spring layout" in (out / "README.md").read_text()


def _edited(tmp_path: Path, name: str, old: str, new: str) -> Path:
    """A copy of the tiny fixture with one text replacement in file ``name``."""
    directory = tmp_path / "source"
    shutil.copytree(TINY, directory)
    path = directory / name
    text = path.read_text()
    assert text.count(old) == 1, old
    path.write_text(text.replace(old, new))
    return directory


NET, TRIP, NODE = "tiny_net.tntp", "tiny_trips.tntp", "tiny_node.tntp"
LINK_4_6 = "\t4\t6\t2000\t5280\t2.0\t0.15\t4\t2640\t0\t1\t;"
BAD_INPUT = {
    "wrong column count": (NET, LINK_4_6, LINK_4_6.replace("\t0\t1\t;", "\t0\t;"),
                           "line 12: expected 10 columns"),
    "unknown node": (NET, LINK_4_6, LINK_4_6.replace("\t6\t", "\t9\t", 1),
                     "line 12: unknown node '9' (nodes are 1..7"),
    "zero capacity": (NET, LINK_4_6, LINK_4_6.replace("2000", "0"),
                      "line 12: capacity must be a positive number, got 0"),
    "negative capacity": (NET, LINK_4_6, LINK_4_6.replace("2000", "-2000"),
                          "line 12: capacity must be a positive number, got -2000"),
    "link count": (NET, "<NUMBER OF LINKS> 8", "<NUMBER OF LINKS> 9",
                   "line 4: <NUMBER OF LINKS> is 9 but the file lists 8 links"),
    "no units": (NET, "Capacity (veh/h), Length (ft), Free Flow Time (min)", "",
                 "does not state the unit of length and free_flow_time"),
    "unknown zone": (TRIP, "    2 :     100.0;", "    4 :     100.0;",
                     "line 12: unknown zone '4' (zones are 1..3"),
    "bad trip entry": (TRIP, "    2 :     100.0;", "    2 =     100.0;",
                       "line 12: expected 'destination : flow;' entries"),
    "total flow": (TRIP, "<TOTAL OD FLOW> 1805.0", "<TOTAL OD FLOW> 1900.0",
                   "line 2: <TOTAL OD FLOW> is 1900 but the entries add up to 1805"),
    "unknown node in node file": (NODE, "7\t10000\t0\t;", "7\t10000\t0\t;\n8\t0\t0\t;",
                                  "line 9: unknown node '8'"),
    "node without coordinates": (NODE, "7\t10000\t0\t;\n", "",
                                 "no coordinates for node 7"),
    "node file columns": (NODE, "5\t6000\t1500\t;", "5\t6000\t;",
                          "line 6: expected 3 columns (node x y), found 2"),
}


@pytest.mark.parametrize("case", list(BAD_INPUT))
def test_bad_input_is_one_line_naming_file_and_line(case: str, tmp_path: Path, capsys) -> None:
    name, old, new, message = BAD_INPUT[case]
    source = _edited(tmp_path, name, old, new)
    out = tmp_path / "out"
    code = _import(out, net=source / NET, trips=source / TRIP, nodes=source / NODE)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith(f"transrl-sumo: error: {source / name}: ") and message in err, err
    assert err.count("\n") == 1 and not out.exists()


def test_an_od_without_path_names_its_trip_line(tmp_path: Path, capsys) -> None:
    source = _edited(tmp_path, NET, "\t3\t7\t4500\t2640\t0.25\t0.15\t4\t10560\t0\t1\t;\n", "")
    (source / NET).write_text((source / NET).read_text().replace("<NUMBER OF LINKS> 8",
                                                                 "<NUMBER OF LINKS> 7"))
    out = tmp_path / "out"
    assert _import(out, net=source / NET, trips=source / TRIP, nodes=source / NODE) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and not out.exists(), err
    assert f"{source / TRIP}: line 12: no path from node 3 to node 2" in err


def test_a_missing_file_is_one_line(tmp_path: Path, capsys) -> None:
    missing = tmp_path / "nowhere_net.tntp"
    assert _import(tmp_path / "out", net=missing) == 2
    err = capsys.readouterr().err
    assert err == f"transrl-sumo: error: {missing}: no such file\n"
    assert not (tmp_path / "out").exists()


def test_the_registry_describes_every_format() -> None:
    entry = FORMATS["tntp"]
    assert entry.sources == ("NET", "TRIPS") and entry.options is not None and entry.read


CUT = DATA / "tntp-anaheim-cut"


def _tntp_links(path: Path) -> list[list[str]]:
    """The link rows of a TNTP network file (10 columns, ';' dropped)."""
    text = path.read_text().split("<END OF METADATA>", 1)[1]
    return [line.replace(";", "").split() for line in text.splitlines()
            if line.strip() and not line.strip().startswith("~")]


def _haversine(a: tuple[float, float], b: tuple[float, float]) -> float:
    """Great-circle distance between (lon, lat) points in degrees, m."""
    (lon1, lat1), (lon2, lat2) = (tuple(map(math.radians, p)) for p in (a, b))
    h = (math.sin((lat2 - lat1) / 2) ** 2
         + math.cos(lat1) * math.cos(lat2) * math.sin((lon2 - lon1) / 2) ** 2)
    return 2 * 6_371_008.8 * math.asin(math.sqrt(h))


def test_anaheim_cut_units_lanes_demand_and_coordinates(tmp_path: Path) -> None:
    out = tmp_path / "cut"
    assert main(["import", "tntp", str(CUT / "anaheim-cut_net.tntp"),
                 str(CUT / "anaheim-cut_trips.tntp"), "--nodes",
                 str(CUT / "anaheim-cut_nodes.geojson"), "--demand-scale", "0.5",
                 "--connector-lanes", "capacity", "--out", str(out)]) == 0
    scenario = load_scenario(out)
    # units from <ORIGINAL HEADER>: Length (ft), Free Flow Time (min)
    for tail, head, capacity, length, fft, *_ in _tntp_links(CUT / "anaheim-cut_net.tntp"):
        edge = scenario.network.edges[f"{tail}_{head}"]
        lanes = max(1, math.floor(float(capacity) / 1800 + 0.5))
        assert edge.lanes == lanes
        assert edge.length == pytest.approx(round(float(length) * FT, 2), abs=1e-9)
        assert edge.speed == pytest.approx(round(float(length) * FT / (float(fft) * 60), 2),
                                           abs=1e-9)
        assert scenario.link_params[edge.id].capacity * lanes == pytest.approx(float(capacity))
    vehicles = sum(sum(od.demand) for od in scenario.ods) * scenario.timing.interval / 3600
    assert len(scenario.ods) == 72 and vehicles == pytest.approx(4021.8 * 0.5)
    zones = {str(z) for z in range(1, 10)}
    edges = scenario.network.edges
    assert all(not zones & {edges[e].to_node for e in path[1:-2]}
               for od in scenario.ods for path in od.paths)
    # the GeoJSON's longitude/latitude, projected: planar distances match great-circle ones
    points = {str(f["properties"]["id"]): f["geometry"]["coordinates"] for f in
              json.loads((CUT / "anaheim-cut_nodes.geojson").read_text())["features"]}
    written = {n.get("id"): (float(n.get("x")), float(n.get("y")))
               for n in ET.parse(out / "net.nod.xml").getroot().iter("node")}
    for a, b in (("1", "9"), ("2", "69"), ("10", "40")):
        assert math.dist(written[a], written[b]) == pytest.approx(
            _haversine(points[a], points[b]), rel=2e-3)


def _cut_import(out: Path, *options: str) -> Path:
    assert main(["import", "tntp", str(CUT / "anaheim-cut_net.tntp"),
                 str(CUT / "anaheim-cut_trips.tntp"), "--nodes",
                 str(CUT / "anaheim-cut_nodes.geojson"), *options, "--out", str(out)]) == 0
    return out


def _arterial_junctions(rows: list[list[str]], first_thru: int, freeway_speed: float
                        ) -> set[str]:
    """The signal rule recomputed from the TNTP rows: through nodes with no freeway link (speed
    >= freeway_speed, connectors excepted) and links from >= 3 distinct nodes entering."""
    upstream: dict[str, set[str]] = {}
    freeway_nodes: set[str] = set()
    for tail, head, _, length, fft, *_ in rows:
        upstream.setdefault(head, set()).add(tail)
        connector = min(int(tail), int(head)) < first_thru
        if not connector and float(length) * FT / (float(fft) * 60) >= freeway_speed:
            freeway_nodes |= {tail, head}
    return {n for n, tails in upstream.items()
            if int(n) >= first_thru and n not in freeway_nodes and len(tails) >= 3}


def test_signal_rule_on_the_anaheim_cut(tmp_path: Path) -> None:
    rows = _tntp_links(CUT / "anaheim-cut_net.tntp")
    expected = _arterial_junctions(rows, 10, 17.9)
    assert len(expected) >= 5  # the cut has signalised arterial junctions
    out = _cut_import(tmp_path / "signals")
    types = {n.get("id"): n.get("type")
             for n in ET.parse(out / "net.nod.xml").getroot().iter("node")}
    assert {n for n, t in types.items() if t == "traffic_light"} == expected
    built = ET.parse(load_scenario(out).network.net_file).getroot()
    assert {t.get("id") for t in built.iter("tlLogic")} == expected  # netconvert's programs
    assert f"rule arterial: {len(expected)} junctions get a traffic light" in (
        out / "README.md").read_text()
    none = _cut_import(tmp_path / "none", "--signals", "none")
    assert "traffic_light" not in (none / "net.nod.xml").read_text()


def test_controlled_ods_have_a_freeway_and_an_arterial_path(tmp_path: Path) -> None:
    out = _cut_import(tmp_path / "alternatives", "--controlled", "4")
    scenario = load_scenario(out)
    edges = scenario.network.edges
    zones = {str(z) for z in range(1, 10)}

    def freeway_share(path: tuple[str, ...]) -> float:
        real = [edges[e] for e in path
                if not ({edges[e].from_node, edges[e].to_node} & zones
                        or e.startswith(("orig_", "dest_")))]
        return sum(e.length for e in real if e.speed >= 17.9) / sum(e.length for e in real)

    controlled = scenario.controlled_ods
    assert len(controlled) == 4
    for od in controlled:
        shares = [freeway_share(p) for p in od.paths]
        assert max(shares) - min(shares) >= 0.3 - 1e-9, (od.id, shares)
    # the 4 are the ODs with most demand among those having such a pair
    def genuine(od) -> bool:
        shares = [freeway_share(p) for p in od.paths]
        return len(shares) >= 2 and max(shares) - min(shares) >= 0.3 - 1e-9
    ranked = sorted((od for od in scenario.ods if genuine(od)),
                    key=lambda od: (-sum(od.demand), od.id))
    assert {od.id for od in controlled} == {od.id for od in ranked[:4]}


def test_connectors_are_no_wider_nor_faster_than_their_road(tmp_path: Path) -> None:
    rows = _tntp_links(CUT / "anaheim-cut_net.tntp")
    lane_rule = {f"{t}_{h}": max(1, math.floor(float(c) / 1800 + 0.5)) for t, h, c, *_ in rows}
    speed = {f"{t}_{h}": float(length) * FT / (float(fft) * 60)
             for t, h, _, length, fft, *_ in rows}
    zone = {str(z) for z in range(1, 10)}
    widest: dict[str, int] = {}
    fastest: dict[str, float] = {}
    for tail, head, *_ in rows:
        if not {tail, head} & zone:
            for node in (tail, head):
                widest[node] = max(widest.get(node, 1), lane_rule[f"{tail}_{head}"])
                fastest[node] = max(fastest.get(node, 0.0), speed[f"{tail}_{head}"])
    scenario = load_scenario(_cut_import(tmp_path / "connectors"))
    narrowed = 0
    for tail, head, capacity, *_ in rows:
        if not {tail, head} & zone:
            continue
        link = f"{tail}_{head}"
        road = head if tail in zone else tail
        edge = scenario.network.edges[link]
        assert edge.lanes == min(lane_rule[link], widest[road]), link
        assert edge.speed == pytest.approx(round(min(speed[link], fastest[road]), 2), abs=1e-9)
        # the CTM capacity per lane is the lane rule's: capacity / lanes of the rule
        assert scenario.link_params[link].capacity == pytest.approx(
            float(capacity) / lane_rule[link])
        narrowed += edge.lanes < lane_rule[link]
    assert narrowed >= 3  # the cut has connectors wider than their roads


def test_single_lane_connections_keep_every_movement(tmp_path: Path) -> None:
    single = load_scenario(_cut_import(tmp_path / "single"))
    own = load_scenario(_cut_import(tmp_path / "own", "--lane-connections", "netconvert"))

    def targets(scenario) -> dict[tuple[str, str, str], list[str]]:
        found: dict[tuple[str, str, str], list[str]] = {}
        for c in ET.parse(scenario.network.net_file).getroot().iter("connection"):
            if not c.get("from").startswith(":"):
                found.setdefault((c.get("from"), c.get("fromLane"), c.get("to")), []).append(
                    c.get("toLane"))
        return found

    assert any(len(lanes) > 1 for lanes in targets(own).values())  # netconvert's own
    assert all(len(lanes) == 1 for lanes in targets(single).values())
    assert set(targets(single)) == set(targets(own))  # every lane keeps every next edge
    assert {e.id: e.successors for e in single.network.edges.values()} == {
        e.id: e.successors for e in own.network.edges.values()}
    assert (tmp_path / "single" / "net.con.xml").is_file()
    assert not (tmp_path / "own" / "net.con.xml").exists()
