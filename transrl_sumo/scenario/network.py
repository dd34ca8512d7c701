"""Read a built ``.net.xml`` into the immutable :class:`RoadNetwork` (through sumolib)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

from transrl_sumo.scenario.model import PASSING_STATES, Edge, RoadNetwork, SignalTiming


def read_network(net_file: Path) -> RoadNetwork:
    """Parse edges, lanes, speeds, edge-to-edge connections (internal edges skipped) and the
    timing of the movements through fixed-time signals."""
    import sumolib  # deferred: importing transrl_sumo must not require SUMO

    net = sumolib.net.readNet(str(net_file), withPrograms=True)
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
    return RoadNetwork(net_file=Path(net_file), edges=edges, signals=signal_timings(net))


def signal_timings(net) -> dict[tuple[str, str], SignalTiming]:
    """Per movement through a signal with one ``static`` program (a sumolib net read with
    programs), its timing: the movement's lane connections' link indices averaged per phase.
    Movements through actuated or other traffic-dependent programs, or through a signal with
    several programs, are left out (their phases are not known in advance)."""
    timings: dict[tuple[str, str], SignalTiming] = {}
    for tls in net.getTrafficLights():
        programs = list(tls.getPrograms().values())
        if len(programs) != 1 or programs[0].getType() != "static":
            continue
        program = programs[0]
        phases = program.getPhases()
        indices: dict[tuple[str, str], list[int]] = defaultdict(list)
        for in_lane, out_lane, link in tls.getConnections():
            indices[(in_lane.getEdge().getID(), out_lane.getEdge().getID())].append(int(link))
        for movement, links in sorted(indices.items()):
            timings[movement] = SignalTiming(
                offset=float(program.getOffset()),
                durations=tuple(float(p.duration) for p in phases),
                green=tuple(sum(p.state[i] in PASSING_STATES for i in links) / len(links)
                            for p in phases))
    return timings
