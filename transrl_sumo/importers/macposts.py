"""Read a MAC-POSTS (MNM) input directory into a :class:`~.model.SourceNetwork`.

The format is the one MAC-POSTS' C++ loader reads (Lemma1/MAC-POSTS, ``src/minami/io.cpp``):

- ``config.conf``: INI sections; ``[DTA]`` gives ``unit_time`` (s per loading interval),
  ``assign_frq`` (loading intervals per assignment interval), ``max_interval`` (assignment
  intervals of demand), ``flow_scalar`` and the counts ``num_of_link``, ``num_of_node``,
  ``num_of_O``, ``num_of_D``, ``OD_pair``, which must match the files; ``network_name`` names
  the graph file (default ``Snap_graph``); an optional ``[FIXED]`` section names the path table
  (``path_file_name``, default ``path_table``) and its length (``num_path``).
- ``MNM_input_link``: ``ID Type LEN(mile) FFS(mile/h) Cap(veh/h per lane) RHOJ(veh/mile per
  lane) Lane``; a multiclass file adds ``FFS_truck Cap_truck RHOJ_truck Convert_factor``.
- ``MNM_input_node``: ``ID Type`` (``DMOND`` origin, ``DMDND`` destination, ``FWJ``/``GRJ``
  junctions); a multiclass file adds a ``Convert_factor`` column.
- ``Snap_graph``: ``EdgeId FromNodeId ToNodeId``.
- ``MNM_input_od``: a header, ``Origin_ID node_ID`` rows, a second header, ``Dest_ID node_ID``.
- ``MNM_input_demand``: ``Origin_ID Destination_ID`` then vehicles per assignment interval
  (multiclass: the car entries, then the truck entries).
- ``path_table`` (optional): one path per line as a node sequence, origin node first.

Units out: m, m/s, veh/h per lane, veh/km per lane, demand in veh/h per assignment interval of
``unit_time * assign_frq`` s. Lines starting with ``#`` and blank lines are skipped. Every problem
is a one-line :class:`~transrl_sumo.errors.ScenarioError` naming the file and line.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from transrl_sumo.errors import ScenarioError
from transrl_sumo.importers.model import SourceDemand, SourceLink, SourceNetwork, SourceNode

#: International mile, m (MAC-POSTS' io.cpp itself rounds a mile to 1600 m).
MILE_M = 1609.344
#: A value at or above this in FFS, Cap or RHOJ means "infinite" (virtual connectors use 99999).
SENTINEL = 99999.0
NODE_TYPES = {"DMOND": "origin", "DMDND": "destination", "FWJ": "junction", "GRJ": "junction"}

_INTEGER = re.compile(r"\d+")
_NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?")


@dataclass(frozen=True)
class _Row:
    """One data line of a source file: 1-based line number and whitespace-split fields."""

    line: int
    fields: tuple[str, ...]


@dataclass(frozen=True)
class _LinkRow:
    """One MNM_input_link row in source units (mile, mph, veh/h/lane, veh/mile/lane)."""

    line: int
    id: str
    length_mi: float
    ffs_mph: float
    cap: float
    rhoj: float
    lanes: int
    pce: float | None  # multiclass Convert_factor, None for a single-class file


def _lines(path: Path) -> list[tuple[int, str]]:
    """(line number, stripped text) of every non-blank line; missing file -> ScenarioError."""
    if not path.is_file():
        raise ScenarioError(path, "file not found (MAC-POSTS input needs it)")
    text = path.read_text(encoding="utf-8", errors="replace")
    return [(n, s.strip()) for n, s in enumerate(text.splitlines(), 1) if s.strip()]


def _rows(path: Path) -> list[_Row]:
    """The data rows of a file (comment lines starting with ``#`` skipped)."""
    return [_Row(n, tuple(s.split())) for n, s in _lines(path) if not s.startswith("#")]


def _columns(path: Path, row: _Row, allowed: tuple[int, ...], what: str) -> None:
    """The row must have one of the ``allowed`` column counts (``what`` names the columns)."""
    if len(row.fields) not in allowed:
        want = " or ".join(str(a) for a in allowed)
        raise ScenarioError(path, f"line {row.line}: {len(row.fields)} columns, expected {want} "
                                  f"({what})")


def _id(path: Path, line: int, text: str, what: str) -> str:
    """A MAC-POSTS id (a non-negative integer, read with stoi) as a canonical string."""
    if not _INTEGER.fullmatch(text):
        raise ScenarioError(path, f"line {line}: {what} {text!r} is not an integer id")
    return str(int(text))


def _number(path: Path, line: int, text: str, what: str, *, positive: bool = False) -> float:
    """A plain decimal number (no nan/inf spelling), >= 0, or > 0 if ``positive``."""
    if not _NUMBER.fullmatch(text):
        raise ScenarioError(path, f"line {line}: {what} {text!r} is not a number")
    value = float(text)
    if positive and value <= 0:
        raise ScenarioError(path, f"line {line}: {what} must be > 0, got {text}")
    if value < 0:
        raise ScenarioError(path, f"line {line}: {what} must be >= 0, got {text}")
    return value


class _Config:
    """``config.conf``: ``[SECTION]`` headers, ``key = value`` lines, ``#``/``;`` comments."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.entries: dict[str, dict[str, tuple[int, str]]] = {}
        section = ""
        for n, text in _lines(path):
            if text.startswith(("#", ";")):
                continue
            if text.startswith("[") and text.endswith("]"):
                section = text[1:-1].strip()
                continue
            key, eq, value = text.partition("=")
            if not eq:
                raise ScenarioError(path, f"line {n}: expected 'key = value' or '[SECTION]'")
            self.entries.setdefault(section, {})[key.strip()] = (n, value.strip())

    def text(self, key: str, default: str | None = None, section: str = "DTA") -> str:
        if key not in self.entries.get(section, {}):
            if default is None:
                raise ScenarioError(self.path, f"[{section}] has no '{key}'")
            return default
        return self.entries[section][key][1]

    def line(self, key: str, section: str = "DTA") -> int:
        return self.entries[section][key][0]

    def count(self, key: str, section: str = "DTA", minimum: int = 1) -> int:
        """An integer entry >= minimum."""
        value = self.text(key, section=section)
        line = self.line(key, section)
        if not re.fullmatch(r"-?\d+", value) or int(value) < minimum:
            raise ScenarioError(self.path, f"line {line}: {key} = {value!r} must be an integer "
                                           f">= {minimum}")
        return int(value)

    def positive(self, key: str) -> float:
        return _number(self.path, self.line(key), self.text(key), key, positive=True)

    def check_count(self, key: str, found: int, where: str, section: str = "DTA") -> None:
        """``key`` must equal ``found``, the number of things ``where`` ("FILE has N things")."""
        expected = self.count(key, section, minimum=0)
        if expected != found:
            raise ScenarioError(self.path, f"line {self.line(key, section)}: {key} = {expected} "
                                           f"but {where}")


def _read_nodes(path: Path) -> dict[str, tuple[int, str]]:
    """Node id -> (line, MAC-POSTS type)."""
    nodes: dict[str, tuple[int, str]] = {}
    for row in _rows(path):
        _columns(path, row, (2, 3), "ID Type [Convert_factor]")
        node = _id(path, row.line, row.fields[0], "node id")
        kind = row.fields[1]
        if kind not in NODE_TYPES:
            raise ScenarioError(path, f"line {row.line}: node type {kind!r} is not one of "
                                      f"{', '.join(NODE_TYPES)}")
        if len(row.fields) == 3:
            _number(path, row.line, row.fields[2], "Convert_factor", positive=True)
        if node in nodes:
            raise ScenarioError(path, f"line {row.line}: node {node} repeats line {nodes[node][0]}")
        nodes[node] = (row.line, kind)
    return nodes


def _read_graph(path: Path, nodes: dict[str, tuple[int, str]]) -> dict[str, tuple[int, str, str]]:
    """Link id -> (line, from node, to node); every node must be in MNM_input_node."""
    graph: dict[str, tuple[int, str, str]] = {}
    for row in _rows(path):
        _columns(path, row, (3,), "EdgeId FromNodeId ToNodeId")
        link = _id(path, row.line, row.fields[0], "edge id")
        ends = [_id(path, row.line, f, "node id") for f in row.fields[1:]]
        for node in ends:
            if node not in nodes:
                raise ScenarioError(path, f"line {row.line}: node {node} of link {link} is not "
                                          "in MNM_input_node")
        if link in graph:
            raise ScenarioError(path, f"line {row.line}: link {link} repeats line {graph[link][0]}")
        graph[link] = (row.line, ends[0], ends[1])
    return graph


def _read_links(path: Path) -> list[_LinkRow]:
    """MNM_input_link rows in source units; every row has the first row's column count."""
    rows = _rows(path)
    width = len(rows[0].fields) if rows else 7
    names = ("LEN", "FFS", "Cap", "RHOJ")
    links: list[_LinkRow] = []
    for row in rows:
        _columns(path, row, (width,) if width in (7, 11) else (7, 11),
                 "ID Type LEN FFS Cap RHOJ Lane [FFS_truck Cap_truck RHOJ_truck Convert_factor]")
        f = row.fields
        values = [_number(path, row.line, t, n, positive=True)
                  for t, n in zip(f[2:6], names, strict=True)]
        if not _INTEGER.fullmatch(f[6]) or int(f[6]) < 1:
            raise ScenarioError(path, f"line {row.line}: Lane {f[6]!r} must be an integer >= 1")
        pce = None
        if width == 11:
            for t, n in zip(f[7:10], ("FFS_truck", "Cap_truck", "RHOJ_truck"),
                            strict=True):
                _number(path, row.line, t, n, positive=True)
            pce = _number(path, row.line, f[10], "Convert_factor", positive=True)
        links.append(_LinkRow(row.line, _id(path, row.line, f[0], "link id"), *values,
                              lanes=int(f[6]), pce=pce))
    return links


def _truck_pce(path: Path, rows: list[_LinkRow]) -> float | None:
    """The one Convert_factor of a multiclass file (None if single-class); it must be uniform."""
    if not rows or rows[0].pce is None:
        return None
    for row in rows:
        if row.pce != rows[0].pce:
            raise ScenarioError(path, f"line {row.line}: Convert_factor {row.pce:g} differs from "
                                      f"{rows[0].pce:g} (line {rows[0].line}); one vehicle class "
                                      "needs one truck PCE")
    return rows[0].pce


def _convert_links(path: Path, rows: list[_LinkRow], graph: dict[str, tuple[int, str, str]],
                   unit_time: float) -> tuple[SourceLink, ...]:
    """Convert to SI and replace sentinels (see :func:`read_macposts` notes for the rules)."""
    finite = [r for r in rows if max(r.ffs_mph, r.cap, r.rhoj) < SENTINEL]
    if not finite:
        raise ScenarioError(path, f"no link without a {SENTINEL:g} sentinel to take the "
                                  "connectors' speed, capacity and jam density from")
    v_conn = max(r.ffs_mph for r in finite) * MILE_M / 3600.0
    cap_conn = max(r.cap for r in finite)
    rhoj_conn = max(r.rhoj for r in finite)
    real_lanes_in: dict[str, int] = {}
    real_lanes_out: dict[str, int] = {}
    for r in finite:
        _, a, b = graph[r.id]
        real_lanes_out[a] = real_lanes_out.get(a, 0) + r.lanes
        real_lanes_in[b] = real_lanes_in.get(b, 0) + r.lanes
    links = []
    for r in rows:
        _, a, b = graph[r.id]
        infinite_speed, infinite_cap = r.ffs_mph >= SENTINEL, r.cap >= SENTINEL
        speed = v_conn if infinite_speed else r.ffs_mph * MILE_M / 3600.0
        lanes = r.lanes
        if infinite_cap:  # never the bottleneck: as many lanes as the real links it joins
            lanes = max(lanes, real_lanes_out.get(b, 0), real_lanes_in.get(a, 0))
        links.append(SourceLink(
            id=r.id, from_node=a, to_node=b,
            length=_connector_length(speed, unit_time) if infinite_speed else r.length_mi * MILE_M,
            lanes=lanes, speed=speed,
            capacity=cap_conn if infinite_cap else r.cap,
            jam_density=(rhoj_conn if r.rhoj >= SENTINEL else r.rhoj) / (MILE_M / 1000.0),
            connector=infinite_speed or infinite_cap or r.rhoj >= SENTINEL))
    return tuple(links)


def _connector_length(speed: float, unit_time: float) -> float:
    """speed (m/s) x unit_time (s) rounded up to the metre, m: never shorter than one unit
    time at that speed, even after the writer rounds lengths and speeds to 0.01."""
    return float(math.ceil(round(speed * unit_time, 6)))


def _check_same_links(link_path: Path, graph_path: Path, rows: list[_LinkRow],
                      graph: dict[str, tuple[int, str, str]]) -> None:
    seen: dict[str, int] = {}
    for r in rows:
        if r.id in seen:
            raise ScenarioError(link_path, f"line {r.line}: link {r.id} repeats line {seen[r.id]}")
        seen[r.id] = r.line
        if r.id not in graph:
            raise ScenarioError(link_path, f"line {r.line}: link {r.id} is not in "
                                           f"{graph_path.name}")
    for link, (line, _, _) in graph.items():
        if link not in seen:
            raise ScenarioError(graph_path, f"line {line}: link {link} is not in "
                                            f"{link_path.name}")


def _read_od(path: Path, nodes: dict[str, tuple[int, str]]
             ) -> tuple[dict[str, str], dict[str, str]]:
    """(origin id -> node, destination id -> node): the rows after the first and second header."""
    sections: list[dict[str, str]] = []
    for n, text in _lines(path):
        if text.startswith("#"):
            sections.append({})
            continue
        if not sections:
            raise ScenarioError(path, f"line {n}: expected a '#Origin_ID <-> node_ID' header first")
        row = _Row(n, tuple(text.split()))
        _columns(path, row, (2,), "ID node_ID")
        od_id = _id(path, n, row.fields[0], "origin/destination id")
        node = _id(path, n, row.fields[1], "node id")
        kind = "DMOND" if len(sections) == 1 else "DMDND"
        if node not in nodes:
            raise ScenarioError(path, f"line {n}: node {node} is not in MNM_input_node")
        if nodes[node][1] != kind:
            raise ScenarioError(path, f"line {n}: node {node} is {nodes[node][1]}, an "
                                      f"{'origin' if kind == 'DMOND' else 'destination'} needs "
                                      f"{kind}")
        if od_id in sections[-1]:
            raise ScenarioError(path, f"line {n}: id {od_id} appears twice in its section")
        sections[-1][od_id] = node
    if len(sections) != 2:
        raise ScenarioError(path, f"{len(sections)} '#' header lines, expected 2 (origins, then "
                                  "destinations)")
    return sections[0], sections[1]


def _read_demand(path: Path, origins: dict[str, str], destinations: dict[str, str],
                 intervals: int, pce: float | None, interval_s: float) -> tuple[SourceDemand, ...]:
    """Demand rows, veh per assignment interval -> veh/h (trucks times ``pce``)."""
    width = 2 + intervals * (1 if pce is None else 2)
    what = (f"Origin_ID Destination_ID and {intervals} intervals"
            + ("" if pce is None else " of cars then of trucks"))
    demand, seen = [], {}
    for row in _rows(path):
        _columns(path, row, (width,), what)
        o = _id(path, row.line, row.fields[0], "Origin_ID")
        d = _id(path, row.line, row.fields[1], "Destination_ID")
        if o not in origins or d not in destinations:
            raise ScenarioError(path, f"line {row.line}: demand for unknown OD ({o}, {d}): "
                                      f"{'origin' if o not in origins else 'destination'} id "
                                      "not in MNM_input_od")
        if (o, d) in seen:
            raise ScenarioError(path, f"line {row.line}: OD ({o}, {d}) repeats line {seen[o, d]}")
        seen[o, d] = row.line
        veh = [_number(path, row.line, t, f"interval {j % intervals + 1}")
               for j, t in enumerate(row.fields[2:])]
        if pce is not None:
            veh = [car + pce * truck for car, truck in zip(veh[:intervals], veh[intervals:],
                                                           strict=True)]
        demand.append(SourceDemand(origins[o], destinations[d],
                                   tuple(v * 3600.0 / interval_s for v in veh)))
    return tuple(demand)


def _read_paths(path: Path, graph: dict[str, tuple[int, str, str]], nodes: dict[str, tuple],
                origins: set[str], destinations: set[str]
                ) -> dict[tuple[str, str], tuple[tuple[str, ...], ...]]:
    """Node sequences -> link-id sequences grouped by (origin node, destination node)."""
    by_ends: dict[tuple[str, str], list[str]] = {}
    for link, (_, a, b) in graph.items():
        by_ends.setdefault((a, b), []).append(link)
    paths: dict[tuple[str, str], list[tuple[str, ...]]] = {}
    for row in _rows(path):
        seq = [_id(path, row.line, t, "node id") for t in row.fields]
        unknown = [n for n in seq if n not in nodes]
        if unknown:
            raise ScenarioError(path, f"line {row.line}: node {unknown[0]} is not in "
                                      "MNM_input_node")
        if len(seq) < 2 or seq[0] not in origins or seq[-1] not in destinations:
            raise ScenarioError(path, f"line {row.line}: a path runs from an origin node to a "
                                      "destination node of MNM_input_od")
        if len(set(seq)) != len(seq):
            raise ScenarioError(path, f"line {row.line}: the path visits a node twice")
        links = []
        for a, b in zip(seq[:-1], seq[1:], strict=True):
            joining = by_ends.get((a, b), [])
            if len(joining) != 1:
                problem = "no link" if not joining else f"links {', '.join(joining)} (ambiguous)"
                raise ScenarioError(path, f"line {row.line}: {problem} from node {a} to node {b} "
                                          "in the graph")
            links.append(joining[0])
        known = paths.setdefault((seq[0], seq[-1]), [])
        if tuple(links) in known:
            raise ScenarioError(path, f"line {row.line}: repeats an earlier path")
        known.append(tuple(links))
    return {od: tuple(p) for od, p in paths.items()}


def read_macposts(directory: Path) -> SourceNetwork:
    """Read a MAC-POSTS input directory (see the module docstring for the files).

    Args:
        directory: the folder holding ``config.conf`` and the ``MNM_input_*`` files.

    Returns:
        The network in SI units; zones are the DMOND/DMDND nodes, demand is veh/h per
        assignment interval of ``demand_interval = unit_time * assign_frq`` s, paths come
        from the path table if there is one, and ``notes`` states every conversion choice.

    Raises:
        ScenarioError: naming the file and line of the first problem.
    """
    directory = Path(directory)
    config = _Config(directory / "config.conf")
    unit_time = config.positive("unit_time")
    assign_frq = config.count("assign_frq")
    intervals = config.count("max_interval")
    flow_scalar = config.positive("flow_scalar")
    interval_s = unit_time * assign_frq

    node_path = directory / "MNM_input_node"
    nodes = _read_nodes(node_path)
    config.check_count("num_of_node", len(nodes), f"{node_path.name} has {len(nodes)} nodes")
    graph_path = directory / config.text("network_name", "Snap_graph")
    graph = _read_graph(graph_path, nodes)
    link_path = directory / "MNM_input_link"
    rows = _read_links(link_path)
    _check_same_links(link_path, graph_path, rows, graph)
    config.check_count("num_of_link", len(rows), f"{link_path.name} has {len(rows)} links")
    pce = _truck_pce(link_path, rows)
    links = _convert_links(link_path, rows, graph, unit_time)

    od_path = directory / "MNM_input_od"
    origins, destinations = _read_od(od_path, nodes)
    config.check_count("num_of_O", len(origins), f"{od_path.name} has {len(origins)} origins")
    config.check_count("num_of_D", len(destinations),
                       f"{od_path.name} has {len(destinations)} destinations")
    demand_path = directory / "MNM_input_demand"
    demand = _read_demand(demand_path, origins, destinations, intervals, pce, interval_s)
    config.check_count("OD_pair", len(demand), f"{demand_path.name} has {len(demand)} OD rows")

    paths: dict[tuple[str, str], tuple[tuple[str, ...], ...]] = {}
    path_name = config.text("path_file_name", "", section="FIXED")
    path_file = directory / (path_name or "path_table")
    if path_name or path_file.is_file():
        paths = _read_paths(path_file, graph, nodes, set(origins.values()),
                            set(destinations.values()))
        if "num_path" in config.entries.get("FIXED", {}):
            found = sum(len(p) for p in paths.values())
            config.check_count("num_path", found, f"{path_file.name} has {found} paths", "FIXED")

    zones = {n for n, (_, kind) in nodes.items() if kind in ("DMOND", "DMDND")}
    return SourceNetwork(
        name=directory.resolve().name,
        source=f"MAC-POSTS (MNM) input files in {directory.resolve().name}/",
        nodes=tuple(SourceNode(n, zone=n in zones) for n in nodes),
        links=links, demand=demand, demand_interval=interval_s, paths=paths,
        notes=_notes(unit_time, assign_frq, flow_scalar, links, pce, path_file.name, paths,
                     config.text("total_interval", "-1")))


def _notes(unit_time: float, assign_frq: int, flow_scalar: float, links: tuple[SourceLink, ...],
           pce: float | None, path_name: str, paths: dict, total_interval: str) -> tuple[str, ...]:
    """One sentence per conversion choice, for the scenario's README."""
    interval_s = unit_time * assign_frq
    connectors = [link.id for link in links if link.connector]
    notes = [
        f"Lengths use {MILE_M} m per mile, speeds {MILE_M / 3600:g} m/s per mph and jam densities "
        f"veh/mile / {MILE_M / 1000} = veh/km (MAC-POSTS' own io.cpp rounds a mile to 1600 m).",
        "Capacities stay veh/h per lane and jam densities per lane, as MNM_input_link gives them.",
        "MAC-POSTS link models (PQ, CTM, LQ, LTM) are dropped: SUMO is the true system and the "
        "CTM models every link.",
        f"Links with a {SENTINEL:g} sentinel are virtual connectors "
        f"({', '.join(connectors) or 'none'}): "
        "an infinite speed becomes the fastest real speed with length = speed x unit_time "
        f"({unit_time:g} s, the one loading interval MAC-POSTS needs to cross them; rounded up to "
        "the metre), an infinite capacity or jam density the largest real one, and an "
        "infinite-capacity connector gets as many lanes as the real links it feeds or drains.",
        f"Each MNM_input_demand entry is the vehicles released in one assignment interval of "
        f"unit_time x assign_frq = {unit_time:g} x {assign_frq} = {interval_s:g} s, so a rate is "
        f"entry x {3600 / interval_s:g} veh/h.",
        f"flow_scalar = {flow_scalar:g} is MAC-POSTS' number of simulated vehicles per real "
        "vehicle and does not scale the demand.",
        "Origin (DMOND) and destination (DMDND) nodes are the zones.",
        "The format has no coordinates: the writer lays the graph out and every edge keeps its "
        "explicit length.",
        f"config.conf total_interval = {total_interval} (MAC-POSTS' loading horizon in unit times) "
        "is not carried over: the horizon comes from the import options.",
    ]
    if pce is not None:
        notes.append(f"Multiclass file: trucks count as {pce:g} cars (Convert_factor) in the "
                     "demand and the truck speed, capacity and jam density columns are dropped.")
    if paths:
        notes.append(f"The {path_name} node sequences are the path sets, mapped to links through "
                     "the graph file.")
    else:
        notes.append("No path table: the writer enumerates the path sets.")
    return tuple(notes)
