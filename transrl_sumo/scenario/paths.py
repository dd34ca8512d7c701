"""Path sets: checking explicit paths and searching k shortest loop-free paths.

Paths are sequences of edge ids. The search runs on the *edge* graph of the built network (an arc
a -> b when the network has a connection from edge a to edge b), so turn restrictions are
honoured; a :class:`RoutingGraph` may drop arcs (the importers drop movements across zone
nodes). Rules of :func:`k_paths`, the one search every path set comes from (the scenario loader's
``k`` and the importers'):

- Cost of a path: the sum of its edges' free-flow times, length / speed (s), origin edge
  included.
- Paths are node-loop-free (no junction twice), found shortest first by Yen's algorithm on the
  edge graph (a spur may not enter a junction of its root path); each spur search is an A* search
  whose heuristic is the exact free-flow time to the destination in the whole graph (one reverse
  Dijkstra per destination, cached on the graph).
- Ties in free-flow time (equal float sums) are broken by the order of discovery, never by
  set or dict order, so a path set depends on the network alone: candidates of equal time are
  taken in the order Yen finds them (the spurs of an earlier path first; of one path's spurs,
  the one leaving it at an earlier edge first); within one A* search, of edges with equal
  estimated total time the one reached sooner is expanded first, then the smaller edge id, and
  an edge keeps the first way found to it. (Taking equal-time candidates in edge-id-sequence
  order instead reorders the paths of 105 of the 1406 ODs of the bundled Anaheim import.)
- Overlap filter: a candidate whose length shared with a path already chosen exceeds
  ``max_overlap`` of its own length is skipped. At most ``max_candidates`` candidates are looked
  at, so an OD whose shortest paths all overlap may get fewer than k paths.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from transrl_sumo.scenario.model import RoadNetwork

#: Candidates :func:`k_shortest_paths` (the scenario loader's ``k``) looks at per OD, whatever k.
MAX_CANDIDATES = 200


def first_gap(network: RoadNetwork, path: tuple[str, ...]) -> str | None:
    """Describe the first problem of a path (unknown edge, missing connection), or None."""
    for edge_id in path:
        if edge_id not in network.edges:
            return f"unknown edge {edge_id!r}"
    for a, b in itertools.pairwise(path):
        if b not in network.edges[a].successors:
            return f"edge {a!r} is not connected to {b!r}"
    if len(set(path)) != len(path):
        return "path visits an edge twice"
    return None


def overlap_share(network: RoadNetwork, path: tuple[str, ...], other: tuple[str, ...]) -> float:
    """Length of ``path`` shared with ``other`` divided by the length of ``path`` (0..1)."""
    shared = set(path) & set(other)
    return sum(network.edges[e].length for e in shared) / network.path_length(path)


@dataclass(frozen=True)
class RoutingGraph:
    """The edge graph paths are searched on.

    Attributes:
        network: the built network (edges, lengths).
        out: edge -> edges that may follow it.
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


def routing_graph(network: RoadNetwork,
                  allowed: Callable[[str, str], bool] | None = None) -> RoutingGraph:
    """The edge graph of ``network``: every connection a -> b, or those with ``allowed(a, b)``."""
    out: dict[str, tuple[str, ...]] = {}
    into: dict[str, list[str]] = {}
    for edge_id in sorted(network.edges):
        out[edge_id] = tuple(b for b in network.edges[edge_id].successors
                             if allowed is None or allowed(edge_id, b))
        for b in out[edge_id]:
            into.setdefault(b, []).append(edge_id)
    return RoutingGraph(network=network, out=out,
                        into={e: tuple(tails) for e, tails in into.items()},
                        cost={e: edge.free_flow_time for e, edge in network.edges.items()},
                        head={e: edge.to_node for e, edge in network.edges.items()})


def k_paths(routing: RoutingGraph, origin: str, destination: str, k: int, max_overlap: float,
            max_candidates: int) -> tuple[tuple[str, ...], ...]:
    """Up to ``k`` paths (edge-id tuples) from edge ``origin`` to edge ``destination``, shortest
    first (module doc); empty if the destination cannot be reached.

    ``max_candidates`` bounds the loop-free candidates looked at, accepted or skipped by the
    overlap filter (``max_overlap``, a share of a candidate's length in (0, 1]); the search
    stops at k paths or at that many candidates, whichever comes first. The scenario loader
    passes :data:`MAX_CANDIDATES` whatever k (:func:`k_shortest_paths`), the importers
    ``CANDIDATES_PER_PATH * k`` (:mod:`transrl_sumo.importers.paths`).
    """
    chosen: list[tuple[str, ...]] = []
    for path in itertools.islice(_simple_paths(routing, origin, destination), max_candidates):
        if all(overlap_share(routing.network, path, other) <= max_overlap for other in chosen):
            chosen.append(path)
            if len(chosen) == k:
                break
    return tuple(chosen)


def k_shortest_paths(
    network: RoadNetwork,
    origin: str,
    destination: str,
    k: int,
    max_overlap: float = 0.9,
    max_candidates: int = MAX_CANDIDATES,
    routing: RoutingGraph | None = None,
) -> tuple[tuple[str, ...], ...]:
    """Up to ``k`` loop-free paths from edge ``origin`` to edge ``destination``, shortest first:
    :func:`k_paths` on every connection of ``network`` (or on ``routing``, a graph of it reused
    across ODs), looking at ``max_candidates`` candidates whatever k. Returns an empty tuple when
    the destination is unreachable or every path to it passes a junction twice.
    """
    graph = routing if routing is not None else routing_graph(network)
    return k_paths(graph, origin, destination, k, max_overlap, max_candidates)


def path_nodes(network: RoadNetwork, path: tuple[str, ...]) -> list[str]:
    """The junctions a path visits, in order."""
    return [network.edges[path[0]].from_node] + [network.edges[e].to_node for e in path]


def reachable(network: RoadNetwork, origin: str, destination: str) -> bool:
    """Whether any connected edge sequence leads from ``origin`` to ``destination``."""
    seen = {origin}
    frontier = [origin]
    while frontier:
        current = frontier.pop()
        if current == destination:
            return True
        for succ in network.edges[current].successors:
            if succ not in seen:
                seen.add(succ)
                frontier.append(succ)
    return False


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
    order = itertools.count()  # ties in time: the candidate found first leaves first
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
