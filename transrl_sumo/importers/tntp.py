"""Read a TNTP network (``*_net.tntp``), trip table (``*_trips.tntp``) and optional node file.

The TNTP research format (bstabler/TransportationNetworks):

- Network file: metadata lines ``<NUMBER OF ZONES> 38``, ``<NUMBER OF NODES>``, ``<FIRST THRU
  NODE>``, ``<NUMBER OF LINKS>`` up to ``<END OF METADATA>``; ``~`` starts a comment; then one
  link per line, 10 columns ``init_node term_node capacity length free_flow_time b power speed
  toll link_type`` ended by ``;``. Nodes are numbered 1..NUMBER OF NODES.
- Trip file: ``<NUMBER OF ZONES>``, optional ``<TOTAL OD FLOW>``, ``<END OF METADATA>``, then
  ``Origin o`` blocks of ``d : flow;`` entries (veh/h of the one period, e.g. the peak hour).

Conversion rules (all go into the scenario's README through :attr:`SourceNetwork.notes`):

- Units: ``--length-unit`` and ``--time-unit``; ``auto`` reads them from the file's header text
  (``Length (ft)``, ``Free Flow Time (min)``, as the TNTP files write them) and refuses a file
  that states none. Capacity is veh/h per link (the TNTP convention).
- Speed = length / free_flow_time (the ``speed`` column is not used), must lie in [1, 100] m/s.
- Lanes (TNTP has none): lanes = max(1, floor(capacity / c + 1/2)) with c = ``--lane-capacity``
  (veh/h/lane); the physics model's capacity per lane is capacity / lanes, so each link keeps its
  TNTP capacity exactly.
- Zones: nodes below FIRST THRU NODE are zones (never passed through); links touching one are
  centroid connectors. ``b``, ``power``, ``toll`` and ``link_type`` are not used.
- Trips: intrazonal and zero entries are dropped.
- Freeways: a link that is not a connector and has a speed >= ``--freeway-speed`` (default
  17.9 m/s = 40 mph; Anaheim: freeways 24.6 m/s, freeway-to-freeway ramps 20.1 m/s,
  arterials and on/off ramps 13.4 m/s) is a freeway link.
- Connectors (``--connector-lanes road``, the default): TNTP's centroid connectors are
  artificial (Anaheim: up to 12,600 veh/h, i.e. 7 lanes, at 45 m/s); a connector gets at most
  the lanes and the speed of the widest and fastest real link at its road end, and its CTM
  capacity per lane stays capacity / (lanes of the lane rule). ``capacity``: the lane rule.
- Lane connections (``--lane-connections single``, the default): one target lane per lane and
  next edge (:mod:`.connections`); ``netconvert``: netconvert's own.
- Signals (TNTP has none): ``--signals`` (default ``arterial``: junctions with >= 3 approaches
  and no freeway link get traffic lights, see :mod:`.signals`).

Every problem is a one-line :class:`~transrl_sumo.errors.ScenarioError` naming the file and line.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from pathlib import Path

from transrl_sumo.errors import ScenarioError
from transrl_sumo.importers.model import SourceDemand, SourceLink, SourceNetwork, SourceNode
from transrl_sumo.importers.signals import MIN_APPROACHES, SIGNAL_RULES, signalised_nodes
from transrl_sumo.importers.tntp_nodes import read_node_file
from transrl_sumo.scenario.load import MAX_SPEED_M_S, MIN_SPEED_M_S
from transrl_sumo.settings import setting, validate

#: Metres per length unit.
LENGTH_UNITS = {"ft": 0.3048, "m": 1.0, "km": 1000.0, "mi": 1609.344}
#: Seconds per time unit.
TIME_UNITS = {"s": 1.0, "min": 60.0, "h": 3600.0}
_LENGTH_NAMES = {"ft": "ft", "feet": "ft", "foot": "ft", "m": "m", "meter": "m", "meters": "m",
                 "metre": "m", "metres": "m", "km": "km", "kilometers": "km", "mi": "mi",
                 "mile": "mi", "miles": "mi"}
_TIME_NAMES = {"s": "s", "sec": "s", "second": "s", "seconds": "s", "min": "min",
               "minute": "min", "minutes": "min", "h": "h", "hr": "h", "hour": "h", "hours": "h"}
COLUMNS = ("init_node", "term_node", "capacity", "length", "free_flow_time", "b", "power",
           "speed", "toll", "link_type")


@dataclass(frozen=True)
class TntpOptions:
    """Options of ``import tntp`` (besides :class:`~.config.ImportConfig`).

    Attributes:
        nodes: node file (TNTP ``*_node.tntp`` or GeoJSON points); None: a graph layout.
        lane_capacity: veh/h per lane of the lane rule (see module docstring).
        length_unit, time_unit: units of length and free_flow_time; ``auto``: from the header.
        freeway_speed: m/s; non-connector links at least this fast are freeway links.
        signals: which junctions get traffic lights (:mod:`.signals`).
        connector_lanes: ``road`` (connectors no wider nor faster than the road they join) or
            ``capacity`` (the lane rule, as every link).
        lane_connections: ``single`` or ``netconvert`` (module docstring).
    """

    nodes: Path | None = setting(None, help="node coordinates: a TNTP node file or GeoJSON "
                                 "points (default: a graph layout)", parse=Path,
                                 metavar="FILE")
    lane_capacity: float = setting(1800.0, help="veh/h per lane of the lane rule: lanes = "
                                   "round(capacity / this)", low=100.0, high=3000.0)
    length_unit: str = setting("auto", help="unit of the length column (auto: from the header)",
                               choices=("auto", *LENGTH_UNITS))
    time_unit: str = setting("auto", help="unit of the free_flow_time column (auto: from the "
                             "header)", choices=("auto", *TIME_UNITS))
    freeway_speed: float = setting(17.9, help="m/s: links at least this fast (connectors "
                                   "excepted) are freeways", low=1.0, high=MAX_SPEED_M_S)
    signals: str = setting("arterial", help="traffic lights: arterial (junctions with >= 3 "
                           "approaches and no freeway link) or none", choices=SIGNAL_RULES)
    connector_lanes: str = setting("road", help="lanes of centroid connectors: road (at most "
                                   "the lanes and speed of the real links at their road end) "
                                   "or capacity (the lane rule)", choices=("road", "capacity"))
    lane_connections: str = setting("single", help="lane connections: single (each lane to at "
                                    "most one lane of a next edge) or netconvert (its own)",
                                    choices=("single", "netconvert"))

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class _Metadata:
    """The ``<TAG> value`` lines of a TNTP file: tag -> (value, line), and the header text."""

    file: Path
    tags: dict[str, tuple[str, int]]
    header: str
    body_start: int

    def count(self, tag: str, default: int | None = None) -> int:
        if tag not in self.tags:
            if default is not None:
                return default
            raise ScenarioError(self.file, f"missing <{tag}> in the metadata")
        text, line = self.tags[tag]
        if not re.fullmatch(r"\d+", text):
            raise ScenarioError(self.file, f"line {line}: <{tag}> must be a whole number, got "
                                f"{text!r}")
        return int(text)

    def line(self, tag: str) -> int:
        return self.tags[tag][1]


def read_tntp(net: Path, trips: Path, options: TntpOptions | None = None) -> SourceNetwork:
    """The network, demand and (with ``options.nodes``) coordinates of a TNTP data set."""
    options = options or TntpOptions()
    net, trips = Path(net), Path(trips)
    lines = _lines(net)
    meta = _metadata(net, lines)
    length_unit, time_unit = _units(meta, options)
    n_nodes, zones = meta.count("NUMBER OF NODES"), meta.count("NUMBER OF ZONES")
    first_thru = meta.count("FIRST THRU NODE", default=1)
    links = _links(net, lines, meta, n_nodes, first_thru, options.lane_capacity,
                   LENGTH_UNITS[length_unit], TIME_UNITS[time_unit])
    links = tuple(replace(link, freeway=not link.connector
                          and link.speed >= options.freeway_speed) for link in links)
    narrowed = 0
    if options.connector_lanes == "road":
        links, narrowed = _road_connectors(links)
    used = {n for link in links for n in (link.from_node, link.to_node)}
    coordinates, coordinates_note = ({}, "Node coordinates: none given, a graph layout.")
    if options.nodes is not None:
        known = {str(n) for n in range(1, n_nodes + 1)}
        coordinates, coordinates_note = read_node_file(options.nodes, known, used,
                                                       LENGTH_UNITS[length_unit])
    nodes = tuple(SourceNode(id=n, x=coordinates.get(n, (None, None))[0],
                             y=coordinates.get(n, (None, None))[1], zone=int(n) < first_thru)
                  for n in sorted(used, key=int))
    signals = signalised_nodes(nodes, links, options.signals)
    nodes = tuple(replace(n, signal=n.id in signals) for n in nodes)
    demand, intrazonal = _trips(trips, zones)
    notes = _notes(net, length_unit, time_unit, options.lane_capacity, first_thru, zones,
                   n_nodes - len(used), intrazonal, coordinates_note)
    notes += _network_notes(options, links, len(signals), narrowed)
    name = re.sub(r"_net$", "", net.stem, flags=re.IGNORECASE).lower() or "tntp"
    files = ", ".join(p.name for p in (net, trips, options.nodes) if p is not None)
    return SourceNetwork(name=name, source=f"TNTP data set ({files})", nodes=nodes,
                         links=links, demand=demand, demand_interval=None, notes=notes,
                         single_lane_connections=options.lane_connections == "single")


def _lines(path: Path) -> list[str]:
    if not path.is_file():
        raise ScenarioError(path, "no such file")
    try:
        return path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError:
        raise ScenarioError(path, "not UTF-8 text") from None
    except OSError as exc:
        raise ScenarioError(path, f"cannot read it ({exc.strerror or exc})") from None


def _metadata(path: Path, lines: list[str]) -> _Metadata:
    tags: dict[str, tuple[str, int]] = {}
    header = []
    for number, line in enumerate(lines, start=1):
        match = re.match(r"\s*<([^>]+)>(.*)$", line)
        if match is None:
            if line.strip():
                header.append(line)
            continue
        tag, value = match.group(1).strip().upper(), match.group(2).strip()
        if tag == "END OF METADATA":
            body = lines[number:]
            header += [ln for ln in body if ln.strip().startswith("~")]
            return _Metadata(path, tags, "\n".join(header + [v for v, _ in tags.values()]),
                             number)
        tags[tag] = (value, number)
    raise ScenarioError(path, "no <END OF METADATA> line (not a TNTP file?)")


def _units(meta: _Metadata, options: TntpOptions) -> tuple[str, str]:
    """(length unit, time unit): the options, or what the header states."""
    length, time = options.length_unit, options.time_unit
    text = meta.header.lower()
    if length == "auto":
        found = re.search(r"length\s*\(\s*([a-z]+)\s*\)", text)
        length = _LENGTH_NAMES.get(found.group(1)) if found else None
    if time == "auto":
        found = re.search(r"free\s*flow\s*time\s*\(\s*([a-z]+)\s*\)", text)
        time = _TIME_NAMES.get(found.group(1)) if found else None
    if length is None or time is None:
        which = " and ".join(w for w, u in (("length", length), ("free_flow_time", time))
                             if u is None)
        raise ScenarioError(meta.file, f"the header does not state the unit of {which} (e.g. "
                            "'Length (ft)', 'Free Flow Time (min)'): give --length-unit and "
                            "--time-unit")
    return length, time


def _links(path: Path, lines: list[str], meta: _Metadata, n_nodes: int, first_thru: int,
           lane_capacity: float, metre: float, second: float) -> tuple[SourceLink, ...]:
    links: list[SourceLink] = []
    ids: dict[str, int] = {}
    for number in range(meta.body_start + 1, len(lines) + 1):
        text = lines[number - 1].strip()
        if not text or text.startswith("~"):
            continue
        if not text.endswith(";"):
            raise ScenarioError(path, f"line {number}: a link line must end with ';'")
        fields = text.removesuffix(";").split()
        if len(fields) != len(COLUMNS):
            raise ScenarioError(path, f"line {number}: expected {len(COLUMNS)} columns "
                                f"({' '.join(COLUMNS)}), found {len(fields)}")
        links.append(_link(path, number, fields, n_nodes, first_thru, lane_capacity, metre,
                           second, ids))
    expected = meta.count("NUMBER OF LINKS")
    if len(links) != expected:
        raise ScenarioError(path, f"line {meta.line('NUMBER OF LINKS')}: <NUMBER OF LINKS> is "
                            f"{expected} but the file lists {len(links)} links")
    return tuple(links)


def _link(path: Path, number: int, fields: list[str], n_nodes: int, first_thru: int,
          lane_capacity: float, metre: float, second: float, ids: dict[str, int]) -> SourceLink:
    where = f"line {number}"
    tail, head = (_node(path, where, fields[i], n_nodes) for i in (0, 1))
    if tail == head:
        raise ScenarioError(path, f"{where}: link from node {tail} to itself")
    capacity, length, fft = (_positive(path, where, COLUMNS[i], fields[i]) for i in (2, 3, 4))
    speed = length * metre / (fft * second)
    if not MIN_SPEED_M_S <= speed <= MAX_SPEED_M_S:
        raise ScenarioError(path, f"{where}: speed length / free_flow_time = {speed:.3g} m/s is "
                            f"outside [{MIN_SPEED_M_S:g}, {MAX_SPEED_M_S:g}] m/s (check the "
                            "length and time units)")
    lanes = max(1, math.floor(capacity / lane_capacity + 0.5))
    link_id = f"{tail}_{head}"
    if link_id in ids:  # a parallel link
        ids[link_id] += 1
        link_id = f"{link_id}_{ids[link_id]}"
    else:
        ids[link_id] = 1
    return SourceLink(id=link_id, from_node=str(tail), to_node=str(head), length=length * metre,
                      lanes=lanes, speed=speed, capacity=capacity / lanes,
                      connector=tail < first_thru or head < first_thru, where=(path, where))


def _node(path: Path, where: str, text: str, n_nodes: int) -> int:
    if not re.fullmatch(r"\d+", text) or not 1 <= int(text) <= n_nodes:
        raise ScenarioError(path, f"{where}: unknown node {text!r} (nodes are 1..{n_nodes}, "
                            "<NUMBER OF NODES>)")
    return int(text)


def _positive(path: Path, where: str, column: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ScenarioError(path, f"{where}: {column} {text!r} is not a number") from None
    if not math.isfinite(value) or value <= 0:
        raise ScenarioError(path, f"{where}: {column} must be a positive number, got {text}")
    return value


def _trips(path: Path, zones: int) -> tuple[tuple[SourceDemand, ...], float]:
    """The OD demand (veh/h of the one period) and the intrazonal trips dropped."""
    lines = _lines(path)
    meta = _metadata(path, lines)
    if meta.count("NUMBER OF ZONES") != zones:
        raise ScenarioError(path, f"line {meta.line('NUMBER OF ZONES')}: <NUMBER OF ZONES> is "
                            f"{meta.count('NUMBER OF ZONES')} but the network file has {zones}")
    flows: dict[tuple[int, int], tuple[float, int]] = {}
    origin = None
    for number in range(meta.body_start + 1, len(lines) + 1):
        text = lines[number - 1].strip()
        if not text or text.startswith("~"):
            continue
        match = re.fullmatch(r"origin\s+(\S+)", text, flags=re.IGNORECASE)
        if match:
            origin = _zone(path, number, match.group(1), zones)
            continue
        if origin is None:
            raise ScenarioError(path, f"line {number}: entries before the first 'Origin' line")
        for entry in filter(str.strip, text.split(";")):
            _trip_entry(path, number, entry, origin, zones, flows)
    _check_total(path, meta, sum(f for f, _ in flows.values()))
    demand = tuple(SourceDemand(origin=str(o), destination=str(d), rates=(flow,),
                                where=(path, f"line {line}"))
                   for (o, d), (flow, line) in sorted(flows.items()) if o != d and flow > 0)
    intrazonal = sum(flow for (o, d), (flow, _) in flows.items() if o == d)
    return demand, intrazonal


def _trip_entry(path: Path, number: int, entry: str, origin: int, zones: int,
                flows: dict[tuple[int, int], tuple[float, int]]) -> None:
    match = re.fullmatch(r"\s*(\S+)\s*:\s*(\S+)\s*", entry)
    if match is None:
        raise ScenarioError(path, f"line {number}: expected 'destination : flow;' entries, "
                            f"got {entry.strip()!r}")
    destination = _zone(path, number, match.group(1), zones)
    try:
        flow = float(match.group(2))
    except ValueError:
        flow = math.nan
    if not math.isfinite(flow) or flow < 0:
        raise ScenarioError(path, f"line {number}: flow {match.group(2)!r} to zone "
                            f"{destination} must be a number >= 0")
    if (origin, destination) in flows:
        raise ScenarioError(path, f"line {number}: OD {origin} -> {destination} is listed twice "
                            f"(first at line {flows[origin, destination][1]})")
    flows[origin, destination] = (flow, number)


def _zone(path: Path, number: int, text: str, zones: int) -> int:
    if not re.fullmatch(r"\d+", text) or not 1 <= int(text) <= zones:
        raise ScenarioError(path, f"line {number}: unknown zone {text!r} (zones are 1..{zones}, "
                            "<NUMBER OF ZONES>)")
    return int(text)


def _check_total(path: Path, meta: _Metadata, total: float) -> None:
    """``<TOTAL OD FLOW>``, if given, must match the entries to 0.1 %."""
    if "TOTAL OD FLOW" not in meta.tags:
        return
    text, line = meta.tags["TOTAL OD FLOW"]
    try:
        stated = float(text)
    except ValueError:
        raise ScenarioError(path, f"line {line}: <TOTAL OD FLOW> {text!r} is not a number") \
            from None
    if abs(stated - total) > 1e-3 * max(abs(stated), 1.0):
        raise ScenarioError(path, f"line {line}: <TOTAL OD FLOW> is {stated:g} but the entries "
                            f"add up to {total:g}")


def _notes(net: Path, length_unit: str, time_unit: str, lane_capacity: float, first_thru: int,
           zones: int, isolated: int, intrazonal: float, coordinates: str) -> tuple[str, ...]:
    notes = [
        f"Units of {net.name}: length in {length_unit}, free_flow_time in {time_unit}, "
        "capacity in veh/h per link; converted to m, s, m/s.",
        "Speed = length / free_flow_time (the speed column is not used).",
        f"Lanes = max(1, round(capacity / {lane_capacity:g} veh/h/lane)), halves rounded up; "
        "the CTM capacity per lane ([links.ID] capacity) is capacity / lanes, so every link "
        "keeps its TNTP capacity exactly.",
        f"Zones: nodes 1..{first_thru - 1} (below FIRST THRU NODE {first_thru}) are never "
        f"passed through; links touching them are centroid connectors; {zones} zones carry "
        "trips." if first_thru > 1 else
        f"FIRST THRU NODE is 1: every node may be passed through; {zones} zones carry trips.",
        "Columns b, power, toll and link_type are not used; jam density is the CTM default.",
        coordinates,
    ]
    if isolated:
        notes.append(f"{isolated} node(s) of <NUMBER OF NODES> are on no link and left out.")
    if intrazonal > 0:
        notes.append(f"{intrazonal:g} intrazonal trips (origin = destination) are dropped.")
    return tuple(notes)


def _road_connectors(links: tuple[SourceLink, ...]) -> tuple[tuple[SourceLink, ...], int]:
    """Connectors no wider and no faster than the widest and fastest real link at their road
    end (the CTM capacity per lane kept); and how many connectors changed."""
    widest: dict[str, int] = {}
    fastest: dict[str, float] = {}
    for link in links:
        if not link.connector:
            for node in (link.from_node, link.to_node):
                widest[node] = max(widest.get(node, 1), link.lanes)
                fastest[node] = max(fastest.get(node, 0.0), link.speed)
    out, changed = [], 0
    for link in links:
        road = link.to_node if link.to_node in widest else link.from_node
        if link.connector and road in widest:
            lanes, speed = min(link.lanes, widest[road]), min(link.speed, fastest[road])
            if (lanes, speed) != (link.lanes, link.speed):
                changed += 1
                link = replace(link, lanes=lanes, speed=speed)
        out.append(link)
    return tuple(out), changed


def _network_notes(options: TntpOptions, links: tuple[SourceLink, ...],
                   signals: int, narrowed: int) -> tuple[str, ...]:
    freeways = sum(link.freeway for link in links)
    rule = (f"Signals (TNTP has none), rule arterial: {signals} junctions get a traffic light "
            f"(netconvert's default static program): those that are not zones, have no freeway "
            f"link and at least {MIN_APPROACHES} approaches (connectors counted); freeway "
            "merges, diverges and ramp ends on the freeway stay priority junctions."
            if options.signals == "arterial" else
            "Signals: none (--signals none), every junction is a priority junction.")
    connectors = (f"Connectors (--connector-lanes road): {narrowed} centroid connectors are "
                  "narrowed or slowed to the widest and fastest real link at their road end "
                  "(TNTP's connectors are artificial); their CTM capacity per lane stays "
                  "capacity / (lanes of the lane rule)." if options.connector_lanes == "road"
                  else "Connectors: lanes by the lane rule, as every link.")
    return (f"Freeways: the {freeways} links (connectors excepted) with speed >= "
            f"{options.freeway_speed:g} m/s (--freeway-speed).", connectors, rule)
