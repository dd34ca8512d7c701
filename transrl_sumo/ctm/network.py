"""Discretise a scenario into cells, nodes and paths for the path-based CTM.

Every link used by some path becomes a chain of ``n = floor(length / (u dt))`` cells of equal
length ``L = length / n >= u dt``, ``u = max(v, w)`` (the CFL condition: neither the forward nor
the backward wave crosses more than one cell per step; u = v unless the backward wave is the
faster, w > v, e.g. a slow urban link with a high capacity). With L > v dt the sending and
receiving functions use the exact ratios ``v dt / L`` and ``w dt / L``:

    S = min(v dt / L * n, Q dt),   R = min(Q dt, w dt / L * (kj L - n)).

Short links (rule): a link shorter than ``u dt`` (``floor`` gives 0 cells) becomes ONE cell of
length ``L = u dt``, as if it were exactly one step of the faster wave long; with u = v:
S = min(n, Q dt) (everything in it may leave in the next step), R = min(Q dt, (w / v)
(kj v dt - n)), capacity Q unchanged. It is an ordinary cell of the kernel, so conservation
and FIFO hold as everywhere. The approximation: its free-flow time is rounded UP from
``length / v`` to ``dt`` (error ``dt - length / v`` in (0, dt) s per traversal, e.g. +0.95 s
on Anaheim's ``171_170`` at dt = 5 s), its storage is ``kj v dt`` instead of ``kj length`` (a
queue spills back over it a little later), and ``CTMNetwork.link_free_flow_time`` is ``dt``
for it (what the model does; ``dt w / v`` if w > v, where only ``v / w`` of it may leave per
step).
Such links are listed in ``CTMNetwork.short_links``. A link needing several cells is unchanged.

Capacity drop (optional, per link): the first cell of a link with a ``discharge_capacity``
admits at most that many vehicles per step while an incoming cell at its upstream node is
congested (above critical density) — SUMO's lane drops carry more in free flow than they
discharge from a standing queue.

Turn capacities (optional, per movement): ``scenario.movement_params[(i, j)]`` (veh/h) becomes
a constraint of the node model at the node between the last cell of link i and the first cell
of link j, ``C_ij dt / 3600`` veh per step for movement (i, j) alone (FIFO of link i kept, see
:mod:`transrl_sumo.ctm.node_model`); under a mismatch it is scaled by link i's capacity factor.
Merge weights (optional, per movement): ``scenario.movement_weights[(i, j)]`` = w, each vehicle
of the movement uses w of link j's supply at that node (unchanged under a mismatch).
A movement whose links are not both on some path is dropped (it carries nothing); origin queues
and sinks have none.

Origins are point queues (one per origin link, with unlimited storage) that feed the first
cell of their link through the upstream node, so an insertion backlog is counted as in SUMO.
Destinations are sinks attached to the downstream node of the destination link.

:func:`build_ctm` is a pipeline of small steps: check the inputs, fundamental diagrams (with the
optional mismatch), cells per link (CFL, short-link rule), the memory a loading will need, road
cells, origin queues, node topology (with the turn capacities), path routing (queues, slots
and turns) and incidents.

Path state is sparse (see :mod:`transrl_sumo.ctm.kernel`): one slot per (cell, path using it),
so memory and time grow with the total path length in cells, not with cells x paths.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from transrl_sumo.ctm.fundamental import (
    DAWDLE_SPEED_LOSS,
    LinkFD,
    mismatch_factors,
    newell_capacity,
    road_type,
)
from transrl_sumo.ctm.kernel import (
    CellArrays,
    CTMArrays,
    IncidentArrays,
    LinkArrays,
    MovementArrays,
    NodeArrays,
    PathArrays,
    SlotArrays,
)
from transrl_sumo.errors import ScenarioError
from transrl_sumo.scenario.model import (
    RoadNetwork,
    Scenario,
    SignalTiming,
    SimulationSettings,
    Timing,
)

SINK = -1

#: Largest memory, bytes, that the per-step arrays of one loading may need (8 GiB); a scenario
#: needing more is rejected with a :class:`ScenarioError` instead of failing to allocate.
MAX_LOADING_BYTES = 8 * 2**30

_BYTES_PER_VALUE = 8  # float64


@dataclass(frozen=True)
class CTMConfig:
    """Settings of the physics model.

    Attributes:
        dt: time step, s (cells are at least v*dt long).
        mismatch: (low, high) relative perturbation range of each link's free-flow speed and
            capacity (each scaled by 1 +- U[low, high]); None = the model as calibrated.
        mismatch_seed: seed of that perturbation.
        incidents: ids of scenario incidents to include (the model ignores them by default).
    """

    dt: float = 5.0
    mismatch: tuple[float, float] | None = None
    mismatch_seed: int = 0
    incidents: tuple[str, ...] = ()


@dataclass(frozen=True)
class CTMNetwork:
    """A discretised scenario: the kernel's arrays plus what the host side needs.

    Cells 0..C-1 are road cells; cells C..C+O-1 are the origin queues. "Links" in the
    cumulative-count bookkeeping are the road links 0..L-1 followed by the O origin queues.
    Indices are positions in these arrays.
    """

    scenario: Scenario
    config: CTMConfig
    link_ids: tuple[str, ...]  # (L,) road links, sorted
    link_fd: tuple[LinkFD, ...]  # (L,) fundamental diagrams as modelled (mismatch applied)
    # (L + O,) s as modelled: 0 for queues, dt for a short link (dt w / v if w > v)
    link_free_flow_time: np.ndarray
    path_od: np.ndarray  # (P,) index of the path's OD in scenario.ods
    path_index: np.ndarray  # (P,) index of the path within its OD
    path_links: tuple[np.ndarray, ...]  # per path: link indices including its queue first
    arrays: CTMArrays  # what :func:`~transrl_sumo.ctm.kernel.run_ctm` simulates
    short_links: tuple[str, ...] = ()  # links shorter than max(v, w) dt: one cell of that length

    @property
    def n_cells(self) -> int:
        """Road cells and origin queues."""
        return len(self.arrays.cells.send)

    @property
    def n_slots(self) -> int:
        """(cell, path) pairs holding state: the sum over paths of their cells and queue."""
        return len(self.arrays.slots.path)

    @property
    def n_paths(self) -> int:
        return len(self.path_od)

    @property
    def n_links(self) -> int:
        """Road links (queues excluded)."""
        return len(self.link_ids)

    @property
    def n_columns(self) -> int:
        """Columns of the cumulative counts: road links, then origin queues."""
        return len(self.arrays.links.first_cell)


def link_fundamental_diagram(scenario: Scenario, link: str) -> LinkFD:
    """The calibrated (unperturbed) fundamental diagram of a link: scenario values, else the
    road type's (capacity capped on slow streets, :func:`~transrl_sumo.ctm.fundamental.
    newell_capacity`), with the jam density of the scenario's car (``[vehicle]``: one vehicle
    per length + min_gap) where it is not SUMO's default."""
    edge = scenario.network.edges[link]
    params = scenario.link_params.get(link)
    defaults = road_type(edge.speed)

    def pick(value: float | None, default: float) -> float:
        return default if value is None else value

    default_speed = edge.speed - DAWDLE_SPEED_LOSS
    car = scenario.vehicle  # SUMO's default car: the road types' own values, bit for bit
    v = pick(params.free_flow_speed if params else None, default_speed)
    jam = pick(params.jam_density if params else None,
               defaults.jam_density if car.is_default else car.jam_density)
    capacity = pick(params.capacity if params else None,
                    min(defaults.capacity, newell_capacity(default_speed, jam, car.tau)))
    drop = params.discharge_capacity if params else None
    return LinkFD(v=v, capacity=capacity * edge.lanes / 3600.0,
                  jam_density=jam * edge.lanes / 1000.0,
                  discharge=None if drop is None else min(drop, capacity) * edge.lanes / 3600.0)


def cutoff_steps(timing: Timing, dt: float) -> int:
    """Steps of dt seconds up to the episode's cut-off (the loading's hard limit)."""
    return int(np.ceil(timing.cutoff / dt))


def demand_steps(timing: Timing, dt: float) -> int:
    """Steps of dt seconds up to the end of the demand period (rows of the departures)."""
    return int(np.ceil(timing.horizon / dt))


def loading_bytes(timing: Timing, dt: float, n_columns: int, n_paths: int, n_cells: int,
                  record_cells: bool) -> int:
    """Bytes of the per-step arrays of one loading: the cumulative counts entered and exited,
    (n_steps + 1, n_columns) each, arrivals (n_steps + 1, n_paths), departures
    (demand steps, n_paths) and, if ``record_cells``, occupancy (n_steps + 1, n_cells)."""
    rows = cutoff_steps(timing, dt) + 1
    values = rows * (2 * n_columns + n_paths + (n_cells if record_cells else 0))
    values += demand_steps(timing, dt) * n_paths
    return _BYTES_PER_VALUE * values


def check_loading_memory(scenario: Scenario, dt: float, n_columns: int, n_paths: int,
                         n_cells: int, record_cells: bool = False) -> None:
    """Reject a loading of ``scenario`` at time step ``dt`` (s) whose per-step arrays
    (:func:`loading_bytes`) would exceed :data:`MAX_LOADING_BYTES`.

    Raises:
        ScenarioError: naming the memory, the steps and the array widths.
    """
    timing = scenario.timing
    needed = loading_bytes(timing, dt, n_columns, n_paths, n_cells, record_cells)
    if needed <= MAX_LOADING_BYTES:
        return
    widths = f"{_count(n_columns, 'link')} (origin queues included), {_count(n_paths, 'path')}"
    if record_cells:
        widths += f", {_count(n_cells, 'cell')}"
    raise ScenarioError(scenario.directory / "scenario.toml",
                        f"CTM would need {needed / 2**30:.1f} GiB for "
                        f"{cutoff_steps(timing, dt)} steps x {widths} (limit "
                        f"{MAX_LOADING_BYTES / 2**30:g} GiB); raise dt or shorten "
                        "timing.clearance or timing.intervals")


def _count(n: int, noun: str) -> str:
    """``"1 path"``, ``"2 paths"``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def check_network_memory(network: CTMNetwork, record_cells: bool) -> None:
    """:func:`check_loading_memory` for one loading of ``network``."""
    check_loading_memory(network.scenario, network.config.dt, network.n_columns,
                         network.n_paths, network.n_cells, record_cells)


def build_ctm(scenario: Scenario, config: CTMConfig | None = None) -> CTMNetwork:
    """Discretise ``scenario`` (see module docstring).

    Raises:
        ScenarioError: if a parameter is unusable, or a loading would need more than
            :data:`MAX_LOADING_BYTES`.
    """
    config = config or CTMConfig()
    dt = config.dt
    file = scenario.directory / "scenario.toml"
    _check_inputs(scenario, dt, file)
    used, origins = list(scenario.used_links), list(scenario.origin_links)
    link_index = {link: i for i, link in enumerate(used)}  # road link id -> count column
    fds = _fundamental_diagrams(scenario, used, config)
    cells_per_link, cell_lengths, short = _cells_per_link(scenario, used, fds, dt, file)
    check_loading_memory(scenario, dt, n_columns=len(used) + len(origins),
                         n_paths=len(_paths(scenario)),
                         n_cells=sum(cells_per_link) + len(origins))
    road = _road_cells(used, fds, cells_per_link, cell_lengths, dt)
    queue_cells, queues = _origin_queues([fds[link_index[o]] for o in origins],
                                         n_road=len(road.cells.send), dt=dt)
    topology = _node_topology(scenario, used, origins, road, queue_cells)
    path_od, path_index, path_queue, path_links = _path_tables(scenario, link_index, origins,
                                                               queue_cells)
    slots, queue_slot = _slots(scenario, link_index, road, path_queue, topology,
                               n_cells=len(road.cells.send) + len(origins))
    arrays = CTMArrays(
        cells=_concatenate_cells(road.cells, queues),
        links=LinkArrays(first_cell=np.concatenate([road.first, queue_cells]),
                         last_cell=np.concatenate([road.last, queue_cells]),
                         internal_up=road.internal_up, internal_down=road.internal_down),
        nodes=topology.arrays(),
        paths=PathArrays(queue=path_queue, queue_slot=queue_slot),
        slots=slots,
        incidents=_incidents(scenario, config, link_index, fds, road),
        movements=_movement_capacities(scenario, config, link_index, fds, road, topology,
                                       file))
    short_set = set(short)
    fft = [dt * max(1.0, fd.w / fd.v) if link in short_set
           else scenario.network.edges[link].length / fd.v
           for link, fd in zip(used, fds, strict=True)]
    return CTMNetwork(
        scenario=scenario, config=config, link_ids=tuple(used), link_fd=tuple(fds),
        link_free_flow_time=np.array(fft + [0.0] * len(origins)),
        path_od=path_od, path_index=path_index, path_links=path_links, arrays=arrays,
        short_links=tuple(short))


def _check_inputs(scenario: Scenario, dt: float, file: Path) -> None:
    """Reject a non-positive or non-finite time step ``dt`` (s) and disconnected paths.

    Raises:
        ScenarioError: naming the problem.
    """
    if not (math.isfinite(dt) and dt > 0):
        raise ScenarioError(file, f"CTM time step must be positive, got {dt}")
    edges = scenario.network.edges
    for od in scenario.ods:
        for p, path in enumerate(od.paths):
            for a, b in zip(path[:-1], path[1:], strict=True):
                if edges[a].to_node != edges[b].from_node:
                    raise ScenarioError(file, f"od {od.id!r} path {p}: link {a!r} does not "
                                        f"end where {b!r} starts (disconnected path)")


def _fundamental_diagrams(scenario: Scenario, used: list[str],
                          config: CTMConfig) -> list[LinkFD]:
    """The fundamental diagram of each used link (v m/s, capacity veh/s, jam density veh/m),
    with free-flow speed and capacity (and discharge) scaled by the config's mismatch factors."""
    fds = [link_fundamental_diagram(scenario, link) for link in used]
    if config.mismatch is None:
        return fds
    factors = mismatch_factors(len(used), *config.mismatch, seed=config.mismatch_seed)
    return [_perturbed(fd, f[0], f[1]) for fd, f in zip(fds, factors, strict=True)]


def _perturbed(fd: LinkFD, speed_factor: float, capacity_factor: float) -> LinkFD:
    """``fd`` with its free-flow speed and capacity (and discharge) scaled, the critical density
    of the result at most max(kc, kj / 2) of ``fd``: a slow link made slower and wider could
    otherwise get a critical density above its jam density (a diagram that does not exist).
    Binds only where the scaled kc passes kj / 2 (none of two-route's or the corridor's links
    under +-0.1..0.2)."""
    v = fd.v * speed_factor
    capacity = fd.capacity * capacity_factor
    highest = v * max(fd.critical_density, fd.jam_density / 2.0)
    if capacity > highest:
        capacity = highest
    discharge = None if fd.discharge is None else min(fd.discharge * capacity_factor, capacity)
    return LinkFD(v=v, capacity=capacity, jam_density=fd.jam_density, discharge=discharge)


def _cells_per_link(scenario: Scenario, used: list[str], fds: list[LinkFD], dt: float,
                    file: Path) -> tuple[list[int], list[float], list[str]]:
    """Cells of each used link, ``n = floor(length / (u dt))`` of length ``length / n`` (m) with
    ``u = max(v, w)`` (CFL: neither wave crosses more than one cell per step of ``dt`` s), or
    for a link shorter than ``u dt`` one cell of length ``u dt`` (the short-link rule of the
    module docstring), after checking that the diagram is usable.

    Returns:
        Cells per link, cell length per link (m), and the ids of the short links.

    Raises:
        ScenarioError: naming the link.
    """
    cells_per_link: list[int] = []
    cell_lengths: list[float] = []
    short: list[str] = []
    for link, fd in zip(used, fds, strict=True):
        length = scenario.network.edges[link].length
        if fd.capacity <= 0 or fd.v <= 0:
            raise ScenarioError(file, f"link {link!r}: capacity and free-flow speed must be > 0")
        if fd.jam_density <= fd.critical_density:
            raise ScenarioError(file, f"link {link!r}: jam density {fd.jam_density * 1000:.1f} "
                                "veh/km must exceed the critical density "
                                f"{fd.critical_density * 1000:.1f} veh/km")
        fastest = max(fd.v, fd.w)  # the faster of the two waves sets the cell length
        n = int(math.floor(length / (fastest * dt) + 1e-9))
        cell_length = length / n if n >= 1 else fastest * dt
        if n < 1:
            n = 1
            short.append(link)
        cells_per_link.append(n)
        cell_lengths.append(cell_length)
    return cells_per_link, cell_lengths, short


@dataclass(frozen=True)
class _RoadCells:
    """The road cells of the used links, numbered link after link.

    Attributes:
        first, last: (L,) first and last cell of each link (int64).
        cells: per road cell (C,), in the units of :class:`CellArrays`.
        internal_up, internal_down: (M,) cells on either side of each within-link boundary.
    """

    first: np.ndarray
    last: np.ndarray
    cells: CellArrays
    internal_up: np.ndarray
    internal_down: np.ndarray


def _road_cells(used: list[str], fds: list[LinkFD], cells_per_link: list[int],
                cell_lengths: list[float], dt: float) -> _RoadCells:
    """Split each link into its cells of equal length (``cell_lengths``, m) and give every cell
    its sending and receiving ratios, capacity (veh per step), storage and critical occupancy
    (veh) and discharge (veh per step; the link's drop applies to its first cell only)."""
    first = np.cumsum([0] + cells_per_link[:-1]).astype(np.int64)
    last = first + np.array(cells_per_link, dtype=np.int64) - 1
    send, recv, cap, storage, critical, discharge = [], [], [], [], [], []
    internal_up, internal_down = [], []
    for fd, n, cell_length, c0 in zip(fds, cells_per_link, cell_lengths, first, strict=True):
        send += [fd.v * dt / cell_length] * n
        recv += [fd.w * dt / cell_length] * n
        cap += [fd.capacity * dt] * n
        storage += [fd.jam_density * cell_length] * n
        critical += [fd.critical_density * cell_length] * n
        first_cap = fd.capacity if fd.discharge is None else fd.discharge
        discharge += [first_cap * dt] + [fd.capacity * dt] * (n - 1)
        internal_up += list(range(c0, c0 + n - 1))
        internal_down += list(range(c0 + 1, c0 + n))
    cells = CellArrays(send=np.array(send), recv=np.array(recv), capacity=np.array(cap),
                       storage=np.array(storage), critical=np.array(critical),
                       discharge=np.array(discharge))
    return _RoadCells(first=first, last=last, cells=cells,
                      internal_up=np.array(internal_up, dtype=np.int64),
                      internal_down=np.array(internal_down, dtype=np.int64))


def _origin_queues(origin_fds: list[LinkFD], n_road: int,
                   dt: float) -> tuple[np.ndarray, CellArrays]:
    """One point queue per origin link, numbered after the ``n_road`` road cells: everything
    may leave in a step, but insertion is limited to the origin link's capacity (veh per step),
    and storage and critical occupancy are unlimited.

    Returns:
        The queue cells (O,) and their cell parameters.
    """
    n = len(origin_fds)
    cap = [fd.capacity * dt for fd in origin_fds]
    queues = CellArrays(send=np.array([1.0] * n), recv=np.array([0.0] * n),
                        capacity=np.array(cap), storage=np.array([np.inf] * n),
                        critical=np.array([np.inf] * n), discharge=np.array(cap))
    return np.arange(n_road, n_road + n, dtype=np.int64), queues


def _concatenate_cells(road: CellArrays, queues: CellArrays) -> CellArrays:
    """All cells: the road cells, then the origin queues."""
    return CellArrays(*(np.concatenate(pair) for pair in zip(road, queues, strict=True)))


@dataclass(frozen=True)
class _Topology:
    """Junctions: node ids (sorted) and, per node, its incoming and outgoing cells.

    Attributes:
        index: node id -> node number.
        incoming: per node, last cells of the links ending there and the origin queues of the
            origin links starting there.
        outgoing: per node, first cells of the links starting there, then :data:`SINK` if a
            destination link ends there.
    """

    index: dict[str, int]
    incoming: list[list[int]]
    outgoing: list[list[int]]

    def arrays(self) -> NodeArrays:
        """The topology in CSR form."""
        in_ptr, in_cells = _csr(self.incoming)
        out_ptr, out_cells = _csr(self.outgoing)
        return NodeArrays(in_ptr=in_ptr, in_cells=in_cells, out_ptr=out_ptr, out_cells=out_cells)


def _node_topology(scenario: Scenario, used: list[str], origins: list[str], road: _RoadCells,
                   queue_cells: np.ndarray) -> _Topology:
    """Which cells meet at every node of the used links (see :class:`_Topology`)."""
    edges = scenario.network.edges
    nodes = sorted({edges[link].from_node for link in used} | {edges[link].to_node
                                                               for link in used})
    node_index = {node: k for k, node in enumerate(nodes)}
    incoming: list[list[int]] = [[] for _ in nodes]
    outgoing: list[list[int]] = [[] for _ in nodes]
    for i, link in enumerate(used):
        incoming[node_index[edges[link].to_node]].append(int(road.last[i]))
        outgoing[node_index[edges[link].from_node]].append(int(road.first[i]))
    for origin, queue in zip(origins, queue_cells, strict=True):
        incoming[node_index[edges[origin].from_node]].append(int(queue))
    for destination in sorted({od.destination for od in scenario.ods}):
        outgoing[node_index[edges[destination].to_node]].append(SINK)
    return _Topology(index=node_index, incoming=incoming, outgoing=outgoing)


def _movement_capacities(scenario: Scenario, config: CTMConfig, link_index: dict[str, int],
                         fds: list[LinkFD], road: _RoadCells, topology: _Topology,
                         file: Path) -> MovementArrays:
    """The turn capacities, merge weights and signal timing
    (:class:`~transrl_sumo.ctm.kernel.MovementArrays`): offsets (K + 1,) and, for each node
    with a movement of ``scenario.movement_params``, ``scenario.movement_weights`` or a timed
    signal between two used links, its (n_in, n_out) blocks row by row: capacities ``C dt /
    3600`` veh per step (C veh/h; times link i's capacity factor under a mismatch), ``np.inf``
    for the other movements; weights as given (not perturbed by a mismatch, which scales
    capacities), 1 for the other movements; the signal's row, -1 for the others.

    Signals (:func:`timed_signals`): a movement through a fixed-time signal passes in step t
    at ``C_sat g_t``, g_t its share of green in the step
    (:meth:`~transrl_sumo.scenario.model.SignalTiming.green_between`), C_sat = its measured
    capacity (the mean discharge over whole cycles) / its green share, so the mean over a cycle
    is the measured value; without one, C_sat = link i's capacity (saturation flow).

    Raises:
        ScenarioError: if a movement's links do not meet at a node.
    """
    edges = scenario.network.edges
    dt = config.dt
    factor = np.ones(len(link_index))
    if config.mismatch is not None:
        factor = mismatch_factors(len(link_index), *config.mismatch,
                                  seed=config.mismatch_seed)[:, 1]
    capacities = {pair: capacity * dt / 3600.0 * factor[link_index[pair[0]]]
                  for pair, capacity in scenario.movement_params.items() if pair[0] in link_index}
    signals = timed_signals(scenario.network, scenario.simulation)
    steps = int(math.ceil(scenario.timing.cutoff / dt)) + 1
    rows: list[np.ndarray] = []
    schedules: dict[object, int] = {}  # a timing's row, shared by movements timed alike
    signal_rows: dict[tuple[str, str], int] = {}
    for pair, timing in sorted(signals.items()):
        if pair[0] not in link_index or pair[1] not in link_index:
            continue
        share = timing.green_share
        base = capacities.get(pair, fds[link_index[pair[0]]].capacity * dt)
        capacities[pair] = base / share if share > 0 else 0.0
        if timing not in schedules:
            schedules[timing] = len(rows)
            starts = np.arange(steps) * dt
            rows.append(timing.green_shares(starts, starts + dt))
        signal_rows[pair] = schedules[timing]
    # node -> its (capacity, weight, signal) blocks, (n_in, n_out) each
    blocks: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    values = [(0, pair, value) for pair, value in sorted(capacities.items())]
    values += [(1, pair, weight) for pair, weight in sorted(scenario.movement_weights.items())]
    values += [(2, pair, row) for pair, row in sorted(signal_rows.items())]
    for which, (a, b), value in values:
        if a not in link_index or b not in link_index:
            continue  # on no path: it carries nothing
        if edges[a].to_node != edges[b].from_node:
            raise ScenarioError(file, f"movement {a!r} -> {b!r}: {a!r} does not end where "
                                f"{b!r} starts")
        k = topology.index[edges[a].to_node]
        shape = (len(topology.incoming[k]), len(topology.outgoing[k]))
        block = blocks.setdefault(k, (np.full(shape, np.inf), np.ones(shape),
                                      np.full(shape, -1, dtype=np.int64)))[which]
        block[topology.incoming[k].index(int(road.last[link_index[a]])),
              topology.outgoing[k].index(int(road.first[link_index[b]]))] = value
    ptr = np.cumsum([0] + [blocks[k][0].size if k in blocks else 0
                           for k in range(len(topology.incoming))]).astype(np.int64)
    capacity, weight, signal = ([blocks[k][which].ravel() for k in sorted(blocks)]
                                for which in (0, 1, 2))
    return MovementArrays(
        ptr=ptr, capacity=np.concatenate(capacity) if capacity else np.zeros(0),
        weight=np.concatenate(weight) if weight else np.zeros(0),
        signal=np.concatenate(signal) if signal else np.zeros(0, dtype=np.int64),
        green=np.array(rows) if rows else np.zeros((0, 1)))


def timed_signals(network: RoadNetwork, simulation: SimulationSettings
                  ) -> dict[tuple[str, str], SignalTiming]:
    """The movements whose signal timing the CTM follows: those of ``network.signals`` when
    SUMO runs the signals (``simulation.runs_signals``), and of those only the
    movements whose incoming link sends every movement it has at that signal on the same
    phases. Where one incoming link has turns on different phases (a protected left turn),
    the FIFO node model would hold all of the link's vehicles whenever any of its turns has a
    red (SUMO's turns use their own lanes): those keep their constant capacities (the measured
    mean, if calibrated)."""
    if not simulation.runs_signals:
        return {}
    signals = network.signals
    phases: dict[str, set[tuple[float, ...]]] = {}
    for (a, _), timing in signals.items():
        phases.setdefault(a, set()).add(timing.green)
    return {pair: timing for pair, timing in signals.items() if len(phases[pair[0]]) == 1}


def _csr(groups: list[list[int]]) -> tuple[np.ndarray, np.ndarray]:
    """Offsets (len(groups) + 1,) and flat members of ``groups`` (int64)."""
    ptr = np.cumsum([0] + [len(g) for g in groups]).astype(np.int64)
    flat = np.array([c for g in groups for c in g], dtype=np.int64)
    return ptr, flat


def _paths(scenario: Scenario) -> list[tuple[int, int, tuple[str, ...]]]:
    """All paths as (OD index, path index within the OD, links), OD after OD."""
    return [(i, p, path) for i, od in enumerate(scenario.ods) for p, path in enumerate(od.paths)]


def _slots(scenario: Scenario, link_index: dict[str, int], road: _RoadCells,
           path_queue: np.ndarray, topology: _Topology,
           n_cells: int) -> tuple[SlotArrays, np.ndarray]:
    """The slots of the sparse state (:class:`SlotArrays`) and each path's slot in its queue.

    Path g visits its origin queue, then every cell of its links in order; each visit is a
    slot. Slots are numbered by cell, then by path, so a cell's slots are contiguous and in
    path order. ``next`` links a visit to the path's following one (-1 after the last cell of
    its last link: the sink); ``turn`` is the local outgoing index taken at the node where the
    visit's cell ends (the queue's node is the upstream node of the path's first link), -1 for
    cells inside a link.
    """
    edges = scenario.network.edges
    node_index, outgoing = topology.index, topology.outgoing
    first, last = road.first, road.last
    cells: list[int] = []
    turns: list[int] = []
    lengths: list[int] = []
    for g, (_, _, path) in enumerate(_paths(scenario)):
        start = len(cells)
        k = node_index[edges[path[0]].from_node]
        cells.append(int(path_queue[g]))
        turns.append(outgoing[k].index(int(first[link_index[path[0]]])))
        for a, b in zip(path, [*path[1:], None], strict=True):
            i = link_index[a]
            cells.extend(range(int(first[i]), int(last[i]) + 1))
            turns.extend([-1] * int(last[i] - first[i]))
            k = node_index[edges[a].to_node]
            turns.append(outgoing[k].index(SINK if b is None else int(first[link_index[b]])))
        lengths.append(len(cells) - start)
    visit_cell = np.array(cells, dtype=np.int64)
    visit_path = np.repeat(np.arange(len(lengths), dtype=np.int64), lengths)
    order = np.lexsort((visit_path, visit_cell))  # slot s holds visit order[s]
    slot_of_visit = np.empty(len(order), dtype=np.int64)
    slot_of_visit[order] = np.arange(len(order), dtype=np.int64)
    starts = np.cumsum([0, *lengths[:-1]]).astype(np.int64)
    next_visit = np.append(slot_of_visit[1:], -1)  # the visit after each, in path order
    next_visit[starts[1:] - 1] = -1  # ... except after a path's last visit
    cell_ptr = np.concatenate(([0], np.cumsum(np.bincount(visit_cell, minlength=n_cells))))
    slots = SlotArrays(cell_ptr=cell_ptr.astype(np.int64), path=visit_path[order],
                       next=next_visit[order], turn=np.array(turns, dtype=np.int64)[order])
    return slots, slot_of_visit[starts]


def _path_tables(scenario: Scenario, link_index: dict[str, int], origins: list[str],
                 queue_cells: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                    tuple[np.ndarray, ...]]:
    """Per path (P,): its OD index, its index within the OD, its origin queue cell, and its
    links as count columns (the origin queue's column first, then its road links)."""
    paths = _paths(scenario)
    path_links = []
    queue = []
    for i, _, path in paths:
        o = origins.index(scenario.ods[i].origin)
        queue.append(int(queue_cells[o]))
        path_links.append(np.array([len(link_index) + o] + [link_index[e] for e in path],
                                   dtype=np.int64))
    return (np.array([i for i, _, _ in paths], dtype=np.int64),
            np.array([p for _, p, _ in paths], dtype=np.int64),
            np.array(queue, dtype=np.int64), tuple(path_links))


def _incidents(scenario: Scenario, config: CTMConfig, link_index: dict[str, int],
               fds: list[LinkFD], road: _RoadCells) -> IncidentArrays:
    """The incidents named in the config that lie on a used link: their cells, their step
    window ``[start // dt, ceil(end / dt))`` and capacity factor ``open lanes / lanes *
    min(1, incident speed / v)``."""
    edges = scenario.network.edges
    dt = config.dt
    rows = []
    for inc in (scenario.incident(i) for i in config.incidents):
        if inc.link not in link_index:
            continue
        lanes = edges[inc.link].lanes
        i = link_index[inc.link]
        factor = (lanes - inc.lanes_closed) / lanes * min(1.0, inc.speed / fds[i].v)
        rows.append((road.first[i], road.last[i], int(inc.start // dt),
                     int(math.ceil(inc.end / dt)), factor))
    table = np.array(rows, dtype=float).reshape(-1, 5)
    return IncidentArrays(first_cell=table[:, 0].astype(np.int64),
                          last_cell=table[:, 1].astype(np.int64),
                          start=table[:, 2].astype(np.int64), end=table[:, 3].astype(np.int64),
                          factor=table[:, 4].copy())
