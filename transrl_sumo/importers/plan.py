"""Turn a :class:`~.model.SourceNetwork`, its built network and an :class:`~.config.ImportConfig`
into the scenario to write (:class:`ImportPlan`): timing, demand per interval, paths, controlled
ODs and observed links. No files are touched here.

Units: s, m, m/s, veh/h (demand per interval), vehicles (totals).

Arterial alternative: when the source marks freeway links (:attr:`.model.SourceLink.freeway`),
every OD gets one more path, the shortest one with every freeway link's free-flow time
multiplied by :data:`FREEWAY_PENALTY`, if its freeway share (freeway length / length of the
non-connector links) is at least :data:`~.selection.MIN_FREEWAY_SHARE_GAP` below the lowest of
the k paths'.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

from transrl_sumo.importers.check import fail
from transrl_sumo.importers.config import STATIC_HORIZON_S, ImportConfig
from transrl_sumo.importers.model import SourceDemand, SourceLink, SourceNetwork, SourceNode
from transrl_sumo.importers.network import NetworkPlan
from transrl_sumo.importers.paths import od_paths, zone_routing_graph
from transrl_sumo.importers.profile import resample, source_horizon, spread_static
from transrl_sumo.importers.selection import (
    MIN_FREEWAY_SHARE_GAP,
    PlannedOD,
    controlled_ods,
    observed_links,
)
from transrl_sumo.importers.zones import VIRTUAL_LENGTH_M
from transrl_sumo.scenario.load import MAX_PATHS
from transrl_sumo.scenario.model import RoadNetwork
from transrl_sumo.scenario.paths import RoutingGraph, first_gap

#: Factor on freeway links' free-flow time in the search of an OD's arterial alternative.
FREEWAY_PENALTY = 3.0


@dataclass(frozen=True)
class ImportPlan:
    """Everything the writer puts into the scenario directory.

    Attributes:
        name, description, source: scenario name, one-line description, where the data came from.
        interval, intervals, clearance: timing (s, count, s).
        nodes, links: the network with coordinates (m), virtual edges included.
        ods: ODs with positive demand, in source order.
        controlled: ids of controlled ODs; observed: observed link ids.
        notes: the reader's conversion notes; choices: the importer's, one sentence each.
        contents: README lines describing the network files (empty: the writer's own line
            for ``net.nod.xml`` and ``net.edg.xml``).
        vehicle: ``[vehicle]`` values of scenario.toml (empty: SUMO's default car).
    """

    name: str
    description: str
    source: str
    interval: int
    intervals: int
    clearance: int
    nodes: tuple[SourceNode, ...]
    links: tuple[SourceLink, ...]
    ods: tuple[PlannedOD, ...]
    controlled: frozenset[str]
    observed: tuple[str, ...]
    notes: tuple[str, ...]
    choices: tuple[str, ...]
    contents: tuple[str, ...] = ()
    vehicle: Mapping[str, float] = field(default_factory=dict)

    @property
    def vehicles(self) -> float:
        """Mean vehicles over the horizon."""
        return sum(od.vehicles for od in self.ods)


def plan_scenario(source: SourceNetwork, network: NetworkPlan, built: RoadNetwork,
                  config: ImportConfig) -> ImportPlan:
    """The scenario of ``source`` on its built network ``built`` under ``config``.

    Raises:
        ScenarioError: an OD without a path, a given path SUMO cannot drive (naming the file
            and line the reader gave).
        UsageError: a horizon that cuts off the source's demand.
    """
    interval = config.interval
    horizon = _horizon(source, config)
    intervals = horizon // interval
    routing = zone_routing_graph(built, network.zones, frozenset(network.origin_edge.values()),
                                 frozenset(network.destination_edge.values()))
    freeway = frozenset(link.id for link in network.links if link.freeway)
    share = _freeway_share(built, freeway, network.connectors)
    arterial = (replace(routing, cost={e: c * FREEWAY_PENALTY if e in freeway else c
                                       for e, c in routing.cost.items()}, _to_sink={})
                if freeway else None)
    ods = []
    for entry in (d for d in source.demand if sum(d.rates) > 0):
        rates = _rates(source, entry, config, intervals)
        first, last = (network.origin_edge[entry.origin],
                       network.destination_edge[entry.destination])
        paths = _paths(source, entry, routing, first, last, config)
        if arterial is not None and (entry.origin, entry.destination) not in source.paths:
            paths = _with_arterial(paths, arterial, first, last, share)
        ods.append(PlannedOD(
            id=f"{entry.origin}-{entry.destination}", origin_node=entry.origin,
            destination_node=entry.destination, origin=first, destination=last,
            demand=rates, paths=paths,
            vehicles=sum(rates) * interval / 3600.0, where=entry.where))
    controlled = controlled_ods(ods, config.controlled, {
        od.id: tuple(map(share, od.paths)) for od in ods} if freeway else None)
    observed = observed_links(ods, controlled, network.connectors, config.observe)
    choices = _choices(source, config, horizon, network.laid_out, ods, controlled, observed,
                       _missing_movements(built), bool(freeway))
    return ImportPlan(
        name=config.name or source.name,
        description=f"Imported from {source.source}: {len(source.nodes)} nodes, "
        f"{len(source.links)} links, {len(ods)} ODs ({len(controlled)} controlled)",
        source=source.source, interval=interval, intervals=intervals,
        clearance=config.clearance, nodes=network.nodes, links=network.links, ods=tuple(ods),
        controlled=controlled, observed=observed, notes=source.notes, choices=choices)


def _horizon(source: SourceNetwork, config: ImportConfig) -> int:
    """s: the option, else one hour for a static matrix, else the source's demand period."""
    if config.horizon is not None:
        return config.horizon
    if source.demand_interval is None:
        return max(config.interval, STATIC_HORIZON_S // config.interval * config.interval)
    longest = max((len(d.rates) for d in source.demand), default=1)
    return source_horizon(longest, source.demand_interval, config.interval)


def _rates(source: SourceNetwork, entry: SourceDemand, config: ImportConfig,
           intervals: int) -> tuple[float, ...]:
    if source.demand_interval is None:
        return spread_static(entry.rates[0], config.demand_scale, config.profile,
                             config.interval, intervals)
    return resample(entry.rates, source.demand_interval, config.demand_scale, config.interval,
                    intervals)


def _paths(source: SourceNetwork, entry: SourceDemand, routing: RoutingGraph, first: str,
           last: str, config: ImportConfig) -> tuple[tuple[str, ...], ...]:
    """The OD's edge paths: the source's own (between its virtual edges) if it gives them, else
    the k shortest."""
    od = f"OD {entry.origin} -> {entry.destination}"
    given = source.paths.get((entry.origin, entry.destination))
    if given:
        if len(given) > MAX_PATHS:
            fail(source, entry.where, f"{od} has {len(given)} given paths, at most {MAX_PATHS} "
                 "are allowed")
        paths = tuple((first, *p, last) for p in given)
        for i, path in enumerate(paths):
            gap = first_gap(routing.network, path)
            if gap is not None:
                fail(source, entry.where, f"{od}: given path {i} cannot be driven in the built "
                     f"SUMO network ({gap}; netconvert builds no movement turning back by 160 "
                     "degrees or more)")
        return paths
    paths = od_paths(routing, first, last, config.k, config.max_overlap)
    if not paths:
        fail(source, entry.where, f"no path from node {entry.origin} to node "
             f"{entry.destination} (zones may not be passed through, nor movements turning "
             "back by 160 degrees or more)")
    return paths


def _freeway_share(built: RoadNetwork, freeway: frozenset[str], connectors: frozenset[str]
                   ) -> Callable[[tuple[str, ...]], float]:
    """path -> freeway length / length of its non-connector edges (0 for none)."""
    def share(path: tuple[str, ...]) -> float:
        real = [built.edges[e].length for e in path if e not in connectors]
        fast = sum(built.edges[e].length for e in path if e in freeway)
        return fast / sum(real) if real else 0.0
    return share


def _with_arterial(paths: tuple[tuple[str, ...], ...], arterial: RoutingGraph, first: str,
                   last: str, share: Callable[[tuple[str, ...]], float]
                   ) -> tuple[tuple[str, ...], ...]:
    """``paths`` and, if it is a genuine alternative, the OD's arterial path (module doc)."""
    if len(paths) >= MAX_PATHS:
        return paths
    found = od_paths(arterial, first, last, 1, 1.0)
    if not found or found[0] in paths:
        return paths
    if share(found[0]) > min(map(share, paths)) - MIN_FREEWAY_SHARE_GAP + 1e-12:
        return paths
    return (*paths, found[0])


def _missing_movements(built: RoadNetwork) -> tuple[int, int]:
    """(movements netconvert did not build, movements): pairs of edges meeting at a junction,
    immediate reversals (a -> b, b -> a) not counted."""
    leaving: dict[str, list[str]] = {}
    for edge in built.edges.values():
        leaving.setdefault(edge.from_node, []).append(edge.id)
    missing = total = 0
    for edge in built.edges.values():
        for nxt in leaving.get(edge.to_node, ()):
            if built.edges[nxt].to_node != edge.from_node:
                total += 1
                missing += nxt not in edge.successors
    return missing, total


def _choices(source: SourceNetwork, config: ImportConfig, horizon: int, laid_out: bool,
             ods: list[PlannedOD], controlled: frozenset[str], observed: tuple[str, ...],
             movements: tuple[int, int], freeways: bool) -> tuple[str, ...]:
    given = sum(1 for od in ods if (od.origin_node, od.destination_node) in source.paths)
    dropped = sum(1 for d in source.demand if sum(d.rates) <= 0)
    choices = [
        f"Timing: interval {config.interval} s, horizon {horizon} s, clearance "
        f"{config.clearance} s.",
        _demand_choice(source, config, horizon) + (f" {dropped} OD(s) without demand are left "
                                                   "out." if dropped else ""),
        "Every OD end node gets a virtual edge (orig_NODE: a new node to the origin; dest_NODE: "
        f"the destination to a new node), {VIRTUAL_LENGTH_M:g} m long, with the lanes and speed "
        "of the widest and fastest real link there; vehicles depart and arrive on them; they "
        "use the CTM's road-type defaults.",
        f"Paths: up to k = {config.k} loop-free shortest paths by free-flow time per OD (Yen, "
        "on the built SUMO network's connections), dropping a path that shares more than "
        f"{config.max_overlap:g} of its length with one already chosen; zone nodes are never "
        "passed through; netconvert (--no-turnarounds) builds no movement turning back by 160 "
        f"degrees or more, so no path uses one ({movements[0]} of the {movements[1]} movements "
        "between edges here)."
        + (f" {given} OD(s) use the source's own paths." if given else ""),
        *((f"Arterial alternatives: every OD gets one more path, the shortest path with "
           f"freeway free-flow times x {FREEWAY_PENALTY:g}, if its "
           f"freeway share (freeway length / non-connector length) is at least "
           f"{MIN_FREEWAY_SHARE_GAP:g} below every other path's "
           f"({sum(len(od.paths) for od in ods)} paths in all).",) if freeways else ()),
        f"Controlled: the {config.controlled} OD(s) with most demand among those with at least "
        "2 paths" + (f" whose freeway shares differ by at least {MIN_FREEWAY_SHARE_GAP:g} "
                     "(a genuine freeway/arterial alternative)" if freeways else "")
        + f" ({len(controlled)} found).",
        f"Observed: the {config.observe} link(s) with the most mean demand on shortest paths, "
        f"among the non-connector links of controlled paths ({len(observed)} found).",
        "Uncontrolled ODs keep a fixed baseline split: all on their shortest path, until "
        "`transrl-sumo baseline DIR` stores a user-equilibrium split per interval over all "
        "ODs (ue_baseline.json), which they then follow.",
        "Edge lengths and speeds are written explicitly in net.edg.xml, rounded to 0.01 m and "
        "0.01 m/s (the precision of SUMO's network files); nodes are priority junctions "
        "unless the conversion notes above give them traffic lights.",
    ]
    if laid_out:
        choices.append("The source has no node coordinates: nodes are placed by a spring layout "
                       "(seed 0) scaled to the median link length; lengths stay explicit.")
    return tuple(choices)


def _demand_choice(source: SourceNetwork, config: ImportConfig, horizon: int) -> str:
    if source.demand_interval is None:
        shape = ("peak profile, rate(t) = mean * (1 - 0.5 cos(2 pi t / H)): half the mean "
                 "rate at the ends, 1.5 times it at mid-horizon" if config.profile == "peak"
                 else "flat profile (a constant rate)")
        return (f"Demand: each OD's static trips x {config.demand_scale:g} (--demand-scale) all "
                f"depart within the horizon H = {horizon} s, with the {shape}; each interval "
                "gets the exact mean of rate(t) over it, so the totals are kept.")
    return (f"Demand: the source's rates per {source.demand_interval:g} s interval x "
            f"{config.demand_scale:g} (--demand-scale), moved into {config.interval} s "
            "intervals by time overlap (totals kept); --profile does not apply.")
