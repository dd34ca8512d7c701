"""Default demand of a network without a demand file: trips between fringe zones.

Rules (each said in the scenario's README):

- A *fringe node* is a node whose edges all lead to or come from one neighbouring node (a road
  cut at the edge of the extract, or a dead end) and that lies in the outer half of the network:
  its distance from the centroid of all nodes is at least :data:`OUTER_SHARE` of the largest
  such distance. Entry edges leave a fringe node; exit edges enter one.
- Zones: the fringe nodes are grouped by their angle around the centroid into ``zones`` equal
  sectors (the first from due east, counter-clockwise). A zone's origin edge is its entry edge
  with most lanes, then highest speed limit, then smallest id; its destination edge likewise
  among its exit edges.
- Trips: each zone's origin edge sends :data:`VEH_H_PER_LANE` veh/h per lane (times
  ``--demand-scale``) in total, split equally over the other zones whose destination edge it
  reaches; the result is a static matrix spread over the horizon by ``--profile``.

Units: m (coordinates), veh/h.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from transrl_sumo.errors import ScenarioError
from transrl_sumo.importers.paths import od_paths
from transrl_sumo.scenario.model import RoadNetwork
from transrl_sumo.scenario.paths import RoutingGraph

#: Demand of a zone's origin edge, veh/h per lane: light (1/24 of a lane's 1800 veh/h). The
#: central Helsinki extract clears it in SUMO (micro, no teleports); at twice this it gridlocks.
VEH_H_PER_LANE = 75.0
#: A fringe node lies at least this share of the largest node distance from the centroid.
OUTER_SHARE = 0.5


@dataclass(frozen=True)
class FringeTrip:
    """Static demand of one fringe OD.

    Attributes:
        origin, destination: edge ids.
        trips: veh/h before --demand-scale (spread over the horizon by the profile).
        zones: (origin zone, destination zone) indices.
    """

    origin: str
    destination: str
    trips: float
    zones: tuple[int, int]


def node_coordinates(nodes_file: Path) -> dict[str, tuple[float, float]]:
    """Node id -> (x, y) m from a plain ``*.nod.xml``."""
    return {n.get("id"): (float(n.get("x")), float(n.get("y")))
            for n in ET.parse(nodes_file).getroot().iter("node")}


def fringe_trips(network: RoadNetwork, coordinates: dict[str, tuple[float, float]],
                 routing: RoutingGraph, zones: int, where: Path) -> tuple[FringeTrip, ...]:
    """The default trips between fringe zones.

    Raises:
        ScenarioError: (at ``where``) if no two zones are connected.
    """
    centroid = _centroid(coordinates)
    fringe = _fringe_nodes(network, coordinates, centroid)
    sector = {node: _sector(coordinates[node], centroid, zones) for node in fringe}
    origins = _zone_edges(network, sector, leaving=True)
    destinations = _zone_edges(network, sector, leaving=False)
    trips: list[FringeTrip] = []
    for i, origin in sorted(origins.items()):
        reached = [(j, dest) for j, dest in sorted(destinations.items())
                   if j != i and od_paths(routing, origin, dest, 1, 1.0)]
        lanes = network.edges[origin].lanes
        trips += [FringeTrip(origin=origin, destination=dest,
                             trips=VEH_H_PER_LANE * lanes / len(reached), zones=(i, j))
                  for j, dest in reached]
    if not trips:
        raise ScenarioError(where, f"no default demand: none of the {zones} fringe zones "
                            f"({len(fringe)} fringe nodes) reaches another (give --routes)")
    return tuple(trips)


def _centroid(coordinates: dict[str, tuple[float, float]]) -> tuple[float, float]:
    xs = [p[0] for p in coordinates.values()]
    ys = [p[1] for p in coordinates.values()]
    return sum(xs) / len(xs), sum(ys) / len(ys)


def _fringe_nodes(network: RoadNetwork, coordinates: dict[str, tuple[float, float]],
                  centroid: tuple[float, float]) -> list[str]:
    neighbours: dict[str, set[str]] = {}
    for edge in network.edges.values():
        neighbours.setdefault(edge.from_node, set()).add(edge.to_node)
        neighbours.setdefault(edge.to_node, set()).add(edge.from_node)
    distance = {n: math.dist(coordinates[n], centroid) for n in neighbours}
    far = max(distance.values(), default=0.0)
    return sorted(n for n, others in neighbours.items()
                  if len(others) == 1 and distance[n] >= OUTER_SHARE * far)


def _sector(point: tuple[float, float], centroid: tuple[float, float], zones: int) -> int:
    angle = math.atan2(point[1] - centroid[1], point[0] - centroid[0]) % (2 * math.pi)
    return min(zones - 1, int(angle / (2 * math.pi / zones)))


def _zone_edges(network: RoadNetwork, sector: dict[str, int], leaving: bool) -> dict[int, str]:
    """Zone -> its origin edge (``leaving``: edges leaving a fringe node) or destination edge."""
    best: dict[int, tuple[tuple[int, float, str], str]] = {}
    for edge in network.edges.values():
        node = edge.from_node if leaving else edge.to_node
        if node not in sector:
            continue
        rank = (-edge.lanes, -edge.speed, edge.id)
        zone = sector[node]
        if zone not in best or rank < best[zone][0]:
            best[zone] = (rank, edge.id)
    return {zone: edge for zone, (_, edge) in best.items()}
