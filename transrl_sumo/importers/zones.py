"""Virtual origin and destination edges: one per OD end node, so each OD has one of each.

An origin node o gets a new node ``orig_o`` and a virtual edge ``orig_o -> o``; a destination
node d gets ``dest_d`` and ``d -> dest_d``. Vehicles depart on the origin edge and arrive at the
end of the destination edge. A virtual edge is :data:`VIRTUAL_LENGTH_M` long, has as many lanes
and as fast a speed limit as the fastest, widest real link leaving o (entering d), is a
connector (never observed) and has no CTM parameters of its own (the road-type defaults).
Its new node is drawn :data:`VIRTUAL_LENGTH_M` away from o or d, in the direction (of 36, every
10 degrees) that makes the sharpest turn between the virtual edge and the real links there as
small as possible: netconvert (``--no-turnarounds``) builds no movement turning back by 160
degrees or more. Units: m, m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from transrl_sumo.importers.model import SourceLink, SourceNode

#: Length of a virtual origin or destination edge, m.
VIRTUAL_LENGTH_M = 100.0


@dataclass(frozen=True)
class VirtualEdges:
    """The virtual nodes and edges, and the edge id of each OD end node.

    Attributes:
        nodes, links: to add to the network.
        origin_edge: node id -> id of its virtual origin edge.
        destination_edge: node id -> id of its virtual destination edge.
    """

    nodes: tuple[SourceNode, ...]
    links: tuple[SourceLink, ...]
    origin_edge: dict[str, str]
    destination_edge: dict[str, str]


def virtual_edges(nodes: tuple[SourceNode, ...], links: tuple[SourceLink, ...],
                  origins: set[str], destinations: set[str]) -> VirtualEdges:
    """Virtual edges for the given origin and destination node ids (nodes have coordinates)."""
    taken = {n.id for n in nodes} | {link.id for link in links}
    where = {n.id: n for n in nodes}
    new_nodes: list[SourceNode] = []
    new_links: list[SourceLink] = []
    origin_edge: dict[str, str] = {}
    destination_edge: dict[str, str] = {}
    for role, ends in (("orig", origins), ("dest", destinations)):
        for node in sorted(ends):
            name = _free_name(f"{role}_{node}", taken)
            anchor = where[node]
            touching = [link for link in links
                        if (link.from_node if role == "orig" else link.to_node) == node]
            others = [where[link.to_node if role == "orig" else link.from_node]
                      for link in touching]
            dx, dy = _direction(anchor, others)
            new_nodes.append(SourceNode(id=name, x=anchor.x + dx * VIRTUAL_LENGTH_M,
                                        y=anchor.y + dy * VIRTUAL_LENGTH_M))
            lanes = max((link.lanes for link in touching), default=1)
            speed = max((link.speed for link in touching), default=13.89)
            tail, head = (name, node) if role == "orig" else (node, name)
            new_links.append(SourceLink(id=name, from_node=tail, to_node=head,
                                        length=VIRTUAL_LENGTH_M, lanes=lanes, speed=speed,
                                        connector=True))
            (origin_edge if role == "orig" else destination_edge)[node] = name
    return VirtualEdges(nodes=tuple(new_nodes), links=tuple(new_links), origin_edge=origin_edge,
                        destination_edge=destination_edge)


def _free_name(name: str, taken: set[str]) -> str:
    """``name``, or with ``_`` appended until it is neither a node nor an edge id; reserves it."""
    while name in taken:
        name += "_"
    taken.add(name)
    return name


def _direction(anchor: SourceNode, others: list[SourceNode]) -> tuple[float, float]:
    """Unit vector from ``anchor`` to its new virtual node: the one (of 36) farthest in angle
    from the directions towards ``others`` (the far ends of the real links there), so that no
    movement between the virtual edge and a real link turns back sharply."""
    towards = [math.atan2(o.y - anchor.y, o.x - anchor.x) for o in others
               if (o.x, o.y) != (anchor.x, anchor.y)]
    best, best_gap = 0.0, -1.0
    for step in range(36):
        angle = math.radians(10 * step)
        gap = min((abs(math.remainder(angle - t, 2 * math.pi)) for t in towards), default=math.pi)
        if gap > best_gap + 1e-9:
            best, best_gap = angle, gap
    return math.cos(best), math.sin(best)
