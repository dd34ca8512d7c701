"""Frozen data model of a scenario: network, timing, OD pairs, paths, observation, incidents.

Units: seconds (s), metres (m), metres per second (m/s), vehicles per hour (veh/h),
vehicles per kilometre (veh/km). Everything here is immutable and independent of SUMO's
runtime: a :class:`Scenario` can be shared by the SUMO environment, the CTM and the DTA solvers.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from transrl_sumo.errors import UsageError


@dataclass(frozen=True)
class Edge:
    """A directed link of the built SUMO network.

    Attributes:
        id: SUMO edge id.
        from_node, to_node: junction ids.
        length: m.
        speed: speed limit, m/s (the fastest lane's).
        lanes: number of lanes.
        successors: ids of edges reachable through a connection at the downstream junction.
    """

    id: str
    from_node: str
    to_node: str
    length: float
    speed: float
    lanes: int
    successors: tuple[str, ...]

    @property
    def free_flow_time(self) -> float:
        """Free-flow traversal time, s."""
        return self.length / self.speed


#: Signal states a vehicle may pass on (SUMO: green with and without priority, off blinking,
#: right turn on red after a stop); red, yellow and red-yellow stop it.
PASSING_STATES = frozenset("GgOos")


@dataclass(frozen=True)
class SignalTiming:
    """When one movement (an edge-to-edge turn through a fixed-time signal) may pass.

    SUMO's rule (measured against ``libsumo.trafficlight.getRedYellowGreenState``): during the
    simulation second [t, t + 1) the program is at position ``(t - offset) mod cycle``;
    phase k spans ``[sum(durations[:k]), sum(durations[:k + 1]))`` of the cycle.

    Attributes:
        offset: s, the program's ``offset``.
        durations: s, each phase's duration (sum: the cycle).
        green: per phase, the share of the movement's lane connections whose state lets
            vehicles pass (:data:`PASSING_STATES`), 0..1.
    """

    offset: float
    durations: tuple[float, ...]
    green: tuple[float, ...]

    @property
    def cycle(self) -> float:
        """s."""
        return sum(self.durations)

    @property
    def green_share(self) -> float:
        """Share of the cycle the movement may pass (its lanes averaged)."""
        return sum(d * g for d, g in zip(self.durations, self.green, strict=True)) / self.cycle

    def green_between(self, start: float, end: float) -> float:
        """Share of ``[start, end)`` s (simulation time) the movement may pass."""
        return float(self.green_shares(np.array([start]), np.array([end]))[0])

    def green_shares(self, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """:meth:`green_between` of every window ``[starts[k], ends[k])`` at once: the
        difference of the cumulative green time (piecewise linear within the cycle, a whole
        cycle's green per cycle passed) over the window's length."""
        edges = np.concatenate([[0.0], np.cumsum(self.durations)])
        cumulative = np.concatenate([[0.0], np.cumsum(np.multiply(self.durations,
                                                                   self.green))])

        def green_until(t: np.ndarray) -> np.ndarray:  # green seconds in [offset, t)
            since = t - self.offset
            cycles = np.floor(since / self.cycle)
            return cycles * cumulative[-1] + np.interp(since - cycles * self.cycle, edges,
                                                       cumulative)

        return (green_until(ends) - green_until(starts)) / (ends - starts)


@dataclass(frozen=True)
class RoadNetwork:
    """The directed edge graph of a built ``.net.xml`` (internal edges excluded).

    Attributes:
        signals: per (from edge, to edge) movement through a fixed-time traffic light, its
            timing (empty when the net has none; actuated programs are not timed here: their
            phases depend on the traffic).
        signal_cycles: per edge ending at a traffic light (any program), the longest cycle of
            the signals it enters, s.
    """

    net_file: Path
    edges: Mapping[str, Edge]
    signals: Mapping[tuple[str, str], SignalTiming] = field(default_factory=dict)
    signal_cycles: Mapping[str, float] = field(default_factory=dict)

    def path_length(self, path: tuple[str, ...]) -> float:
        """Total length of a path, m."""
        return sum(self.edges[e].length for e in path)

    def path_free_flow_time(self, path: tuple[str, ...]) -> float:
        """Free-flow travel time of a path, s."""
        return sum(self.edges[e].free_flow_time for e in path)


@dataclass(frozen=True)
class ODPair:
    """An origin-destination pair with its mean demand profile and path set.

    Attributes:
        id: name used in tables and policy specifications.
        origin: edge where vehicles depart.
        destination: edge where vehicles arrive.
        demand: mean demand per demand interval, veh/h.
        paths: path set; each path is a tuple of edge ids from origin to destination.
        controlled: whether path ratios of this OD are chosen by the policy.
        baseline: fixed path ratios used when the OD is not controlled (sum 1).
        baseline_explicit: whether ``baseline`` was given in scenario.toml (it then wins
            over a stored user-equilibrium baseline, and the UE solve holds the OD at it).
        baseline_by_interval: per demand interval, the path ratios of the stored UE
            baseline (``ue_baseline.json``, :mod:`transrl_sumo.scenario.ue_baseline`); None:
            ``baseline`` in every interval. Read them through :meth:`baseline_at`.
    """

    id: str
    origin: str
    destination: str
    demand: tuple[float, ...]
    paths: tuple[tuple[str, ...], ...]
    controlled: bool
    baseline: tuple[float, ...]
    baseline_explicit: bool = False
    baseline_by_interval: tuple[tuple[float, ...], ...] | None = None

    @property
    def n_paths(self) -> int:
        return len(self.paths)

    def baseline_at(self, interval: int) -> tuple[float, ...]:
        """Path ratios of this OD when it is not controlled, for demand interval
        ``interval`` (0-based): the stored UE baseline's if there is one, else ``baseline``."""
        if self.baseline_by_interval is None:
            return self.baseline
        return self.baseline_by_interval[interval]

    @property
    def decision_index(self) -> int:
        """Position in every path of the OD's decision edge: the last edge of the longest
        common prefix of its paths, where the paths split (0: they split at the origin; for
        one path, its last edge)."""
        shortest = min(len(p) for p in self.paths)
        index = 0
        while index + 1 < shortest and len({p[index + 1] for p in self.paths}) == 1:
            index += 1
        return index

    @property
    def decision_edge(self) -> str:
        """The edge where the OD's paths split (see :attr:`decision_index`)."""
        return self.paths[0][self.decision_index]


@dataclass(frozen=True)
class LinkModelParams:
    """Optional per-link parameters for the physics model (CTM); None = use defaults.

    Attributes:
        capacity: veh/h/lane (the most the link carries in free flow).
        jam_density: veh/km/lane.
        free_flow_speed: m/s.
        discharge_capacity: veh/h/lane entering the link while a queue stands upstream of it
            (a capacity drop; None = no drop).
    """

    capacity: float | None = None
    jam_density: float | None = None
    free_flow_speed: float | None = None
    discharge_capacity: float | None = None


@dataclass(frozen=True)
class Incident:
    """A temporary lane closure and speed drop, applied in SUMO only.

    Attributes:
        id: name (used by ``--incident``).
        link: edge id.
        start, end: s, simulation time window [start, end).
        lanes_closed: number of lanes closed, counted from the rightmost lane (index 0).
        speed: speed limit on the link during the incident, m/s.
    """

    id: str
    link: str
    start: float
    end: float
    lanes_closed: int
    speed: float


@dataclass(frozen=True)
class Timing:
    """Episode timing.

    Attributes:
        interval: control (and demand) interval length, s.
        intervals: number of demand intervals.
        clearance: longest simulated time after the last demand interval, s.
    """

    interval: int
    intervals: int
    clearance: int

    @property
    def horizon(self) -> int:
        """End of the demand period, s."""
        return self.interval * self.intervals

    @property
    def cutoff(self) -> int:
        """Hard end of an episode, s: vehicles still travelling are counted up to it."""
        return self.horizon + self.clearance


#: Truth-simulator modes: SUMO's microscopic model (car following) or its mesoscopic one
#: (queues per edge segment, much faster on large networks).
SIMULATION_MODES = ("micro", "meso")


@dataclass(frozen=True)
class VehicleType:
    """The car SUMO inserts for every vehicle (``[vehicle]`` of scenario.toml); the defaults
    are SUMO 1.28's ``DEFAULT_VEHTYPE`` (a Krauss passenger car), which a scenario without the
    table uses as it is.

    Attributes:
        length, min_gap: m (SUMO's ``length``, ``minGap``): the jam spacing is their sum.
        accel, decel: m/s^2; sigma: Krauss driver imperfection in [0, 1]; tau: s, the
            drivers' desired time headway; max_speed: m/s.
    """

    length: float = 5.0
    min_gap: float = 2.5
    accel: float = 2.6
    decel: float = 4.5
    sigma: float = 0.5
    tau: float = 1.0
    max_speed: float = 55.56

    @property
    def is_default(self) -> bool:
        return self == VehicleType()

    @property
    def jam_density(self) -> float:
        """veh/km/lane: one vehicle per length + min_gap."""
        return 1000.0 / (self.length + self.min_gap)


#: scenario.toml ``[vehicle]`` key (= the VehicleType field) -> (SUMO's vType attribute,
#: lowest, highest, unit).
VEHICLE_KEYS: dict[str, tuple[str, float, float, str]] = {
    "length": ("length", 0.5, 50.0, " m"),
    "min_gap": ("minGap", 0.0, 20.0, " m"),
    "accel": ("accel", 0.1, 20.0, " m/s^2"),
    "decel": ("decel", 0.1, 20.0, " m/s^2"),
    "sigma": ("sigma", 0.0, 1.0, ""),
    "tau": ("tau", 0.05, 10.0, " s"),
    "max_speed": ("maxSpeed", 1.0, 150.0, " m/s"),
}


@dataclass(frozen=True)
class SimulationSettings:
    """How SUMO, the true system, simulates this scenario (``[simulation]`` of scenario.toml).

    Attributes:
        mode: ``"micro"`` (default) or ``"meso"`` (SUMO's ``--mesosim``).
        meso_edge_length: m, the longest segment an edge is cut into in meso
            (``--meso-edgelength``; SUMO's default 98).
        meso_junction_control: whether junctions in meso apply priorities and traffic lights
            (``--meso-junction-control``); SUMO's default, false, lets every stream pass a
            junction as if it had priority (traffic lights included).
        meso_lane_queue: one queue per lane in meso (``--meso-lane-queue``) instead of one
            per edge segment. Needed for an incident's lane closure to take capacity away
            (with edge queues SUMO ignores a closed lane, eclipse-sumo/sumo#2622), but it
            changes lane drops: on ``corridor`` everyone on the freeway gives 191.8 veh·h
            with lane queues, 420.0 with edge queues, 370.6 in micro. Default false (SUMO's).
        meso_tau_ff, meso_tau_fj, meso_tau_jf, meso_tau_jj: s, the meso model's headways
            between a vehicle and its leader, free (f) or jammed (j) segments, e.g. ``jf`` out
            of a jam into a free segment (``--meso-tauff`` ...; SUMO's defaults 1.13, 1.13,
            1.73, 1.4). One lane carries at most 3600 / tau_ff veh/h in free flow (3186 by
            default, far above the ~1800-2100 of SUMO's car-following model): the knob that
            calibrates meso's capacities against micro's.
    """

    mode: str = "micro"
    meso_edge_length: float = 98.0
    meso_junction_control: bool = False
    meso_lane_queue: bool = False
    meso_tau_ff: float = 1.13
    meso_tau_fj: float = 1.13
    meso_tau_jf: float = 1.73
    meso_tau_jj: float = 1.4

    @property
    def meso(self) -> bool:
        return self.mode == "meso"

    @property
    def runs_signals(self) -> bool:
        """Whether SUMO applies right of way and signals at junctions: always in micro, in meso
        only with junction control."""
        return not self.meso or self.meso_junction_control


#: Guidance modes: path ratios applied at departure (``vehicle.add`` with the route) or en
#: route at each controlled OD's decision edge (``vehicle.setRoute``).
GUIDANCE_MODES = ("departure", "en-route")
#: Shortest decision edge in en-route guidance, s at its speed limit: every vehicle is on it
#: at the end of at least one 1-s step, even at SUMO's largest default speed factor (2).
MIN_DECISION_EDGE_S = 2.0


@dataclass(frozen=True)
class GuidanceSettings:
    """Where a controlled OD's path ratios take effect (``[guidance]`` of scenario.toml).

    Attributes:
        mode: ``"departure"`` (default): a vehicle gets its path when it is inserted, by the
            ratios of its scheduled departure interval. ``"en-route"``: a controlled OD whose
            paths split after the origin (:attr:`ODPair.decision_edge`) departs on its first
            path and is rerouted with ``setRoute`` on reaching the decision edge, by the ratios
            of the interval in which it reaches it (variable message signs); ODs whose paths
            split at the origin, and uncontrolled ODs, keep departure assignment.
    """

    mode: str = "departure"

    @property
    def en_route(self) -> bool:
        return self.mode == "en-route"


def en_route_ods(ods: tuple[ODPair, ...], settings: GuidanceSettings) -> tuple[int, ...]:
    """Indices of the ODs guided at their decision edge: with en-route guidance, every
    controlled OD with two or more paths that split after the origin."""
    if not settings.en_route:
        return ()
    return tuple(i for i, od in enumerate(ods)
                 if od.controlled and od.n_paths > 1 and od.decision_index > 0)


def decision_edge_problem(network: RoadNetwork, ods: tuple[ODPair, ...],
                          settings: GuidanceSettings) -> str | None:
    """None if every en-route OD's decision edge takes at least :data:`MIN_DECISION_EDGE_S`
    at its speed limit (so no vehicle passes it between two 1-s steps), else the problem."""
    for i in en_route_ods(ods, settings):
        edge = network.edges[ods[i].decision_edge]
        if edge.free_flow_time < MIN_DECISION_EDGE_S:
            return (f"od {ods[i].id!r}: decision edge {edge.id!r} (where its paths split) is "
                    f"{edge.length:g} m long, shorter than {MIN_DECISION_EDGE_S:g} s at its "
                    f"speed limit ({MIN_DECISION_EDGE_S * edge.speed:g} m): en-route guidance "
                    "could miss vehicles there (use guidance mode \"departure\")")
    return None


@dataclass(frozen=True)
class Scenario:
    """Everything the truth simulation and the physics model need to know about a case study.

    ``reward_scale`` is ``[reward] scale`` of scenario.toml (veh), None when it is not given
    (then :func:`transrl_sumo.sumo.reward.reward_scale` applies its rule).
    """

    name: str
    description: str
    directory: Path
    timing: Timing
    reward_scale: float | None
    network: RoadNetwork
    ods: tuple[ODPair, ...]
    observed_links: tuple[str, ...]
    link_params: Mapping[str, LinkModelParams] = field(default_factory=dict)
    #: Turn capacities for the physics model (CTM), veh/h: (from edge, to edge) -> the most
    #: that movement passes, all its lanes together (``[[movements]]``); a movement not listed
    #: has none. They enter the scenario's fingerprint when there are any.
    movement_params: Mapping[tuple[str, str], float] = field(default_factory=dict)
    #: Merge weights for the CTM: (from edge, to edge) -> the supply of ``to`` one vehicle of
    #: the movement uses (``weight`` in ``[[movements]]``; 1 where not listed), e.g. an
    #: on-ramp merging in a zipper. They enter the scenario's fingerprint when there are any.
    movement_weights: Mapping[tuple[str, str], float] = field(default_factory=dict)
    incidents: tuple[Incident, ...] = ()
    simulation: SimulationSettings = SimulationSettings()
    #: The vehicle type of every vehicle in SUMO and of the CTM's default jam density.
    vehicle: VehicleType = VehicleType()
    guidance: GuidanceSettings = GuidanceSettings()
    #: The stored UE baseline this scenario's ODs follow (beside scenario.toml or in the
    #: cache), None if there is none; it enters the scenario's fingerprint.
    ue_baseline_file: Path | None = None
    #: The calibration.toml merged into link_params, movement_params and movement_weights
    #: (beside scenario.toml or in the cache, :mod:`transrl_sumo.scenario.calibration_file`),
    #: None if there is none; it enters the scenario's fingerprint.
    calibration_file: Path | None = None

    def with_mode(self, mode: str | None) -> Scenario:
        """This scenario simulated in ``mode`` (``"micro"`` or ``"meso"``); None keeps its own.

        Raises:
            ValueError: on another mode.
        """
        if mode is None or mode == self.simulation.mode:
            return self
        if mode not in SIMULATION_MODES:
            raise ValueError(f"unknown simulation mode {mode!r} (one of "
                             f"{', '.join(SIMULATION_MODES)})")
        return replace(self, simulation=replace(self.simulation, mode=mode))

    def with_guidance(self, mode: str | None) -> Scenario:
        """This scenario guided in ``mode`` (``"departure"`` or ``"en-route"``); None keeps
        its own.

        Raises:
            ValueError: on another mode.
            UsageError: (one line) when en-route guidance cannot watch a decision edge
                (:func:`decision_edge_problem`).
        """
        if mode is None or mode == self.guidance.mode:
            return self
        if mode not in GUIDANCE_MODES:
            raise ValueError(f"unknown guidance mode {mode!r} (one of "
                             f"{', '.join(GUIDANCE_MODES)})")
        settings = GuidanceSettings(mode=mode)
        problem = decision_edge_problem(self.network, self.ods, settings)
        if problem is not None:
            raise UsageError(f"--guidance {mode}: scenario {self.name!r}: {problem}")
        return replace(self, guidance=settings)

    @property
    def en_route_ods(self) -> tuple[int, ...]:
        """Indices of the ODs guided at their decision edge (:func:`en_route_ods`)."""
        return en_route_ods(self.ods, self.guidance)

    @property
    def used_links(self) -> tuple[str, ...]:
        """Edges on at least one path, sorted: the links of the loading models."""
        return tuple(sorted({e for od in self.ods for p in od.paths for e in p}))

    @property
    def origin_links(self) -> tuple[str, ...]:
        """Origin edges, sorted: one origin queue each in the loading models."""
        return tuple(sorted({od.origin for od in self.ods}))

    @property
    def controlled_ods(self) -> tuple[ODPair, ...]:
        return tuple(od for od in self.ods if od.controlled)

    def od(self, od_id: str) -> ODPair:
        for od in self.ods:
            if od.id == od_id:
                return od
        raise KeyError(od_id)

    def incident(self, incident_id: str) -> Incident:
        for incident in self.incidents:
            if incident.id == incident_id:
                return incident
        raise KeyError(incident_id)
