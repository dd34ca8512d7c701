"""The network part of an import: coordinates and virtual origin/destination edges.

It is written and built with netconvert before the paths are searched, so that paths use only
movements the built SUMO network has (see :mod:`.paths`). Units: m, m/s.
"""

from __future__ import annotations

from dataclasses import dataclass

from transrl_sumo.importers.layout import place_nodes
from transrl_sumo.importers.model import SourceLink, SourceNetwork, SourceNode
from transrl_sumo.importers.zones import virtual_edges


@dataclass(frozen=True)
class NetworkPlan:
    """The nodes and edges to write.

    Attributes:
        nodes: every node with coordinates (m), virtual nodes included.
        links: the source's links, then the virtual edges.
        origin_edge, destination_edge: OD end node -> its virtual edge id.
        zones: ids of zone nodes (never passed through).
        laid_out: whether coordinates come from a graph layout (the source had none).
    """

    nodes: tuple[SourceNode, ...]
    links: tuple[SourceLink, ...]
    origin_edge: dict[str, str]
    destination_edge: dict[str, str]
    zones: frozenset[str]
    laid_out: bool

    @property
    def connectors(self) -> frozenset[str]:
        """Ids of centroid connectors and virtual edges (never observed)."""
        return frozenset(link.id for link in self.links if link.connector)


def plan_network(source: SourceNetwork) -> NetworkPlan:
    """Coordinates (from the source, else a layout) and a virtual edge per OD end node."""
    nodes, laid_out = place_nodes(source.nodes, source.links)
    demand = [d for d in source.demand if sum(d.rates) > 0]
    virtual = virtual_edges(nodes, source.links, {d.origin for d in demand},
                            {d.destination for d in demand})
    return NetworkPlan(nodes=nodes + virtual.nodes, links=source.links + virtual.links,
                       origin_edge=virtual.origin_edge,
                       destination_edge=virtual.destination_edge,
                       zones=frozenset(n.id for n in source.nodes if n.zone),
                       laid_out=laid_out)
