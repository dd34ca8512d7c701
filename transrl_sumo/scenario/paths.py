"""Path sets: checking explicit paths and computing k shortest loop-free paths.

Paths are sequences of edge ids. The k-shortest search runs on the *edge* graph (an arc a -> b
when the network has a connection from edge a to edge b), so turn restrictions are honoured. The
cost is free-flow travel time (s). Near-duplicates are dropped: a candidate whose length-weighted
overlap with an already chosen path exceeds ``max_overlap`` of its own length is skipped.
"""

from __future__ import annotations

import itertools

from transrl_sumo.scenario.model import RoadNetwork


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


def k_shortest_paths(
    network: RoadNetwork,
    origin: str,
    destination: str,
    k: int,
    max_overlap: float = 0.9,
    max_candidates: int = 200,
) -> tuple[tuple[str, ...], ...]:
    """Up to ``k`` loop-free paths from edge ``origin`` to edge ``destination``, shortest first.

    Ties in free-flow time are broken by the edge-id sequence, so the result is deterministic.
    Returns an empty tuple when the destination is unreachable.
    """
    import networkx as nx

    graph = nx.DiGraph()
    for edge in network.edges.values():
        graph.add_node(edge.id)
        for succ in edge.successors:
            graph.add_edge(edge.id, succ, weight=network.edges[succ].free_flow_time)
    if not (origin in graph and destination in graph and nx.has_path(graph, origin, destination)):
        return ()
    chosen: list[tuple[str, ...]] = []
    candidates = nx.shortest_simple_paths(graph, origin, destination, weight="weight")
    for candidate in itertools.islice(candidates, max_candidates):
        path = tuple(candidate)
        if all(overlap_share(network, path, other) <= max_overlap for other in chosen):
            chosen.append(path)
        if len(chosen) == k:
            break
    return tuple(chosen)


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
