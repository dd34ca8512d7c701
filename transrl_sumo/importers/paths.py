"""Path sets of imported ODs: k loop-free shortest paths by free-flow time, overlap-filtered.

Paths are searched on the *built* SUMO network (its edge-to-edge connections), so every path is
one SUMO can drive: netconvert (``--no-turnarounds``) builds no movement that turns back by 160
degrees or more, and such a movement is never used. Rules (each said in the scenario's README):

- Cost of an edge: its free-flow time, length / speed (s), of the built network.
- Zone nodes are never passed through: a movement across a zone node is allowed only from the
  zone's virtual origin edge or into its virtual destination edge.
- Paths are node-loop-free, found shortest first by Yen's algorithm on the edge graph (a spur may
  not enter a node of its root path); each spur search is an A* search whose heuristic is the
  exact free-flow time to the destination in the whole graph (one reverse Dijkstra per
  destination), which keeps Anaheim-sized imports to seconds.
- Overlap filter: a candidate whose length shared with a path already chosen exceeds
  ``max_overlap`` of its own length is skipped. At most :data:`CANDIDATES_PER_PATH` * k
  candidates are looked at per OD.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass, field

from transrl_sumo.scenario.model import RoadNetwork
from transrl_sumo.scenario.paths import overlap_share

#: Candidates examined per wanted path before giving up on more distinct ones.
CANDIDATES_PER_PATH = 4


@dataclass(frozen=True)
class RoutingGraph:
    """The edge graph paths are searched on.

    Attributes:
        network: the built network (edges, lengths).
        out: edge -> edges that may follow it (connected, and not across a zone).
        into: edge -> edges it may follow.
        cost: edge -> free-flow time, s.
        head: edge -> the junction it leads to.
    """

    network: RoadNetwork
    out: dict[str, tuple[str, ...]]
    into: dict[str, tuple[str, ...]]
    cost: dict[str, float]
    head: dict[str, str]
    _to_sink: dict[str, dict[str, float]] = field(default_factory=dict, compare=False)

    def time_to(self, sink: str) -> dict[str, float]:
        """Free-flow time (s) from the end of every edge that reaches ``sink`` to the end of
        ``sink`` (cached)."""
        if sink not in self._to_sink:
            self._to_sink[sink] = _reverse_dijkstra(self, sink)
        return self._to_sink[sink]


def routing_graph(network: RoadNetwork, zones: frozenset[str], origin_edges: frozenset[str],
                  destination_edges: frozenset[str]) -> RoutingGraph:
    """The edge graph of ``network`` in which no path crosses a zone node."""
    out: dict[str, tuple[str, ...]] = {}
    into: dict[str, list[str]] = {}
    for edge_id in sorted(network.edges):
        edge = network.edges[edge_id]
        allowed = tuple(b for b in edge.successors
                        if edge.to_node not in zones or edge_id in origin_edges
                        or b in destination_edges)
        out[edge_id] = allowed
        for b in allowed:
            into.setdefault(b, []).append(edge_id)
    return RoutingGraph(network=network, out=out,
                        into={e: tuple(tails) for e, tails in into.items()},
                        cost={e: edge.free_flow_time for e, edge in network.edges.items()},
                        head={e: edge.to_node for e, edge in network.edges.items()})


def k_paths(routing: RoutingGraph, origin: str, destination: str, k: int,
            max_overlap: float) -> tuple[tuple[str, ...], ...]:
    """Up to ``k`` paths (edge-id tuples) from edge ``origin`` to edge ``destination``, shortest
    first; empty if the destination cannot be reached."""
    chosen: list[tuple[str, ...]] = []
    for path in itertools.islice(_simple_paths(routing, origin, destination),
                                 CANDIDATES_PER_PATH * k):
        if all(overlap_share(routing.network, path, other) <= max_overlap for other in chosen):
            chosen.append(path)
            if len(chosen) == k:
                break
    return tuple(chosen)


def path_nodes(network: RoadNetwork, path: tuple[str, ...]) -> list[str]:
    """The junctions a path visits, in order."""
    return [network.edges[path[0]].from_node] + [network.edges[e].to_node for e in path]


def _simple_paths(routing: RoutingGraph, source: str, sink: str) -> Iterator[tuple[str, ...]]:
    """Node-loop-free edge paths from ``source`` to ``sink``, shortest first (Yen)."""
    network = routing.network
    to_sink = routing.time_to(sink)
    first = _astar(routing, to_sink, source, sink, set(), set())
    if first is None:
        return
    accepted = [first]
    seen = {first}
    candidates: list[tuple[float, int, tuple[str, ...]]] = []
    order = itertools.count()
    if _loop_free(network, first):
        yield first
    while True:
        last = accepted[-1]
        nodes = path_nodes(network, last)
        for i in range(len(last) - 1):
            root = last[:i + 1]
            banned_arcs = {(p[i], p[i + 1]) for p in accepted if p[:i + 1] == root}
            spur = _astar(routing, to_sink, last[i], sink, set(nodes[:i + 2]), banned_arcs)
            if spur is None or root[:-1] + spur in seen:
                continue
            path = root[:-1] + spur
            seen.add(path)
            heapq.heappush(candidates, (sum(map(routing.cost.__getitem__, path)), next(order),
                                        path))
        if not candidates:
            return
        accepted.append(heapq.heappop(candidates)[2])
        if _loop_free(network, accepted[-1]):
            yield accepted[-1]


def _loop_free(network: RoadNetwork, path: tuple[str, ...]) -> bool:
    nodes = path_nodes(network, path)
    return len(set(nodes)) == len(nodes)


def _astar(routing: RoutingGraph, to_sink: dict[str, float], source: str, sink: str,
           banned_nodes: set[str], banned_arcs: set[tuple[str, str]]) -> tuple[str, ...] | None:
    """Fastest edge path from ``source`` to ``sink`` entering no banned node or movement
    (A*, exact heuristic); ``source`` itself may end at a banned node."""
    if source not in to_sink:
        return None
    cost, heads, out = routing.cost, routing.head, routing.out
    best = {source: 0.0}
    previous: dict[str, str] = {}
    heap = [(to_sink[source], 0.0, source)]
    done: set[str] = set()
    while heap:
        _, time, edge = heapq.heappop(heap)
        if edge in done:
            continue
        if edge == sink:
            path = [edge]
            while edge != source:
                edge = previous[edge]
                path.append(edge)
            return tuple(reversed(path))
        done.add(edge)
        for head in out[edge]:
            if (head not in to_sink or heads[head] in banned_nodes
                    or (edge, head) in banned_arcs):
                continue
            arrival = time + cost[head]
            if arrival < best.get(head, math.inf):
                best[head] = arrival
                previous[head] = edge
                heapq.heappush(heap, (arrival + to_sink[head], arrival, head))
    return None


def _reverse_dijkstra(routing: RoutingGraph, sink: str) -> dict[str, float]:
    times = {sink: 0.0}
    heap = [(0.0, sink)]
    while heap:
        time, edge = heapq.heappop(heap)
        if time > times[edge]:
            continue
        for tail in routing.into.get(edge, ()):
            arrival = time + routing.cost[edge]
            if arrival < times.get(tail, math.inf):
                times[tail] = arrival
                heapq.heappush(heap, (arrival, tail))
    return times
