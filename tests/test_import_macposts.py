"""MAC-POSTS reader: the 7-link sample (tests/data/import/macposts-7link, MIT, CMU) in SI units.

Hand-computed values: 1 mi = 1609.344 m, 1 mph = 0.44704 m/s; 0.15 mi = 241.4016 m,
45 mph = 20.1168 m/s, 200 veh/mi/lane = 124.2742 veh/km/lane; one demand entry lasts
unit_time x assign_frq = 5 x 15 = 75 s, so 100 veh per entry = 4800 veh/h.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from transrl_sumo.errors import ScenarioError
from transrl_sumo.importers.macposts import read_macposts

SAMPLE = Path(__file__).parent / "data" / "import" / "macposts-7link"
JAM = 200 / 1.609344  # veh/km per lane
FILES = ("config.conf", "MNM_input_node", "Snap_graph", "MNM_input_link", "MNM_input_od",
         "MNM_input_demand", "path_table")


def _copy(tmp_path: Path) -> Path:
    target = tmp_path / "net"
    shutil.copytree(SAMPLE, target)
    return target


def _damage(tmp_path: Path, name: str, old: str, new: str) -> Path:
    """A copy of the sample with ``old`` (occurring once) replaced by ``new`` in file ``name``."""
    directory = _copy(tmp_path)
    text = (directory / name).read_text()
    assert text.count(old) == 1, f"{old!r} occurs {text.count(old)} times in {name}"
    (directory / name).write_text(text.replace(old, new))
    return directory


def _error(directory: Path) -> str:
    with pytest.raises(ScenarioError) as info:
        read_macposts(directory)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_sample_links_in_si_units() -> None:
    net = read_macposts(SAMPLE)
    links = {link.id: link for link in net.links}
    assert len(net.nodes) == 6 and len(links) == 7
    assert [(lk.from_node, lk.to_node) for lk in net.links] == [
        ("1", "2"), ("2", "3"), ("2", "4"), ("3", "5"), ("4", "5"), ("3", "4"), ("5", "6")]
    for lid, lanes in {"2": 2, "3": 2, "4": 1, "5": 1, "6": 1}.items():
        link = links[lid]
        assert link.length == pytest.approx(241.4016, abs=1e-9)
        assert link.speed == pytest.approx(20.1168, abs=1e-9)
        assert link.capacity == 2200.0
        assert link.jam_density == pytest.approx(124.2742384, abs=1e-6)
        assert link.lanes == lanes and not link.connector


def test_sentinel_links_become_finite_connectors() -> None:
    links = {link.id: link for link in read_macposts(SAMPLE).links}
    for lid in ("1", "7"):
        link = links[lid]
        assert link.connector
        assert link.speed == pytest.approx(20.1168)  # the fastest real link
        assert link.length == 101.0  # 20.1168 m/s x unit_time 5 s = 100.584 m, rounded up
        assert link.capacity == 2200.0 and link.jam_density == pytest.approx(JAM)
    assert links["1"].lanes == 4  # feeds links 2 and 3 (2 + 2 lanes)
    assert links["7"].lanes == 2  # drains links 4 and 5 (1 + 1 lanes)


def test_sample_zones_demand_and_paths() -> None:
    net = read_macposts(SAMPLE)
    assert {n.id for n in net.nodes if n.zone} == {"1", "6"}
    assert all(n.x is None and n.y is None for n in net.nodes)
    assert net.demand_interval == 75.0
    assert len(net.demand) == 1
    od = net.demand[0]
    assert (od.origin, od.destination) == ("1", "6")  # origin id 1 -> node 1, dest id 1 -> node 6
    assert od.rates == (4800.0,) * 10
    assert sum(r * net.demand_interval / 3600 for r in od.rates) == pytest.approx(1000.0)
    assert net.paths == {("1", "6"): (("1", "2", "4", "7"), ("1", "3", "5", "7"),
                                      ("1", "2", "6", "5", "7"))}
    assert net.name == "macposts-7link"
    assert any("75 s" in note for note in net.notes)
    assert any("flow_scalar = 10" in note for note in net.notes)


def test_without_path_table_paths_are_left_to_the_writer(tmp_path: Path) -> None:
    directory = _copy(tmp_path)
    (directory / "path_table").unlink()
    assert read_macposts(directory).paths == {}


def test_multiclass_trucks_count_by_convert_factor(tmp_path: Path) -> None:
    """The MAC-POSTS multiclass 7-link files: 11 link columns, 3 node columns, car then truck."""
    directory = _copy(tmp_path)
    links = (SAMPLE / "MNM_input_link").read_text().splitlines()
    rows = [links[0]] + [line + (" 99999 99999 99999 2.1" if " 99999 " in line
                                 else " 35 1200 80 2.1") for line in links[1:]]
    (directory / "MNM_input_link").write_text("\n".join(rows) + "\n")
    nodes = (SAMPLE / "MNM_input_node").read_text().splitlines()
    (directory / "MNM_input_node").write_text(
        "\n".join([nodes[0]] + [line + " 2.1" for line in nodes[1:]]) + "\n")
    trucks = [10, 9, 15, 7, 12, 7, 8, 10, 9, 11]
    (directory / "MNM_input_demand").write_text(
        "#Origin_ID Destination_ID <car> <truck>\n1 1 " + " ".join(["100"] * 10) + " "
        + " ".join(map(str, trucks)) + "\n")
    net = read_macposts(directory)
    assert net.demand[0].rates == pytest.approx([(100 + 2.1 * t) * 48 for t in trucks])
    assert net.demand[0].rates[0] == pytest.approx(5808.0)
    assert {lk.id: lk.capacity for lk in net.links}["2"] == 2200.0  # car columns kept
    assert any("2.1 cars" in note for note in net.notes)

    mixed = (directory / "MNM_input_link").read_text().replace("80 2.1\n3 ", "80 1.5\n3 ", 1)
    (directory / "MNM_input_link").write_text(mixed)
    assert "MNM_input_link: line 3: Convert_factor 1.5 differs" in _error(directory)


def test_fixed_section_names_the_path_table_and_its_length(tmp_path: Path) -> None:
    directory = _copy(tmp_path)
    (directory / "path_table").rename(directory / "paths.txt")
    config = directory / "config.conf"
    base = config.read_text()
    config.write_text(base + "\n[FIXED]\npath_file_name = paths.txt\nnum_path = 3\n")
    assert len(read_macposts(directory).paths[("1", "6")]) == 3
    config.write_text(base + "\n[FIXED]\npath_file_name = paths.txt\nnum_path = 4\n")
    assert _error(directory) == f"{config}: line 38: num_path = 4 but paths.txt has 3 paths"
    config.write_text(base + "\n[FIXED]\npath_file_name = gone.txt\n")
    assert _error(directory).startswith(f"{directory / 'gone.txt'}: file not found")


@pytest.mark.parametrize("name", FILES[:-1])
def test_missing_file(tmp_path: Path, name: str) -> None:
    directory = _copy(tmp_path)
    (directory / name).unlink()
    assert _error(directory) == f"{directory / name}: file not found (MAC-POSTS input needs it)"


@pytest.mark.parametrize("name,old,new,expected", [
    # wrong column count
    ("MNM_input_link", "2 PQ 0.15 45 2200 200 2", "2 PQ 0.15 45 2200 200",
     "line 3: 6 columns, expected 7"),
    ("Snap_graph", "2 2 3", "2 2 3 4", "line 3: 4 columns, expected 3"),
    ("MNM_input_demand", "100 100\n", "100\n", "line 2: 11 columns, expected 12"),
    ("MNM_input_od", "1 6", "1 6 7", "line 4: 3 columns, expected 2"),
    # non-numeric values
    ("MNM_input_link", "3 PQ 0.15", "3 PQ 0.1x5", "line 4: LEN '0.1x5' is not a number"),
    ("MNM_input_demand", "1 1 100", "1 1 lots", "line 2: interval 1 'lots' is not a number"),
    ("Snap_graph", "4 3 5", "4 three 5", "line 5: node id 'three' is not an integer id"),
    # unknown node ids
    ("Snap_graph", "2 2 3", "2 2 9", "line 3: node 9 of link 2 is not in MNM_input_node"),
    ("path_table", "1 2 3 5 6", "1 2 9 5 6", "line 1: node 9 is not in MNM_input_node"),
    ("path_table", "1 2 4 5 6", "1 3 5 6", "line 2: no link from node 1 to node 3 in the graph"),
    ("path_table", "1 2 4 5 6", "2 4 5 6", "line 2: a path runs from an origin node"),
    ("MNM_input_od", "1 6", "1 9", "line 4: node 9 is not in MNM_input_node"),
    # links in one file and not the other
    ("MNM_input_link", "6 PQ", "8 PQ", "MNM_input_link: line 7: link 8 is not in Snap_graph"),
    ("Snap_graph", "7 5 6\n", "7 5 6\n8 4 3\n", "Snap_graph: line 9: link 8 is not in "
     "MNM_input_link"),
    # unusable values
    ("MNM_input_link", "2 PQ 0.15 45 2200", "2 PQ 0.15 45 0", "line 3: Cap must be > 0, got 0"),
    ("MNM_input_link", "4 PQ 0.15 45 2200", "4 PQ 0.15 45 -2200",
     "line 5: Cap must be > 0, got -2200"),
    ("MNM_input_link", "5 PQ 0.15 45 2200 200 1", "5 PQ 0.15 45 2200 200 0",
     "line 6: Lane '0' must be an integer >= 1"),
    ("MNM_input_link", "5 PQ 0.15 45 2200 200 1", "5 PQ 0.15 45 2200 200 -1",
     "line 6: Lane '-1' must be an integer >= 1"),
    # counts that must match config.conf
    ("config.conf", "num_of_node = 6", "num_of_node = 7",
     "config.conf: line 11: num_of_node = 7 but MNM_input_node has 6 nodes"),
    ("config.conf", "num_of_link = 7", "num_of_link = 8",
     "config.conf: line 10: num_of_link = 8 but MNM_input_link has 7 links"),
    ("config.conf", "OD_pair = 1", "OD_pair = 2",
     "config.conf: line 14: OD_pair = 2 but MNM_input_demand has 1 OD rows"),
    ("config.conf", "max_interval = 10", "max_interval = 9",
     "MNM_input_demand: line 2: 12 columns, expected 11"),
    ("config.conf", "unit_time = 5", "unit_time = five",
     "line 4: unit_time 'five' is not a number"),
    ("config.conf", "assign_frq = 15\n", "", "config.conf: [DTA] has no 'assign_frq'"),
    # demand for an OD that MNM_input_od does not define
    ("MNM_input_demand", "1 1 100", "1 2 100",
     "line 2: demand for unknown OD (1, 2): destination id not in MNM_input_od"),
    ("MNM_input_demand", "1 1 100", "3 1 100",
     "line 2: demand for unknown OD (3, 1): origin id not in MNM_input_od"),
])
def test_bad_input_is_one_line_naming_file_and_line(tmp_path: Path, name: str, old: str,
                                                     new: str, expected: str) -> None:
    directory = _damage(tmp_path, name, old, new)
    full = expected if expected.split(":")[0] in FILES else f"{name}: {expected}"
    assert _error(directory).startswith(f"{directory}/{full}")


def test_imported_sample_simulates_in_sumo_with_exact_ttt(tmp_path: Path) -> None:
    """import -> load -> SUMO: every source vehicle arrives and TTT equals SUMO's statistics."""
    import numpy as np

    from tests.sumo_stats import trip_statistics
    from transrl_sumo.importers.config import ImportConfig
    from transrl_sumo.importers.pipeline import import_network
    from transrl_sumo.scenario import load_scenario
    from transrl_sumo.sumo import SumoOptions
    from transrl_sumo.sumo.loader import SumoLoader

    out = tmp_path / "scenario"
    import_network("macposts", (SAMPLE,), None, ImportConfig(), out)
    scenario = load_scenario(out)
    edges = scenario.network.edges
    assert edges["2"].length == pytest.approx(241.4016, abs=0.01)
    assert edges["1"].length == pytest.approx(101.0, abs=0.01) and edges["1"].lanes == 4
    (od,) = scenario.ods
    assert len(od.paths) == 3
    # 10 entries x 100 veh over 750 s, in 300 s intervals: 4800, 4800, 2400 veh/h
    vehicles = np.array([[r * scenario.timing.interval / 3600 for r in od.demand]])
    assert vehicles.sum() == pytest.approx(1000.0)
    stats_file = tmp_path / "stats.xml"
    loader = SumoLoader(scenario, SumoOptions(extra_args=("--statistic-output", str(stats_file))),
                        seed=1)
    loading = loader.load(vehicles, [np.tile([0.4, 0.4, 0.2], (scenario.timing.intervals, 1))])
    stats = trip_statistics(stats_file)
    assert stats["count"] == 1000 and stats["teleports_total"] == 0
    assert loading.ttt == pytest.approx(stats["totalTravelTime"] + stats["totalDepartDelay"],
                                        abs=1e-6)
