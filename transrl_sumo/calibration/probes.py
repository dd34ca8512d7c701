"""What the calibration simulates: movement probes, their grouping into runs, light routes.

A **movement** is a pair (i, j) of consecutive links on one of the scenario's paths (the CTM
models the used links and the turns between them, nothing else). Its **probe** keeps a queue
of vehicles waiting to be inserted at the start of link i (one more than i has lanes), all on
the route ``[i, j]``: i is fed as fast as SUMO can insert, the queue stands at i's stop line
whenever the movement passes less than that, and j ends the route, so nothing downstream of j
can hold the flow back (vehicles leave the network at the end of j). The discharge is counted
at the end of j over a window of whole signal cycles once the queue has formed. Each link i
with movements also gets a **reference** probe, the route ``[i]`` alone (vehicles leave at
i's end, before the junction): what i delivers when nothing downstream limits it. A movement
discharging clearly less than its link's reference is limited by the junction (saturated).

Probes whose **resources** are disjoint do not interact, so a greedy colouring of the
conflict graph puts many of them into one simulation: the number of runs is about the most
probes sharing one junction or link, not the number of movements. A probe's resources are the
links of its route and, where junctions act, the junctions at both ends of them: in micro a
vehicle arriving at the end of its route still looks ahead into the next lanes, and an
insertion at the start of a link checks the vehicles approaching it, so probes that only meet
at a junction do interact (measured on two-route: a reference probe delivered 4160 veh/h with
one beside it, 3270 alone). In SUMO's meso without ``meso_junction_control`` streams cross a
junction as if each had priority, and only shared links count.

A **merge probe** measures what a merging stream costs the merge: at an outgoing link j
entered by two or more of the paths' movements, the **major** movement (from the incoming
link of the largest CTM capacity) is saturated as above while one **minor** movement is fed
at a fixed rate (shares :data:`MERGE_RATE_SHARES` of the minor link's CTM capacity; it queues
if the merge passes less); both are counted at the end of j. One probe per minor movement and
rate; the other minor links carry nothing meanwhile. (Saturating both at once is no probe:
on the corridor's zipper merge SUMO then jammed the merge, 0-350 veh/h.)

**Light routes** measure free-flow travel times: one route ``[p, e, s]`` per used link ``e``,
with ``p`` and ``s`` its predecessor and successor used most often on the scenario's paths
(``[e, s]`` for an origin link, ``[p, e]`` for a link no path continues from); the time from
entering ``e`` to entering ``s`` (or to arriving at the end of ``e``) includes the junction
at its end (yielding, red time): what a vehicle spends on the link at low demand.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from transrl_sumo.ctm.network import link_fundamental_diagram
from transrl_sumo.scenario.model import (
    ODPair,
    RoadNetwork,
    Scenario,
    SimulationSettings,
    Timing,
)


class _Probe:
    """What every probe derives from its ``route``, ``nodes``, ``start`` and ``window``."""

    @property
    def end(self) -> int:
        """s, end of the counting window."""
        return self.start + self.window

    @property
    def resources(self) -> tuple[str, ...]:
        """What a probe running at the same time must not use."""
        return (*(f"edge:{e}" for e in self.route), *(f"node:{n}" for n in self.nodes))


@dataclass(frozen=True)
class MovementProbe(_Probe):
    """One saturating probe of the movement ``from_link -> to_link`` (``to_link`` None:
    the reference probe of ``from_link``).

    Attributes:
        from_link, to_link: edge ids (i, j); j None for a reference probe.
        nodes: the junctions at the ends of its links, where junctions act (else none).
        lanes: lanes of i (the probe keeps ``lanes + 1`` vehicles waiting to be inserted).
        start: s, beginning of the counting window (after the queue has formed and the first
            discharged vehicles have crossed j).
        window: s, length of the counting window (whole signal cycles at a signal).
    """

    from_link: str
    to_link: str | None
    nodes: tuple[str, ...]
    lanes: int
    start: int
    window: int

    @property
    def route(self) -> tuple[str, ...]:
        """The probe's route: ``(i, j)``, or ``(i,)`` for a reference probe."""
        return (self.from_link,) if self.to_link is None else (self.from_link, self.to_link)

    @property
    def key(self) -> tuple[str, ...]:
        """Identifies the probe among a plan's probes (its route)."""
        return self.route

    @property
    def streams(self) -> tuple[Stream, ...]:
        """What SUMO is fed: the route, saturated from ``lanes + 1`` waiting vehicles."""
        return (Stream(self.route, self.lanes, None),)


@dataclass(frozen=True)
class Stream:
    """One route a probe feeds: saturated (``rate`` None: ``lanes + 1`` vehicles kept
    waiting to be inserted) or at ``rate`` veh/h (vehicles due at even times; they wait to
    be inserted when the link cannot take them)."""

    route: tuple[str, ...]
    lanes: int
    rate: float | None


#: Rates of a merge probe's minor stream, shares of the minor link's CTM capacity.
MERGE_RATE_SHARES = (0.25, 0.5)


@dataclass(frozen=True)
class MergeProbe(_Probe):
    """The merge of ``minor -> to_link`` into the saturated ``major -> to_link``, the minor
    fed at ``rate`` veh/h (module docstring).

    Attributes:
        major, minor, to_link: edge ids.
        nodes: the junctions at the ends of the three links, where junctions act.
        lanes: lanes of ``major``.
        rate: veh/h fed onto ``minor``.
        start, window: the counting window, s (as :class:`MovementProbe`).
    """

    major: str
    minor: str
    to_link: str
    nodes: tuple[str, ...]
    lanes: int
    rate: float
    start: int
    window: int

    @property
    def route(self) -> tuple[str, ...]:
        """The links it uses (major, minor, the merge's outgoing link)."""
        return (self.major, self.minor, self.to_link)

    @property
    def key(self) -> tuple[str, ...]:
        """Identifies the probe among a plan's probes (merge, links, rate)."""
        return ("merge", *self.route, f"{self.rate:g}")

    @property
    def streams(self) -> tuple[Stream, ...]:
        """The saturated major movement, then the minor one at its rate."""
        return (Stream((self.major, self.to_link), self.lanes, None),
                Stream((self.minor, self.to_link), 0, self.rate))


def merges(scenario: Scenario, movements: tuple[tuple[str, str], ...]
           ) -> tuple[tuple[str, tuple[str, ...], str], ...]:
    """(major, minors, to) for every link ``to`` that two or more movements enter, sorted by
    ``to``: the major from the incoming link of the largest CTM capacity (ties: by id)."""
    into: dict[str, list[str]] = {}
    for i, j in movements:
        into.setdefault(j, []).append(i)
    out = []
    for j in sorted(into):
        if len(into[j]) < 2:
            continue
        ranked = sorted(into[j], key=lambda i: (-link_fundamental_diagram(scenario, i).capacity, i))
        out.append((ranked[0], tuple(sorted(ranked[1:])), j))
    return tuple(out)


def make_merge_probes(scenario: Scenario, movements: tuple[tuple[str, str], ...],
                      cycles: dict[str, float], window: float, junctions_act: bool = True,
                      warmup: float = 60.0) -> tuple[MergeProbe, ...]:
    """One probe per minor movement of every merge (:func:`merges`) and rate of
    :data:`MERGE_RATE_SHARES`; window as :func:`make_probes` (from the slower of the two
    incoming links)."""
    network = scenario.network
    probes = []
    for major, minors, j in merges(scenario, movements):
        out = network.edges[j]
        for minor in minors:
            slowest = max(network.edges[major].free_flow_time, network.edges[minor].free_flow_time)
            cycle = max(cycles.get(major, 0.0), cycles.get(minor, 0.0)) or None
            start = warmup + 1.5 * (slowest + out.free_flow_time) + (cycle or 0.0)
            nodes = tuple(dict.fromkeys(
                (network.edges[major].from_node, network.edges[minor].from_node,
                 out.from_node, out.to_node))) if junctions_act else ()
            capacity = link_fundamental_diagram(scenario, minor).capacity * 3600.0
            for share in MERGE_RATE_SHARES:
                probes.append(MergeProbe(
                    major=major, minor=minor, to_link=j, nodes=nodes,
                    lanes=network.edges[major].lanes, rate=round(share * capacity, 1),
                    start=int(math.ceil(start)), window=probe_window(window, cycle)))
    return tuple(probes)


def path_movements(scenario: Scenario) -> tuple[tuple[str, str], ...]:
    """Every (i, j) of consecutive links on some path of the scenario, sorted."""
    return tuple(sorted({(a, b) for od in scenario.ods for p in od.paths
                         for a, b in zip(p, p[1:], strict=False)}))


def probe_window(window: float, cycle: float | None) -> int:
    """The counting window, s: ``window`` rounded up to whole signal cycles at a signal
    (a part of a cycle would count a part of a green), else ``ceil(window)``."""
    if cycle is None or cycle <= 0:
        return int(math.ceil(window))
    return int(math.ceil(window / cycle) * round(cycle))


def make_probes(network: RoadNetwork, movements: tuple[tuple[str, str], ...],
                cycles: dict[str, float], window: float, junctions_act: bool = True,
                warmup: float = 60.0) -> tuple[MovementProbe, ...]:
    """The probe of each movement, then the reference probe of each link with movements,
    sorted by link. ``cycles`` maps an edge id to the cycle (s) of the signal
    at its downstream end (signals that act in the simulation only). The window starts
    ``warmup`` s plus 1.5 x the free-flow time of i and j after time 0 (plus one cycle at a
    signal): vehicles have reached the stop line and queued, and the first discharged ones
    have crossed j. ``junctions_act``: see the module docstring."""
    probes = []
    for i, j in movements:
        edge, out = network.edges[i], network.edges[j]
        cycle = cycles.get(i)
        start = warmup + 1.5 * (edge.free_flow_time + out.free_flow_time) + (cycle or 0.0)
        probes.append(MovementProbe(
            from_link=i, to_link=j,
            nodes=(edge.from_node, edge.to_node, out.to_node) if junctions_act else (),
            lanes=edge.lanes, start=int(math.ceil(start)), window=probe_window(window, cycle)))
    for i in sorted({i for i, _ in movements}):
        edge = network.edges[i]
        probes.append(MovementProbe(
            from_link=i, to_link=None,
            nodes=(edge.from_node, edge.to_node) if junctions_act else (), lanes=edge.lanes,
            start=int(math.ceil(warmup + 1.5 * edge.free_flow_time)),
            window=probe_window(window, None)))
    return tuple(probes)


def colour(probes: tuple[MovementProbe | MergeProbe, ...]
           ) -> tuple[tuple[MovementProbe | MergeProbe, ...], ...]:
    """Greedy colouring: groups of probes with pairwise disjoint resources.

    Probes are taken by decreasing number of conflicts (ties: by movement), each into the
    first group it fits; deterministic. Groups are returned in creation order, each sorted
    by movement.
    """
    users: dict[str, list[int]] = {}
    for k, probe in enumerate(probes):
        for resource in probe.resources:
            users.setdefault(resource, []).append(k)
    conflicts = [len({m for r in p.resources for m in users[r]}) - 1 for p in probes]
    order = sorted(range(len(probes)), key=lambda k: (-conflicts[k], probes[k].key))
    groups: list[list[int]] = []
    taken: list[set[str]] = []
    for k in order:
        mine = set(probes[k].resources)
        for group, used in zip(groups, taken, strict=True):
            if not used & mine:
                group.append(k)
                used |= mine
                break
        else:
            groups.append([k])
            taken.append(mine)
    return tuple(tuple(sorted((probes[k] for k in group), key=lambda p: p.key))
                 for group in groups)


def light_routes(scenario: Scenario) -> tuple[tuple[tuple[str, ...], int], ...]:
    """(route, index of the measured link in it) for every used link (module docstring)."""
    before: Counter[tuple[str, str]] = Counter()
    for od in scenario.ods:
        for path in od.paths:
            before.update(zip(path, path[1:], strict=False))
    preds: dict[str, list[tuple[int, str]]] = {}
    succs: dict[str, list[tuple[int, str]]] = {}
    for (a, b), n in before.items():
        succs.setdefault(a, []).append((-n, b))
        preds.setdefault(b, []).append((-n, a))
    routes = []
    for link in scenario.used_links:
        p = min(preds[link])[1] if link in preds else None
        s = min(succs[link])[1] if link in succs else None
        route = tuple(e for e in (p, link, s) if e is not None)
        routes.append((route, 0 if p is None else 1))
    return tuple(routes)


def probe_scenario(network: RoadNetwork, simulation: SimulationSettings, directory: Path,
                   name: str, routes: tuple[tuple[str, ...], ...], duration: int) -> Scenario:
    """A scenario SUMO can run (:class:`~transrl_sumo.sumo.session.SumoSession`): the
    network and simulation settings of the calibrated scenario, one OD ``r{k}`` per route
    (its only path), one demand interval of ``duration`` s, no clearance, nothing observed,
    no incident."""
    ods = tuple(ODPair(id=f"r{k}", origin=route[0], destination=route[-1], demand=(0.0,),
                       paths=(route,), controlled=False, baseline=(1.0,))
                for k, route in enumerate(routes))
    return Scenario(name=f"{name} (calibration)", description="", directory=directory,
                    timing=Timing(interval=duration, intervals=1, clearance=0),
                    reward_scale=None, network=network, ods=ods, observed_links=(),
                    simulation=simulation)


def signal_cycles(network: RoadNetwork, simulation: SimulationSettings) -> dict[str, float]:
    """Edge id -> cycle (s) of the signal at its downstream end
    (:attr:`~transrl_sumo.scenario.model.RoadNetwork.signal_cycles`), for the signals that act
    in SUMO: all in micro, none in meso unless ``meso_junction_control`` (SUMO's meso
    ignores them otherwise)."""
    return dict(network.signal_cycles) if simulation.runs_signals else {}
