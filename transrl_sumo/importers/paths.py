"""Path sets of imported ODs: the scenario layer's k-shortest search on a zone-aware graph.

Paths are searched on the *built* SUMO network (its edge-to-edge connections), so every path is
one SUMO can drive: netconvert (``--no-turnarounds``) builds no movement that turns back by 160
degrees or more, and such a movement is never used. The search itself (free-flow time, Yen with
A* spurs, node-loop-free, ties, overlap filter) is :func:`transrl_sumo.scenario.paths.k_paths`;
what is import-specific (each said in the scenario's README):

- Zone nodes are never passed through: a movement across a zone node is allowed only from the
  zone's virtual origin edge or into its virtual destination edge.
- At most :data:`CANDIDATES_PER_PATH` * k candidates are looked at per OD (the scenario loader's
  ``k`` looks at :data:`~transrl_sumo.scenario.paths.MAX_CANDIDATES` whatever k).
"""

from __future__ import annotations

from transrl_sumo.scenario.model import RoadNetwork
from transrl_sumo.scenario.paths import RoutingGraph, k_paths, routing_graph

#: Candidates examined per wanted path before giving up on more distinct ones.
CANDIDATES_PER_PATH = 4


def zone_routing_graph(network: RoadNetwork, zones: frozenset[str],
                       origin_edges: frozenset[str],
                       destination_edges: frozenset[str]) -> RoutingGraph:
    """The edge graph of ``network`` in which no path crosses a zone node."""
    def allowed(edge_id: str, successor: str) -> bool:
        return (network.edges[edge_id].to_node not in zones or edge_id in origin_edges
                or successor in destination_edges)

    return routing_graph(network, allowed)


def od_paths(routing: RoutingGraph, origin: str, destination: str, k: int,
             max_overlap: float) -> tuple[tuple[str, ...], ...]:
    """Up to ``k`` paths (edge-id tuples) of an imported OD from edge ``origin`` to edge
    ``destination``, shortest first, looking at ``CANDIDATES_PER_PATH * k`` candidates; empty if
    the destination cannot be reached."""
    return k_paths(routing, origin, destination, k, max_overlap, CANDIDATES_PER_PATH * k)
