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
    signals, cycles = signal_timings(net)
    return RoadNetwork(net_file=Path(net_file), edges=edges, signals=signals,
                       signal_cycles=cycles)


def signal_timings(net) -> tuple[dict[tuple[str, str], SignalTiming], dict[str, float]]:
    """The signals of a sumolib net read with programs, in one pass:

    - per movement through a signal with one ``static`` program, its timing: the movement's
      lane connections' link indices averaged per phase (movements through actuated or other
      traffic-dependent programs, or through a signal with several programs, are left out:
      their phases are not known in advance);
    - per edge ending at any signal, the longest cycle (s) of the signals it enters (the
      program first by id), for the calibration's probe windows."""
    timings: dict[tuple[str, str], SignalTiming] = {}
    cycles: dict[str, float] = {}
    for tls in net.getTrafficLights():
        programs = tls.getPrograms()
        if not programs:
            continue
        first = programs[sorted(programs)[0]]
        cycle = float(sum(phase.duration for phase in first.getPhases()))
        indices: dict[tuple[str, str], list[int]] = defaultdict(list)
        for in_lane, out_lane, link in tls.getConnections():
            edge = in_lane.getEdge().getID()
            cycles[edge] = max(cycles.get(edge, 0.0), cycle)
            indices[(edge, out_lane.getEdge().getID())].append(int(link))
        if len(programs) != 1 or first.getType() != "static":
            continue
        phases = first.getPhases()
        for movement, links in sorted(indices.items()):
            timings[movement] = SignalTiming(
                offset=float(first.getOffset()),
                durations=tuple(float(p.duration) for p in phases),
                green=tuple(sum(p.state[i] in PASSING_STATES for i in links) / len(links)
                            for p in phases))
    return timings, cycles
