"""`transrl-sumo import sumo`: SUMO networks and their routes, trips and flows; signal programs.

Fixtures (tests/data/import, see its README): `sumo-tiny/` is hand-made: `tiny.net.xml` (W -> A
-> B -> E with an alternative A -> N -> B, a side entry S -> A, a traffic light at A; built with
`--junctions.corner-detail 0`, so a plain rebuild would change the lengths), `routes.rou.xml`
(vehicles, a route distribution, three kinds of flows, a person to ignore) and
`trips.trips.xml` (trips and a random flow). `sumo-rl-2x2/` is the 2x2 signalised grid of
sumo-rl (MIT) with its four random flows.

Hand counts (interval 300 s, horizon 900 s), vehicles per interval:

- in -> out: v0 (0 s), v1 (10 s) | v2 (310.5 s) | -, f_up (vehsPerHour 120: every 30 s from
  0 to 870 s: 10, 10, 10), f_num (15 over [300, 600)): 12, 26, 10 = 48. Routes: r_mid 1 + 1 + 15
  = 17, r_up 1 + 30 = 31.
- side -> out: v4 (20 s) and v3 (600 s) on side_mix (3 : 1 over mid and up), f_side (period 60
  over [0, 600): 5, 5) on up, f_random (probability 0.02/s over [0, 900): 6, 6, 6 on average)
  as trips on the shortest path (mid: 984 m at 13.89 m/s beats up + down): 12, 11, 7 = 30.
  On mid: 0.75 * 2 + 18 = 19.5; on up: 0.25 * 2 + 10 = 10.5.
- in -> down: t0 (5 s), t1 (400 s): 1, 1, 0 = 2.
"""

from __future__ import annotations

import shlex
import shutil
from pathlib import Path

import pytest

from tests.sumo_stats import trip_statistics
from transrl_sumo.cache import cache_key, file_digest
from transrl_sumo.cli import main
from transrl_sumo.policies import make_policy
from transrl_sumo.policies.rollout import run_episode
from transrl_sumo.scenario import load_scenario
from transrl_sumo.scenario.build import (
    NETCONVERT_OPTIONS,
    NETS,
    _sumo_version,
    find_sources,
    sources_hash,
)
from transrl_sumo.sumo import EnvConfig, RoutingEnv, SumoOptions

DATA = Path(__file__).parent / "data" / "import"
TINY = DATA / "sumo-tiny"
GRID = DATA / "sumo-rl-2x2"
NETWORKS = Path(__file__).resolve().parents[1] / "networks"
#: pair -> vehicles per 300 s interval, by hand (module docstring)
COUNTS = {"in__out": (12, 26, 10), "side__out": (12, 11, 7), "in__down": (1, 1, 0)}


def _import(out: Path, net: Path, *options: str) -> int:
    return main(["import", "sumo", str(net), *options, "--out", str(out)])


def _routes(*names: str) -> list[str]:
    return [word for name in names for word in ("--routes", str(TINY / name))]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("imported") / "tiny"
    assert _import(out, TINY / "tiny.net.xml", *_routes("routes.rou.xml", "trips.trips.xml"),
                   "--max-ods", "1", "--clearance", "1200") == 0
    return out


@pytest.fixture(scope="module")
def grid(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("imported") / "grid"
    assert _import(out, GRID / "2x2.net.xml", "--routes", str(GRID / "2x2.rou.xml"),
                   "--horizon", "600", "--clearance", "1200") == 0
    return out


def _source_edges(net: Path) -> dict[str, tuple[float, float, int]]:
    """edge -> (length of lane 0 m, fastest lane m/s, lanes) of a .net.xml, via sumolib."""
    import sumolib

    return {e.getID(): (e.getLength(), max(lane.getSpeed() for lane in e.getLanes()),
                        e.getLaneNumber()) for e in sumolib.net.readNet(str(net)).getEdges()}


def _round_trip(directory: Path, tmp_path: Path, policy: str) -> tuple[float, dict, int]:
    scenario = load_scenario(directory)
    stats_file = tmp_path / "stats.xml"
    env = RoutingEnv(scenario, EnvConfig(beta=0.0, sumo=SumoOptions(
        extra_args=("--statistic-output", str(stats_file)))))
    try:
        result = run_episode(env, make_policy(policy, scenario), seed=1, mean_demand=True)
    finally:
        env.close()
    assert result.arrived == result.vehicles
    return result.ttt, trip_statistics(stats_file), result.vehicles


def test_tiny_demand_counts_routes_and_background_match_the_files(tiny: Path) -> None:
    scenario = load_scenario(tiny)
    assert [od.id for od in scenario.ods] == list(COUNTS)  # most vehicles first
    for od in scenario.ods:
        assert od.demand == pytest.approx([c * 12.0 for c in COUNTS[od.id]])  # veh/h per 300 s
    main_od, side, down = scenario.ods
    # --max-ods 1: only in -> out has k paths and is controlled
    assert main_od.controlled and main_od.paths == (("in", "mid", "out"),
                                                    ("in", "up", "down", "out"))
    # background ODs: their given routes, baseline = shares of their vehicles
    assert not side.controlled and side.paths == (("side", "mid", "out"),
                                                  ("side", "up", "down", "out"))
    assert side.baseline == pytest.approx((19.5 / 30, 10.5 / 30))
    assert not down.controlled and down.paths == (("in", "up", "down"),) and down.baseline == (
        1.0,)
    readme = (tiny / "README.md").read_text()
    assert "3 edge pairs, 80.0 vehicles" in readme and "(1 kept, controllable)" in readme
    assert "2 kept." in readme


def test_begin_makes_a_later_sumo_time_the_scenarios_start(tmp_path: Path, capsys) -> None:
    """Trips at 7205, 7210 and 7500 s (SUMO scenarios often start at e.g. 25200 s = 7:00):
    without --begin the scenario starts at 7200 s (the first departure rounded down to the
    300 s interval), so 2 + 1 vehicles fall in its two intervals, not in intervals 24 and 25 of
    a 7800 s horizon; --begin 7500 leaves the first two out and counts them."""
    trips = tmp_path / "late.trips.xml"
    trips.write_text("<routes>\n" + "".join(
        f'    <trip id="t{i}" depart="{t}" from="in" to="out"/>\n'
        for i, t in enumerate((7205, 7210, 7500))) + "</routes>\n")
    out = tmp_path / "late"
    assert _import(out, TINY / "tiny.net.xml", "--routes", str(trips)) == 0
    (od,) = load_scenario(out).ods
    assert od.demand == pytest.approx([2 * 12.0, 1 * 12.0])  # veh/h per 300 s interval
    readme = (out / "README.md").read_text()
    assert "horizon of 600 s from SUMO time 7200 s (--begin: the first departure" in readme
    assert _import(out, TINY / "tiny.net.xml", "--routes", str(trips), "--begin", "7500") == 0
    (od,) = load_scenario(out).ods
    assert od.demand == pytest.approx([12.0])
    assert "Left out: 2.0 vehicles departing before the scenario's 0 s." in (
        out / "README.md").read_text()
    # a --begin after every departure: one line naming the demand file, nothing written
    capsys.readouterr()
    assert _import(tmp_path / "none", TINY / "tiny.net.xml", "--routes", str(trips),
                   "--begin", "9000") == 2
    assert capsys.readouterr().err.strip().endswith(
        f"{trips}: no vehicle of the demand files departs in [9000, 9300) s of SUMO time "
        "(--begin, --horizon) on two different edges")
    assert not (tmp_path / "none").exists()
    capsys.readouterr()  # --begin without --routes: one line
    assert _import(tmp_path / "fringe", TINY / "tiny.net.xml", "--begin", "60") == 2
    assert "--begin only applies with --routes" in capsys.readouterr().err
    assert not (tmp_path / "fringe").exists()


def test_tiny_round_trip_ttt_equals_sumo_statistics(tiny: Path, tmp_path: Path) -> None:
    ttt, stats, vehicles = _round_trip(tiny, tmp_path, "constant:0.5,0.5")
    assert vehicles == 80 == stats["count"] and stats["teleports_total"] == 0
    assert ttt == pytest.approx(stats["totalTravelTime"] + stats["totalDepartDelay"], abs=1e-6)


def test_tiny_lengths_speeds_lanes_and_signals_match_the_source(tiny: Path) -> None:
    import sumolib

    scenario = load_scenario(tiny)
    source = _source_edges(TINY / "tiny.net.xml")
    assert set(scenario.network.edges) == set(source)
    for edge_id, (length, speed, lanes) in source.items():
        edge = scenario.network.edges[edge_id]
        assert (edge.length, edge.speed, edge.lanes) == (length, speed, lanes), edge_id
    assert source["mid"] == (984.26, 13.89, 1)  # a value read off the file by hand
    built = sumolib.net.readNet(str(scenario.network.net_file))
    assert [t.getID() for t in built.getTrafficLights()] == ["A"]  # still signalised
    assert sorted(p.name for p in tiny.iterdir()) == [
        "README.md", "net.con.xml", "net.edg.xml", "net.nod.xml", "net.tll.xml",
        "scenario.toml"]


def test_grid_round_trip_lengths_and_random_flows(grid: Path, tmp_path: Path) -> None:
    scenario = load_scenario(grid)
    # four flows of probability 0.1 per s: 30 vehicles per 300 s interval on average each
    assert {od.id: od.demand for od in scenario.ods} == {
        pair: (360.0, 360.0) for pair in ("-h11__-h13", "-h21__-h23", "-v11__-v13",
                                          "-v21__-v23")}
    assert all(od.controlled and len(od.paths) == 2 for od in scenario.ods)
    source = _source_edges(GRID / "2x2.net.xml")
    for edge_id, (length, speed, lanes) in source.items():
        edge = scenario.network.edges[edge_id]
        assert (edge.length, edge.speed, edge.lanes) == (length, speed, lanes), edge_id
    assert "Left out: 39760.0 vehicles departing at or after the horizon" in (
        grid / "README.md").read_text()  # 4 x 0.1 x (100000 - 600)
    # straight through (the detours around the centre block, driven by all four flows at
    # once, lock each other at the signals: a gridlock SUMO really has)
    ttt, stats, vehicles = _round_trip(grid, tmp_path, "shortest")
    assert vehicles == 240 == stats["count"] and stats["teleports_total"] == 0
    assert ttt == pytest.approx(stats["totalTravelTime"] + stats["totalDepartDelay"], abs=1e-6)


def test_readme_command_repeats_the_import(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    shutil.copytree(tiny, out)
    command = (out / "README.md").read_text().split("```sh\n", 1)[1].split("\n```", 1)[0]
    words = shlex.split(command)
    assert words.count("--routes") == 2
    words[words.index("--out") + 1] = str(out)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.name != "README.md"}
    (out / "scenario.toml").write_text("# written by transrl-sumo import; importing into this "
                                       "directory again replaces it\n")
    assert main(words[1:]) == 0
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.name != "README.md"}
    assert after == before  # the same network and scenario, byte for byte (README: --out)


def test_without_routes_fringe_zones_get_the_stated_demand(tmp_path: Path) -> None:
    out = tmp_path / "fringe"
    assert _import(out, GRID / "2x2.net.xml", "--zones", "4", "--demand-scale", "0.5") == 0
    scenario = load_scenario(out)
    by_origin: dict[str, float] = {}
    for od in scenario.ods:
        by_origin[od.origin] = by_origin.get(od.origin, 0.0) + sum(od.demand) * 300 / 3600
    # each zone's origin edge (2 lanes) sends 75 veh/h per lane x 0.5 over the 1 h horizon
    assert by_origin and all(v == pytest.approx(75 * 2 * 0.5) for v in by_origin.values())
    assert len(by_origin) == 4 and "fringe zones" in (out / "README.md").read_text()


def test_signal_programs_are_part_of_the_cache_key(tiny: Path, tmp_path: Path) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(tiny, copy)
    before = sources_hash(find_sources(copy))
    tll = copy / "net.tll.xml"
    tll.write_text(tll.read_text().replace('duration="', 'duration="1', 1))
    assert find_sources(copy).tllogics == tll and sources_hash(find_sources(copy)) != before


@pytest.mark.parametrize("network", ["two-route", "corridor"])
def test_bundled_networks_keep_their_cache_keys(network: str) -> None:
    sources = find_sources(NETWORKS / network)
    assert sources.tllogics is None and sources.types is None
    old = cache_key(NETS, {  # the key as it was before signal programs were supported
        "netconvert": list(NETCONVERT_OPTIONS), "sumo": _sumo_version(),
        "nodes": file_digest(sources.nodes), "edges": file_digest(sources.edges),
        "connections": None if sources.connections is None else file_digest(sources.connections),
    })
    assert sources_hash(sources) == old


def _bad(tmp_path: Path, name: str, old: str, new: str) -> Path:
    """A copy of a tiny demand file with one replacement."""
    path = tmp_path / name
    text = (TINY / name).read_text()
    assert text.count(old) == 1, old
    path.write_text(text.replace(old, new))
    return path


BAD_ROUTES = {
    "unknown edge": ("routes.rou.xml", 'edges="in mid out"/>\n    <route id="r_up"',
                     'edges="in mid outer"/>\n    <route id="r_up"',
                     "line 11: unknown edge 'outer' (not in the network)"),
    "unknown trip edge": ("trips.trips.xml", 'from="in" to="down"/>\n    <trip id="t1"',
                          'from="nowhere" to="down"/>\n    <trip id="t1"',
                          "line 4: unknown edge 'nowhere'"),
    "disconnected route": ("routes.rou.xml", 'edges="in up down out"/>\n    <routeD',
                           'edges="in down out"/>\n    <routeD',
                           "line 12: the route cannot be driven in the network (edge 'in' is "
                           "not connected to 'down')"),
    "unknown route id": ("routes.rou.xml", 'depart="0" route="r_mid"', 'depart="0" route="r_x"',
                         "line 11: vehicle 'v0': unknown route 'r_x'"),
    "bad xml": ("trips.trips.xml", "</routes>", "</route>",
                "line 7: not valid XML (mismatched tag)"),
    "flow without rate": ("routes.rou.xml", ' vehsPerHour="120"', "",
                          "line 18: flow 'f_up': give exactly one of vehsPerHour, period"),
    "bad depart": ("trips.trips.xml", 'depart="5"', 'depart="soon"',
                   "line 4: depart='soon' is not a number"),
    "taz trip": ("trips.trips.xml", 'from="in" to="down"/>\n    <trip id="t1"',
                 'fromTaz="z1" toTaz="z2"/>\n    <trip id="t1"',
                 "line 4: trip 't0': fromTaz is not supported"),
}


@pytest.mark.parametrize("case", list(BAD_ROUTES))
def test_bad_demand_file_is_one_line_naming_file_and_line(case: str, tmp_path: Path,
                                                          capsys) -> None:
    name, old, new, message = BAD_ROUTES[case]
    bad = _bad(tmp_path, name, old, new)
    out = tmp_path / "out"
    assert _import(out, TINY / "tiny.net.xml", "--routes", str(bad)) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"transrl-sumo: error: {bad}: ") and message in err, err
    assert err.count("\n") == 1 and not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == [name]  # no temporary left beside --out


@pytest.mark.parametrize("which", ["net", "routes"])
def test_a_missing_file_is_one_line(which: str, tmp_path: Path, capsys) -> None:
    missing = tmp_path / ("nowhere.net.xml" if which == "net" else "nowhere.rou.xml")
    net = missing if which == "net" else TINY / "tiny.net.xml"
    assert _import(tmp_path / "out", net, "--routes", str(missing if which == "routes" else
                                                           TINY / "trips.trips.xml")) == 2
    assert capsys.readouterr().err == f"transrl-sumo: error: {missing}: no such file\n"
    assert not (tmp_path / "out").exists()


def test_a_net_netconvert_cannot_read_is_one_line(tmp_path: Path, capsys) -> None:
    net = tmp_path / "broken.net.xml"
    net.write_text("<net><edge id='a' from='x' to='y'><lane id='a_0' length='zz'/></edge>")
    assert _import(tmp_path / "out", net) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"transrl-sumo: error: {net}: netconvert cannot convert it: ")
    assert err.count("\n") == 1 and not (tmp_path / "out").exists()


def test_trips_without_a_path_are_left_out_and_counted(tmp_path: Path) -> None:
    trips = tmp_path / "mixed.trips.xml"
    trips.write_text('<routes>\n    <trip id="a" depart="0" from="in" to="out"/>\n'
                     '    <trip id="b" depart="1" from="out" to="in"/>\n'  # out leads nowhere
                     '    <trip id="c" depart="2" from="down" to="side"/>\n</routes>\n')
    out = tmp_path / "mixed"
    assert _import(out, TINY / "tiny.net.xml", "--routes", str(trips), "--horizon", "300") == 0
    assert [(od.id, od.demand) for od in load_scenario(out).ods] == [("in__out", (12.0,))]
    assert ("Left out: 2.0 vehicles of trips without a path in the network (2 whole pairs"
            in (out / "README.md").read_text())


def _typed_routes(tmp_path: Path, vtype: str) -> Path:
    """60 vehicles of type ``short`` (a flow) and one untyped vehicle on the tiny net."""
    routes = tmp_path / "typed.rou.xml"
    routes.write_text(f"""<routes>
    {vtype}
    <route id="r" edges="in mid out"/>
    <vehicle id="plain" depart="5" route="r"/>
    <flow id="f" type="short" route="r" begin="0" end="600" vehsPerHour="360"/>
</routes>
""")
    return routes


def test_the_most_used_vehicle_type_becomes_the_scenarios_car(tmp_path: Path) -> None:
    routes = _typed_routes(tmp_path, '<vType id="short" length="4.3" minGap="1.5" '
                                     'sigma="0.3" carFollowModel="IDM"/>')
    out = tmp_path / "typed"
    assert _import(out, TINY / "tiny.net.xml", "--routes", str(routes)) == 0
    text = (out / "scenario.toml").read_text()
    assert "[vehicle]\nlength = 4.3\nmin_gap = 1.5\nsigma = 0.3\n" in text
    car = load_scenario(out).vehicle
    assert (car.length, car.min_gap, car.sigma, car.tau) == (4.3, 1.5, 0.3, 1.0)
    readme = (out / "README.md").read_text()
    assert ("Vehicles: the most used type 'short' (60 of 61 vehicles) as `[vehicle]` "
            "(length=4.3, minGap=1.5, sigma=0.3); every vehicle of the scenario is that car "
            "(its car-following model IDM is not carried: Krauss).") in readme


def test_a_truck_type_or_no_type_keeps_sumos_default_car(tmp_path: Path, tiny: Path) -> None:
    routes = _typed_routes(tmp_path, '<vType id="short" vClass="truck" length="12"/>')
    out = tmp_path / "trucks"
    assert _import(out, TINY / "tiny.net.xml", "--routes", str(routes)) == 0
    assert "[vehicle]" not in (out / "scenario.toml").read_text()
    assert load_scenario(out).vehicle.is_default
    assert ("the most used type 'short' (60 of 61 vehicles) is a truck; the scenario inserts "
            "SUMO's default passenger car instead.") in (out / "README.md").read_text()
    # the tiny fixture's own type "car" is a passenger car without attributes: the default
    assert "[vehicle]" not in (tiny / "scenario.toml").read_text()
    assert "Vehicles: SUMO's default car" in (tiny / "README.md").read_text()
