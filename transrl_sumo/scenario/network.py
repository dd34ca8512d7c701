"""Read a built ``.net.xml`` into the immutable :class:`RoadNetwork` (through sumolib)."""

from __future__ import annotations

from pathlib import Path

from transrl_sumo.scenario.model import Edge, RoadNetwork


def read_network(net_file: Path) -> RoadNetwork:
    """Parse edges, lanes, speeds and edge-to-edge connections (internal edges skipped)."""
    import sumolib  # deferred: importing transrl_sumo must not require SUMO

    net = sumolib.net.readNet(str(net_file))
    edges: dict[str, Edge] = {}
    for edge in net.getEdges():
        successors = tuple(sorted(e.getID() for e in edge.getOutgoing()))
        edges[edge.getID()] = Edge(
            id=edge.getID(),
            from_node=edge.getFromNode().getID(),
            to_node=edge.getToNode().getID(),
            length=float(edge.getLength()),
            speed=float(max(lane.getSpeed() for lane in edge.getLanes())),
            lanes=int(edge.getLaneNumber()),
            successors=successors,
        )
    return RoadNetwork(net_file=Path(net_file), edges=edges)
