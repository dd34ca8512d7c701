"""Imports whose network arrives as netconvert's plain XML (``import sumo``, ``import osm``).

The reader converts its source with netconvert (``--plain-output-prefix``) into ``net.nod.xml``,
``net.edg.xml``, ``net.con.xml``, ``net.tll.xml`` (signal programs) and, if the edges have types,
``net.typ.xml``; these are the scenario's network, rebuilt by the scenario loader. Edge lengths
are written explicitly from the network netconvert built first (the source ``.net.xml``, or
the net converted from OSM), because a rebuild recomputes junction shapes and, with other
junction options than the source's, would change the lengths. Demand: the vehicles of SUMO demand
files (:mod:`.edge_ods`), or else trips between fringe zones (:mod:`.fringe`).

Units: s, m, m/s, veh/h.
"""

from __future__ import annotations

import gzip
import math
import re
import subprocess
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from transrl_sumo.errors import ScenarioError, UsageError
from transrl_sumo.importers.config import STATIC_HORIZON_S, ImportConfig
from transrl_sumo.importers.edge_ods import EdgeODs, check_releases, edge_ods, od_id
from transrl_sumo.importers.fringe import VEH_H_PER_LANE, fringe_trips, node_coordinates
from transrl_sumo.importers.model import SourceLink, SourceNode
from transrl_sumo.importers.paths import od_paths
from transrl_sumo.importers.plan import ImportPlan
from transrl_sumo.importers.profile import spread_static
from transrl_sumo.importers.selection import PlannedOD, controlled_ods, observed_links
from transrl_sumo.importers.sumo_demand import Release, dominant_vehicle_type
from transrl_sumo.scenario.load import MAX_EPISODE_S
from transrl_sumo.scenario.model import RoadNetwork
from transrl_sumo.scenario.paths import routing_graph
from transrl_sumo.settings import SettingError, setting, validate
from transrl_sumo.sumo_home import sumo_binary

#: The plain files netconvert writes with ``--plain-output-prefix DIR/net``.
PLAIN_FILES = ("net.nod.xml", "net.edg.xml", "net.con.xml", "net.tll.xml", "net.typ.xml")
#: Latest SUMO time ``--begin`` may name, s (a year).
MAX_SOURCE_TIME_S = 365 * 86_400
_GENERATED = re.compile(rb"<!-- generated on .*?-->\s*", re.S)


@dataclass(frozen=True)
class PlainOptions:
    """Demand options of ``import sumo`` and ``import osm`` (besides
    :class:`~.config.ImportConfig`).

    Attributes:
        routes: SUMO routes, trips or flows files (repeatable); none: fringe-zone demand.
        max_ods: the edge pairs with most vehicles that become ODs with k paths.
        max_background: further pairs kept as uncontrolled background ODs on their routes.
        zones: fringe zones of the default demand (without --routes).
        begin: SUMO time, s, that becomes the scenario's 0 s (its first interval starts there);
            None: the demand files' first departure rounded down to a multiple of --interval
            (SUMO scenarios often start later than 0 s, e.g. 25200 s = 7:00).
    """

    routes: tuple[Path, ...] = setting((), help="SUMO routes, trips or flows file "
                                       "(repeatable; default: demand between fringe zones)",
                                       parse=Path, metavar="FILE", repeat=True)
    max_ods: int = setting(100, help="the edge pairs with most vehicles that become ODs with "
                           "k paths", low=1, high=10_000)
    max_background: int = setting(2000, help="further edge pairs kept as uncontrolled "
                                  "background ODs on their given routes (the rest is left out)",
                                  low=0, high=100_000)
    zones: int = setting(8, help="fringe zones of the default demand (without --routes)",
                         low=2, high=36)
    begin: int | None = setting(None, help="SUMO time that becomes the scenario's 0 s, with "
                                "--routes (default: the first departure rounded down to a "
                                "multiple of --interval)", low=0, high=MAX_SOURCE_TIME_S,
                                integer=True)

    def __post_init__(self) -> None:
        validate(self)
        if self.begin is not None and not self.routes:
            raise SettingError(PlainOptions, "begin", "only applies with --routes (the fringe "
                               "demand starts at 0 s)")


@dataclass(frozen=True)
class PlainSource:
    """What a plain-XML reader hands to the pipeline.

    Attributes:
        name, source: scenario name; one line saying where the data came from.
        convert: ``convert(directory)`` writes the plain files into ``directory`` and returns
            its conversion notes (one sentence each).
        releases: the vehicles of the demand files, or None (fringe demand).
        options: the demand options.
        notes: the reader's notes known before conversion.
        vehicle_types: the demand files' ``vType`` definitions (id -> attributes).
    """

    name: str
    source: str
    convert: Callable[[Path], tuple[str, ...]]
    releases: tuple[Release, ...] | None
    options: PlainOptions
    notes: tuple[str, ...] = ()
    vehicle_types: Mapping[str, Mapping[str, str]] = field(default_factory=dict)


def run_plain_netconvert(inputs: list[str], directory: Path, where: Path,
                         extra: list[str] = ()) -> None:
    """netconvert ``inputs`` (input options) ``--plain-output-prefix directory/net``, then
    drop the generated header comments (timestamps, paths) and the ``.netccfg`` file.

    Raises:
        ScenarioError: (at ``where``) quoting netconvert's first error line.
    """
    command = [sumo_binary("netconvert"), *inputs, *extra, "--plain-output-prefix",
               str(directory / "net")]
    result = subprocess.run(command, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        lines = [ln for ln in (result.stderr + result.stdout).splitlines() if ln.strip()]
        error = next((ln for ln in lines if "Error" in ln), lines[-1] if lines else "")
        raise ScenarioError(where, f"netconvert cannot convert it: {error.strip()}")
    (directory / "net.netccfg").unlink(missing_ok=True)
    for name in PLAIN_FILES:
        path = directory / name
        if path.is_file():
            path.write_bytes(_GENERATED.sub(b"", path.read_bytes(), count=1))


def lane_lengths(net_file: Path) -> dict[str, float]:
    """Edge id -> length of its first lane, m, from a ``.net.xml`` (internal edges skipped)."""
    lengths: dict[str, float] = {}
    opener = gzip.open if net_file.suffix == ".gz" else open
    edge: str | None = None
    with opener(net_file, "rb") as handle:
        for event, element in ET.iterparse(handle, events=("start", "end")):
            if event == "start" and element.tag == "edge":
                edge = None if element.get("function") == "internal" else element.get("id")
            elif event == "start" and element.tag == "lane" and edge and edge not in lengths:
                lengths[edge] = float(element.get("length"))
            elif event == "end" and element.tag in ("edge", "connection", "junction"):
                element.clear()
    return lengths


def write_explicit_lengths(edges_file: Path, lengths: dict[str, float]) -> int:
    """Give every edge of a plain ``*.edg.xml`` its ``length`` (m); returns how many changed."""
    tree = ET.parse(edges_file)
    changed = 0
    for edge in tree.getroot().iter("edge"):
        if edge.get("id") in lengths:
            text = f"{lengths[edge.get('id')]:.2f}"
            changed += edge.get("length") != text
            edge.set("length", text)
    ET.indent(tree, space="    ")
    tree.write(edges_file, encoding="UTF-8", xml_declaration=True)
    return changed


def plan_plain(source: PlainSource, notes: tuple[str, ...], built: RoadNetwork,
               directory: Path, config: ImportConfig) -> ImportPlan:
    """The scenario of a converted plain-XML network ``built`` (written in ``directory``).

    Raises:
        ScenarioError: a demand file naming an unknown edge or an undrivable route (file and
            line), an OD without a path, no connected fringe zones.
        UsageError: a source whose demand runs past the longest episode without --horizon.
    """
    routing = routing_graph(built)
    interval = config.interval
    vehicle: dict[str, float] = {}
    if source.releases is not None:
        vehicle, sentence = dominant_vehicle_type(source.releases, dict(source.vehicle_types))
        notes = (*notes, sentence)
        check_releases(source.releases, built)
        begin = source_begin(source.releases, source.options.begin, interval)
        releases = tuple(r.shifted(-begin) for r in source.releases) if begin else \
            source.releases
        horizon = config.horizon or _source_horizon(releases, config)
        intervals = horizon // interval
        found = edge_ods(releases, routing, interval, intervals, config.demand_scale,
                         config.k, config.max_overlap, source.options.max_ods,
                         source.options.max_background)
        main, background = found.main, found.background
        if not main:
            raise ScenarioError(source.options.routes[0], "no vehicle of the demand files "
                                f"departs in [{begin}, {begin + horizon}) s of SUMO time "
                                "(--begin, --horizon) on two different edges")
        demand_choice = _routes_choice(source.options, found, config, horizon, begin)
    else:
        horizon = config.horizon or max(interval,
                                        STATIC_HORIZON_S // interval * interval)
        intervals = horizon // interval
        main = _fringe_ods(built, directory, routing, source.options.zones, config, intervals)
        background = ()
        demand_choice = _fringe_choice(source.options, config, horizon, len(main))
    if not main:
        raise ScenarioError(directory, "no vehicle departs within the horizon")
    controlled = controlled_ods(main, config.controlled)
    ods = main + background
    observed = observed_links(ods, controlled, frozenset(), config.observe)
    nodes = sorted({e.from_node for e in built.edges.values()}
                   | {e.to_node for e in built.edges.values()})
    links = tuple(SourceLink(id=e.id, from_node=e.from_node, to_node=e.to_node,
                             length=e.length, lanes=e.lanes, speed=e.speed)
                  for e in built.edges.values())
    signals = _signal_count(directory / "net.tll.xml")
    return ImportPlan(
        name=config.name or source.name,
        description=f"Imported from {source.source}: {len(nodes)} nodes, {len(links)} edges, "
        f"{len(ods)} ODs ({len(controlled)} controlled, {len(background)} background)",
        source=source.source, interval=interval, intervals=intervals,
        clearance=config.clearance, nodes=tuple(SourceNode(id=n) for n in nodes), links=links,
        ods=ods, controlled=controlled, observed=observed, notes=source.notes + notes,
        choices=_choices(config, horizon, demand_choice, len(controlled), len(observed)),
        contents=_contents(directory, len(nodes), len(links), signals), vehicle=vehicle)


def source_begin(releases: tuple[Release, ...], begin: int | None, interval: int) -> int:
    """s: the SUMO time that becomes the scenario's 0 s: ``begin`` if given, else the first
    departure of ``releases`` rounded down to a multiple of ``interval`` (0 without any)."""
    if begin is not None:
        return begin
    firsts = [r.first_departure for r in releases if r.vehicles > 0]
    return int(min(firsts) // interval) * interval if firsts else 0


def _source_horizon(releases: tuple[Release, ...], config: ImportConfig) -> int:
    """s: the last departure's interval end (a random flow's end rounded up)."""
    interval = config.interval
    end = 0
    for release in releases:
        if release.count:
            end = max(end, (int(release.last_departure // interval) + 1) * interval)
        elif release.rate > 0:
            end = max(end, math.ceil(release.rate_end / interval - 1e-9) * interval)
    end = max(end, interval)
    if end + config.clearance > MAX_EPISODE_S:
        raise UsageError(f"the demand files run to {end} s; with the clearance that exceeds "
                         f"{MAX_EPISODE_S} s (7 days): give a shorter --horizon")
    return end


def _fringe_ods(built: RoadNetwork, directory: Path, routing, zones: int,
                config: ImportConfig, intervals: int) -> tuple[PlannedOD, ...]:
    trips = fringe_trips(built, node_coordinates(directory / "net.nod.xml"), routing, zones,
                         directory / "net.edg.xml")
    hours = config.interval * intervals / 3600.0
    ods = []
    for trip in trips:  # trip.trips veh/h over the horizon: trips * hours vehicles
        rates = spread_static(trip.trips * hours, config.demand_scale, config.profile,
                              config.interval, intervals)
        ods.append(PlannedOD(
            id=od_id(trip.origin, trip.destination), origin_node=trip.origin,
            destination_node=trip.destination, origin=trip.origin,
            destination=trip.destination, demand=rates,
            paths=od_paths(routing, trip.origin, trip.destination, config.k, config.max_overlap),
            vehicles=sum(rates) * config.interval / 3600.0))
    return tuple(ods)


def _signal_count(tll_file: Path) -> int:
    if not tll_file.is_file():
        return 0
    return sum(1 for _ in ET.parse(tll_file).getroot().iter("tlLogic"))


def _contents(directory: Path, nodes: int, links: int, signals: int) -> tuple[str, ...]:
    present = [name for name in PLAIN_FILES if (directory / name).is_file()]
    return (f"- {', '.join(f'`{n}`' for n in present)}: netconvert's plain output, "
            f"{nodes} nodes, {links} edges, {signals} signal programs (`net.tll.xml`, kept as "
            "netconvert wrote them).",)


def _routes_choice(options: PlainOptions, found: EdgeODs, config: ImportConfig,
                   horizon: int, begin: int) -> str:
    how = "--begin" if options.begin is not None else \
        "--begin: the first departure rounded down to a whole interval"
    start = ("from SUMO time 0 s" if not begin else
             f"from SUMO time {begin} s ({how}), the scenario's 0 s; the signal programs are "
             "kept as they are, and SUMO runs the scenario from its own 0 s, so a program's "
             f"phase at scenario time t may differ from the source's at t + {begin} s")
    text = (f"Demand: the vehicles of the demand files, by edge pair (first edge, last edge of "
            f"the route or trip), counted by departure time into {config.interval} s intervals "
            f"over the horizon of {horizon} s {start}, x {config.demand_scale:g} "
            "(--demand-scale); a "
            "random flow (probability, exp period) counts with its mean. "
            f"{found.pairs} edge pairs, {found.vehicles:.1f} vehicles. The "
            f"{options.max_ods} pairs with most vehicles (--max-ods) are ODs with k paths "
            f"({len(found.main)} kept, controllable); the next {options.max_background} "
            f"(--max-background) are uncontrolled background ODs on their given routes (paths = "
            "the distinct routes driven, at most 20, a trip's vehicles on the shortest path; "
            f"baseline ratios = their shares of the pair's vehicles): {len(found.background)} "
            "kept.")
    for count, what in ((found.dropped_vehicles, f"vehicles of {found.dropped_pairs} smaller "
                         "pairs beyond these bounds"),
                        (found.late_vehicles, "vehicles departing at or after the horizon"),
                        (found.early_vehicles, "vehicles departing before the scenario's 0 s"),
                        (found.same_edge_vehicles, "vehicles starting and ending on one edge"),
                        (found.unroutable_vehicles, "vehicles of trips without a path in the "
                         f"network ({found.unroutable_pairs} whole pairs; SUMO's routers "
                         "discard them too)")):
        if count > 0:
            text += f" Left out: {count:.1f} {what}."
    return text + (" Departure times inside an interval follow the scenario's rule (evenly "
                   "spread), not the file's.")


def _fringe_choice(options: PlainOptions, config: ImportConfig, horizon: int, ods: int) -> str:
    return (f"Demand (no --routes): trips between {options.zones} fringe zones (--zones). A "
            "fringe node is a node whose edges all meet one neighbouring node (a road cut at "
            "the edge of the extract, or a dead end) in the outer half of the network (at least "
            "half the largest node distance from the centroid); zones are equal sectors of "
            "angle around the centroid (the first from due east, counter-clockwise); a zone's "
            "origin (destination) edge is its entry (exit) edge with most lanes, then highest "
            f"speed, then smallest id. Each origin edge sends {VEH_H_PER_LANE:g} veh/h per lane "
            f"x {config.demand_scale:g} (--demand-scale), split equally over the zones it "
            f"reaches ({ods} ODs), spread over the horizon of {horizon} s by the "
            f"{config.profile} profile (totals kept).")


def _choices(config: ImportConfig, horizon: int, demand: str, controlled: int,
             observed: int) -> tuple[str, ...]:
    return (
        f"Timing: interval {config.interval} s, horizon {horizon} s, clearance "
        f"{config.clearance} s.",
        demand,
        "ODs run edge to edge: vehicles depart on the first edge and arrive at the end of the "
        "last (no virtual edges).",
        f"Paths: up to k = {config.k} loop-free shortest paths by free-flow time per OD (Yen, "
        "on the built SUMO network's connections), dropping a path that shares more than "
        f"{config.max_overlap:g} of its length with one already chosen.",
        f"Controlled: the {config.controlled} OD(s) with most demand among those with at least "
        f"2 paths and k paths ({controlled} found); background ODs are never controlled.",
        f"Observed: the {config.observe} link(s) with the most mean demand on shortest paths, "
        f"among the links of controlled paths ({observed} found).",
        "Uncontrolled ODs with k paths keep a fixed baseline split: all on their shortest "
        "path, until `transrl-sumo baseline DIR` stores a user-equilibrium split per interval "
        "(ue_baseline.json); background ODs keep their explicit route shares (they win).",
        "Edge lengths are written explicitly (0.01 m) from the network netconvert built from the "
        "source, so that rebuilding with other junction options keeps them; lanes, speeds, "
        "connections and signal programs are netconvert's plain output.",
    )
