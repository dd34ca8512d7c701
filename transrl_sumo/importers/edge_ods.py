"""Edge-to-edge ODs from the vehicle releases of SUMO demand files (:mod:`.sumo_demand`).

Rules (each said in the scenario's README):

- An edge pair is (first edge, last edge) of a vehicle's route or trip; its vehicles are counted
  by departure time into the scenario's intervals (a random flow by its mean), times
  ``--demand-scale``; vehicles departing before the scenario's start (``--begin``: the releases
  arrive here shifted so that it is 0 s) or at or after the horizon are left out (and counted).
  Vehicles whose route starts and ends on one edge are left out (an OD needs two edges).
- The ``max_ods`` pairs with most vehicles (ties by origin, destination) become ODs with up to
  k shortest paths (:mod:`.paths`); the controlled ODs are chosen among them.
- The next ``max_background`` pairs are uncontrolled *background* ODs on their given routes:
  paths = the distinct routes driven (the :data:`~transrl_sumo.scenario.load.MAX_PATHS` most
  used; a trip's vehicles take the pair's shortest path), baseline ratios = their shares of the
  pair's vehicles (over the whole horizon).
- Smaller pairs are left out (and counted), so that the scenario stays loadable.
- A trip (or a pair of trips) without any path in the network is left out and counted, as
  SUMO's routers discard a vehicle without a valid route; the next pairs move up.

Units: s, veh, veh/h.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from transrl_sumo.errors import ScenarioError
from transrl_sumo.importers.paths import od_paths
from transrl_sumo.importers.selection import PlannedOD
from transrl_sumo.importers.sumo_demand import Release
from transrl_sumo.scenario.load import MAX_PATHS
from transrl_sumo.scenario.model import RoadNetwork
from transrl_sumo.scenario.paths import RoutingGraph, first_gap


@dataclass
class _Pair:
    """Vehicles of one edge pair: per interval and per route (None: trips)."""

    bins: list[float]
    by_route: dict[tuple[str, ...] | None, float] = field(default_factory=dict)
    where: tuple[Path, str] | None = None

    @property
    def vehicles(self) -> float:
        return sum(self.bins)


@dataclass(frozen=True)
class EdgeODs:
    """The ODs of an import from demand files and what was left out.

    Attributes:
        main: ODs with k paths (controllable), most vehicles first.
        background: uncontrolled ODs on their given routes.
        pairs: distinct edge pairs with vehicles in the horizon.
        vehicles: vehicles in the horizon (after --demand-scale).
        dropped_pairs, dropped_vehicles: pairs beyond the bounds and their vehicles.
        late_vehicles: vehicles departing at or after the horizon.
        early_vehicles: vehicles departing before 0 s (the scenario's start).
        same_edge_vehicles: vehicles whose route starts and ends on one edge.
        unroutable_pairs, unroutable_vehicles: trips without a path: pairs (all of whose
            vehicles are such trips) and vehicles.
    """

    main: tuple[PlannedOD, ...]
    background: tuple[PlannedOD, ...]
    pairs: int
    vehicles: float
    dropped_pairs: int
    dropped_vehicles: float
    late_vehicles: float
    early_vehicles: float
    same_edge_vehicles: float
    unroutable_pairs: int = 0
    unroutable_vehicles: float = 0.0


def check_releases(releases: tuple[Release, ...], network: RoadNetwork) -> None:
    """Every edge named must exist and every given route be drivable in ``network``.

    Raises:
        ScenarioError: naming the file and line of the first bad vehicle, trip or flow.
    """
    for release in releases:
        route = release.route or (release.origin, release.destination)
        for edge in route:
            if edge not in network.edges:
                raise ScenarioError(release.where[0], f"{release.where[1]}: unknown edge "
                                    f"{edge!r} (not in the network)")
        if release.route is not None and len(release.route) > 1:
            gap = first_gap(network, release.route)
            if gap is not None:
                raise ScenarioError(release.where[0], f"{release.where[1]}: the route cannot "
                                    f"be driven in the network ({gap})")


def edge_ods(releases: tuple[Release, ...], routing: RoutingGraph, interval: int,
             intervals: int, scale: float, k: int, max_overlap: float, max_ods: int,
             max_background: int) -> EdgeODs:
    """ODs of ``releases`` (checked by :func:`check_releases`) over ``intervals`` intervals."""
    pairs: dict[tuple[str, str], _Pair] = {}
    late = early = same_edge = 0.0
    for release in releases:
        bins, beyond = _bins(release, interval, intervals)
        before = release.vehicles_between(-math.inf, 0.0)
        if release.origin == release.destination:
            same_edge += (sum(bins) + beyond + before) * scale
            continue
        late += beyond * scale
        early += before * scale
        pair = pairs.setdefault((release.origin, release.destination),
                                _Pair(bins=[0.0] * intervals, where=release.where))
        for i, count in enumerate(bins):
            pair.bins[i] += count * scale
        pair.by_route[release.route] = pair.by_route.get(release.route, 0.0) + sum(bins) * scale
    ranked = sorted(((key, p) for key, p in pairs.items() if p.vehicles > 0),
                    key=lambda item: (-item[1].vehicles, item[0]))
    main: list[PlannedOD] = []
    background: list[PlannedOD] = []
    unroutable_pairs, unroutable_vehicles = 0, 0.0
    rest_from = len(ranked)
    for index, (key, pair) in enumerate(ranked):
        if len(main) < max_ods:
            od, kept = _main_od(key, pair, routing, interval, k, max_overlap), main
        elif len(background) < max_background:
            od, kept = _background_od(key, pair, routing, interval), background
        else:
            rest_from = index
            break
        if od is None:
            unroutable_pairs += 1
        else:
            kept.append(od)
        unroutable_vehicles += pair.vehicles - (od.vehicles if od is not None else 0.0)
    rest = ranked[rest_from:]
    return EdgeODs(main=tuple(main), background=tuple(background), pairs=len(ranked),
                   vehicles=sum(p.vehicles for _, p in ranked), dropped_pairs=len(rest),
                   dropped_vehicles=sum(p.vehicles for _, p in rest), late_vehicles=late,
                   early_vehicles=early,
                   same_edge_vehicles=same_edge, unroutable_pairs=unroutable_pairs,
                   unroutable_vehicles=unroutable_vehicles)


def od_id(origin: str, destination: str) -> str:
    """Id of the OD from edge ``origin`` to edge ``destination``."""
    return f"{origin}__{destination}"


def _bins(release: Release, interval: int, intervals: int) -> tuple[list[float], float]:
    """(vehicles per interval, vehicles at or after the horizon) of one release; those before
    0 s are in neither."""
    bins = [0.0] * intervals
    if release.count == 1:
        if release.first < 0.0:
            return bins, 0.0
        index = int(release.first // interval)
        if index >= intervals:
            return bins, release.weight
        bins[index] = release.weight
        return bins, 0.0
    for i in range(intervals):
        bins[i] = release.vehicles_between(i * interval, (i + 1) * interval)
    return bins, release.vehicles_between(intervals * interval, math.inf)


def _rates(pair: _Pair, interval: int) -> tuple[float, ...]:
    return tuple(v * 3600.0 / interval for v in pair.bins)


def _main_od(key: tuple[str, str], pair: _Pair, routing: RoutingGraph, interval: int, k: int,
             max_overlap: float) -> PlannedOD | None:
    """The pair as an OD with k paths; None if there is no path (only trips can have none:
    given routes were checked)."""
    origin, destination = key
    paths = od_paths(routing, origin, destination, k, max_overlap)
    if not paths:
        return None
    return PlannedOD(id=od_id(origin, destination), origin_node=origin,
                     destination_node=destination, origin=origin, destination=destination,
                     demand=_rates(pair, interval), paths=paths, vehicles=pair.vehicles,
                     where=pair.where)


def _background_od(key: tuple[str, str], pair: _Pair, routing: RoutingGraph,
                   interval: int) -> PlannedOD | None:
    """The pair as a background OD on its routes; its trips without a path are left out (its
    demand scaled down by their share); None if nothing is left."""
    origin, destination = key
    by_path: dict[tuple[str, ...], float] = defaultdict(float)
    for route, vehicles in pair.by_route.items():
        if route is None:
            shortest = od_paths(routing, origin, destination, 1, 1.0)
            if not shortest:
                continue
            route = shortest[0]
        by_path[route] += vehicles
    kept = [(path, vehicles) for path, vehicles in
            sorted(by_path.items(), key=lambda item: (-item[1], item[0]))[:MAX_PATHS]
            if vehicles > 0]
    total = sum(v for _, v in kept)
    if total <= 0:
        return None
    share = sum(by_path.values()) / pair.vehicles  # routable share of the pair's vehicles
    demand = tuple(r * share for r in _rates(pair, interval))
    return PlannedOD(id=od_id(origin, destination), origin_node=origin,
                     destination_node=destination, origin=origin, destination=destination,
                     demand=demand, paths=tuple(p for p, _ in kept),
                     vehicles=pair.vehicles * share, where=pair.where,
                     baseline=tuple(v / total for _, v in kept))
