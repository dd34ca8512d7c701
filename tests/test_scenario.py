"""scenario.toml loading: the bundled format, strict validation, path sets and the build cache."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.conftest import TINY, tiny_toml
from transrl_sumo.errors import ScenarioError, UsageError
from transrl_sumo.scenario import load_scenario, resolve_scenario, scenario_directory
from transrl_sumo.scenario.build import find_sources, sources_hash
from transrl_sumo.scenario.paths import k_shortest_paths


def test_tiny_loads_with_network_attributes() -> None:
    s = load_scenario(TINY)
    assert s.timing.horizon == 240 and s.timing.cutoff == 840
    assert s.network.edges["a"].lanes == 1 and s.network.edges["b1"].speed == 12.0
    assert s.network.edges["in"].successors == ("a", "b1")
    assert s.ods[0].paths[1] == ("in", "b1", "b2", "out")
    assert s.ods[0].baseline == (1.0, 0.0) and s.ods[0].controlled
    assert s.link_params["a"].capacity == 1800.0 and s.link_params["a"].jam_density is None
    assert s.incidents[0].lanes_closed == 1 and s.incidents[0].speed == 3.0


def test_k_shortest_paths_are_ordered_by_free_flow_time(make_scenario) -> None:
    directory = make_scenario(tiny_toml(paths="k = 5"))
    s = load_scenario(directory)
    assert s.ods[0].paths == (("in", "a", "out"), ("in", "b1", "b2", "out"))
    times = [s.network.path_free_flow_time(p) for p in s.ods[0].paths]
    assert times == sorted(times)
    # overlap filter: path 2 shares 'in' and 'out' with path 1, 45 % of its length
    second = s.ods[0].paths[1]
    share = (s.network.edges["in"].length + s.network.edges["out"].length) / \
        s.network.path_length(second)
    assert 0.4 < share < 0.5
    assert len(k_shortest_paths(s.network, "in", "out", 5, max_overlap=0.5)) == 2
    assert len(k_shortest_paths(s.network, "in", "out", 5, max_overlap=0.4)) == 1


#: A hand-built net for the k-shortest search, 10 m/s everywhere, lengths given (m):
#: in(100) -> a(100) -> c(100) -> out(100) is the fastest, 40 s; a -> d(100) -> e(100) and
#: in -> b(100) -> f(200) both take 50 s to the end of out (a tie). r(200) -> back(100) lead
#: back to n0 through n1, which every path from in passes twice (no turnarounds are built).
YEN_NODES = """<nodes>
    <node id="n0" x="0" y="0"/> <node id="n1" x="100" y="0"/> <node id="n2" x="200" y="0"/>
    <node id="n3" x="200" y="-100"/> <node id="n4" x="300" y="0"/> <node id="n5" x="250" y="80"/>
    <node id="n6" x="400" y="0"/>
</nodes>"""
YEN_EDGES = """<edges>
    <edge id="in" from="n0" to="n1" speed="10" length="100"/>
    <edge id="a" from="n1" to="n2" speed="10" length="100"/>
    <edge id="b" from="n1" to="n3" speed="10" length="100"/>
    <edge id="c" from="n2" to="n4" speed="10" length="100"/>
    <edge id="d" from="n2" to="n5" speed="10" length="100"/>
    <edge id="e" from="n5" to="n4" speed="10" length="100"/>
    <edge id="f" from="n3" to="n4" speed="10" length="200"/>
    <edge id="out" from="n4" to="n6" speed="10" length="100"/>
    <edge id="r" from="n4" to="n1" speed="10" length="200"/>
    <edge id="back" from="n1" to="n0" speed="10" length="100"/>
</edges>"""


def _yen_scenario(directory: Path, destination: str) -> Path:
    (directory / "yen.nod.xml").write_text(YEN_NODES)
    (directory / "yen.edg.xml").write_text(YEN_EDGES)
    (directory / "scenario.toml").write_text(
        'name = "yen"\n[timing]\ninterval = 60\nintervals = 1\nclearance = 60\n'
        f'[[od]]\nid = "x"\norigin = "in"\ndestination = "{destination}"\ndemand = [60.0]\n'
        'k = 5\nmax_overlap = 1.0\n')
    return directory


def test_k_shortest_paths_by_hand_with_a_tie(tmp_path: Path) -> None:
    s = load_scenario(_yen_scenario(tmp_path, "out"))
    fastest, via_d, via_b = ("in", "a", "c", "out"), ("in", "a", "d", "e", "out"), \
        ("in", "b", "f", "out")
    assert [s.network.path_free_flow_time(p) for p in (fastest, via_d, via_b)] == [40, 50, 50]
    # the tie: both 50 s ways are spurs of the fastest path; the one leaving it at an earlier
    # edge (in -> b) is found first and comes first, though ("in", "a", ...) sorts first
    assert s.ods[0].paths == (fastest, via_b, via_d)
    net = s.network
    assert k_shortest_paths(net, "in", "out", 2, max_overlap=1.0) == (fastest, via_b)
    # overlap: via_b shares in, out with the fastest path (200 of 500 m), via_d in, a, out (300)
    assert k_shortest_paths(net, "in", "out", 3, max_overlap=0.5) == (fastest, via_b)
    assert k_shortest_paths(net, "in", "out", 3, max_overlap=0.3) == (fastest,)
    # max_candidates bounds the candidates looked at, whatever k
    assert k_shortest_paths(net, "in", "out", 3, max_overlap=1.0, max_candidates=2) == (fastest,
                                                                                     via_b)
    assert k_shortest_paths(net, "a", "out", 3, max_overlap=1.0) == (("a", "c", "out"),
                                                                     ("a", "d", "e", "out"))
    assert k_shortest_paths(net, "out", "in", 3) == ()


def test_k_without_a_loop_free_path_is_refused(tmp_path: Path) -> None:
    directory = _yen_scenario(tmp_path, "back")
    with pytest.raises(ScenarioError, match="every path from 'in' to 'back' passes a junction"):
        load_scenario(directory)


@pytest.mark.parametrize(("replace", "message"), [
    ({"interval =": "interval = 0"}, "timing.interval must be positive"),
    ({"intervals": "intervals = 2.5"}, "timing.intervals must be an integer"),
    ({"scale": "scale = -1.0"}, "reward.scale must be positive"),
    ({"demand": "demand = [600.0, -1.0, 1800.0, 300.0]"}, "od[0].demand[1] must not be negative"),
    ({"demand": "demand = [600.0, nan, 1800.0, 300.0]"}, "od[0].demand[1] must be finite"),
    ({"demand": "demand = [600.0, inf, 1800.0, 300.0]"}, "od[0].demand[1] must be finite"),
    ({"demand": "demand = [600.0, 1800.0]"}, "demand has 2 values but timing.intervals is 4"),
    ({"origin": 'origin = "nowhere"'}, "origin edge 'nowhere' is not in the network"),
    ({"origin": 'origin = "out"', "destination": 'destination = "in"'},
     "destination 'in' cannot be reached from 'out'"),
    ({"destination": 'destination = "in"'}, "origin and destination are the same edge"),
    ({"paths": 'paths = [["in", "b2", "out"]]'}, "paths[0]: edge 'in' is not connected to 'b2'"),
    ({"paths": 'paths = [["in", "zz", "out"]]'}, "paths[0]: unknown edge 'zz'"),
    ({"paths": 'paths = [["in", "a"]]'}, "must start at 'in' and end at 'out'"),
    ({"paths": 'paths = [["in", "a", "out"], ["in", "a", "out"]]'}, "repeats an earlier path"),
    ({"links = ": 'links = ["a", "ghost"]'}, "observe.links[1]: unknown edge 'ghost'"),
    ({"[links__a]": "[links.ghost]"}, "links.ghost: unknown edge 'ghost'"),
    ({"capacity": "capacity = 0.0"}, "links.a.capacity must be positive"),
    ({"capacity": "capacity = 1800.0\ndischarge_capacity = 1900.0"},
     "links.a: discharge_capacity (1900) must not exceed capacity (1800)"),
    ({"lanes_closed": "lanes_closed = 2"}, "lanes_closed must be less than the 2 lane(s)"),
    ({"end = ": "end = 10"}, "end (10 s) must be after start (30 s)"),
    ({"name": 'nmae = "typo"'}, "unknown key 'nmae'"),
    ({"clearance": "clearance = 600\nwarmup = 3"}, "timing: unknown key 'warmup'"),
    ({"paths": 'paths = [["in", "a", "out"]]\nk = 2'}, "exactly one of 'paths'"),
])
def test_invalid_scenarios_name_file_and_problem(make_scenario, replace, message) -> None:
    directory = make_scenario(tiny_toml(**replace))
    with pytest.raises(ScenarioError) as info:
        load_scenario(directory)
    text = str(info.value)
    assert text.startswith(str(directory / "scenario.toml")), text
    assert message in text, text
    assert "\n" not in text


def test_toml_syntax_error_and_missing_file(make_scenario, tmp_path: Path) -> None:
    directory = make_scenario("[timing\ninterval = 1\n")
    with pytest.raises(ScenarioError, match="invalid TOML"):
        load_scenario(directory)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ScenarioError, match="missing scenario.toml"):
        load_scenario(empty)


def test_netconvert_error_is_one_line(make_scenario) -> None:
    directory = make_scenario()
    edges = directory / "tiny.edg.xml"
    edges.write_text(edges.read_text().replace('to="n2"', 'to="n9"', 1))
    with pytest.raises(ScenarioError) as info:
        load_scenario(directory)
    assert "netconvert failed" in str(info.value) and "\n" not in str(info.value)


def test_build_is_cached_by_source_content(make_scenario) -> None:
    first = load_scenario(make_scenario())
    stamp = os.stat(first.network.net_file).st_mtime_ns
    second = load_scenario(make_scenario())  # same content, other directory
    assert second.network.net_file == first.network.net_file
    assert os.stat(second.network.net_file).st_mtime_ns == stamp
    changed = make_scenario()
    edges = changed / "tiny.edg.xml"
    edges.write_text(edges.read_text().replace('speed="12"', 'speed="13"'))
    assert sources_hash(find_sources(changed)) != sources_hash(find_sources(TINY))
    assert load_scenario(changed).network.net_file != first.network.net_file


def test_resolve_bundled_name_or_path() -> None:
    assert scenario_directory(TINY) == TINY
    assert scenario_directory("two-route").name == "two-route"
    with pytest.raises(UsageError, match="unknown network 'nope'"):
        resolve_scenario("nope")


@pytest.mark.parametrize(("replace", "message"), [
    ({"interval =": "interval = 700000"},
     "timing.interval must be at most 604800 s (7 days, the longest episode), got 700000"),
    ({"clearance": "clearance = 604800"},
     "timing: horizon (interval x intervals = 240 s) + clearance (604800 s) = 605040 s exceeds "
     "604800 s"),
    ({"demand": "demand = [600.0, 1e6, 1800.0, 300.0]"},
     "od[0].demand[1] must be at most 100000 veh/h, got 1e+06"),
    ({"scale": "scale = 1e9"}, "reward.scale must be at most 1e+06 veh, got 1e+09"),
    ({"paths": "k = 50"}, "od[0].k must be at most 20 paths, got 50"),
    ({"capacity": "capacity = 1e9"}, "links.a.capacity must be at most 5000 veh/h/lane"),
    ({"capacity": "capacity = 1800.0\ndischarge_capacity = 9000.0"},
     "links.a.discharge_capacity must be at most 5000 veh/h/lane, got 9000"),
    ({"capacity": "capacity = 1800.0\njam_density = 1e4"},
     "links.a.jam_density must be at most 500 veh/km/lane, got 10000"),
    ({"capacity": "free_flow_speed = 0.5"},
     "links.a.free_flow_speed must be in [1, 100] m/s, got 0.5"),
    ({"capacity": "free_flow_speed = 1e9"},
     "links.a.free_flow_speed must be in [1, 100] m/s, got 1e+09"),
    ({"speed = ": "speed = 1e9"},
     "incident[0] (crash): speed must be in (0, 12] m/s (the speed limit of 'b1'), got 1e+09"),
    ({"speed = ": "speed = 0"},
     "incident[0] (crash): speed must be in (0, 12] m/s (the speed limit of 'b1'), got 0"),
    ({"end = ": "end = 5000"},
     "incident[0] (crash): end must be at most the episode cut-off (840 s = horizon + "
     "clearance), got 5000 s"),
])
def test_numbers_out_of_bounds_name_the_bound(make_scenario, replace, message) -> None:
    directory = make_scenario(tiny_toml(**replace))
    with pytest.raises(ScenarioError) as info:
        load_scenario(directory)
    text = str(info.value)
    assert text.startswith(f"{directory / 'scenario.toml'}: {message}"), text
    assert "\n" not in text


@pytest.mark.parametrize(("speed", "shown"), [("0", "0"), ("0.5", "0.5"), ("250", "250")])
def test_edge_speed_out_of_bounds_names_the_edges_file(make_scenario, speed, shown) -> None:
    directory = make_scenario()
    edges = directory / "tiny.edg.xml"
    edges.write_text(edges.read_text().replace('"b2" from="n3" to="n2" numLanes="2" speed="12"',
                                               f'"b2" from="n3" to="n2" numLanes="2" '
                                               f'speed="{speed}"'))
    with pytest.raises(ScenarioError) as info:
        load_scenario(directory)
    assert str(info.value) == (f"{edges}: edge 'b2' has speed {shown} m/s; edge speeds must be "
                               "in [1, 100] m/s")
