"""Discretise a scenario into cells, nodes and paths for the path-based CTM.

Every link used by some path becomes a chain of ``n = floor(length / (v dt))`` cells of equal
length ``L = length / n >= v dt`` (the CFL condition; a link shorter than ``v dt`` is rejected,
naming the largest dt that would work). With L > v dt the sending and receiving functions use
the exact ratios ``v dt / L`` and ``w dt / L``:

    S = min(v dt / L * n, Q dt),   R = min(Q dt, w dt / L * (kj L - n)).

Capacity drop (optional, per link): the first cell of a link with a ``discharge_capacity``
admits at most that many vehicles per step while an incoming cell at its upstream node is
congested (above critical density) — SUMO's lane drops carry more in free flow than they
discharge from a standing queue.

Origins are point queues (one per origin link, with unlimited storage) that feed the first
cell of their link through the upstream node, so an insertion backlog is counted as in SUMO.
Destinations are sinks attached to the downstream node of the destination link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from transrl_sumo.ctm.fundamental import DAWDLE_SPEED_LOSS, LinkFD, mismatch_factors, road_type
from transrl_sumo.errors import ScenarioError
from transrl_sumo.scenario.model import Scenario

SINK = -1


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
    """Arrays describing cells, nodes and paths (indices are positions in these arrays).

    Cells 0..C-1 are road cells; cells C..C+O-1 are the origin queues. "Links" in the
    cumulative-count bookkeeping are the road links 0..L-1 followed by the O origin queues.
    """

    scenario: Scenario
    config: CTMConfig
    link_ids: tuple[str, ...]
    link_fd: tuple[LinkFD, ...]
    link_first_cell: np.ndarray  # (L + O,) first cell of each link / queue
    link_last_cell: np.ndarray  # (L + O,)
    link_free_flow_time: np.ndarray  # (L + O,) s (0 for queues)
    cell_send: np.ndarray  # (C + O,) v dt / L (1 for queues)
    cell_recv: np.ndarray  # (C + O,) w dt / L (0 for queues)
    cell_capacity: np.ndarray  # (C + O,) veh per step
    cell_storage: np.ndarray  # (C + O,) veh (inf for queues)
    cell_critical: np.ndarray  # (C + O,) veh at critical density (inf for queues)
    cell_discharge: np.ndarray  # (C + O,) veh per step admitted while upstream is congested
    internal_up: np.ndarray  # (M,) upstream cell of each within-link boundary
    internal_down: np.ndarray  # (M,)
    node_in_ptr: np.ndarray  # (K + 1,) CSR into node_in
    node_in: np.ndarray  # incoming cells (last cells of links, origin queues)
    node_out_ptr: np.ndarray  # (K + 1,)
    node_out: np.ndarray  # outgoing cells (first cells of links) or SINK
    turn_out: np.ndarray  # (K, P) local outgoing index of path p at node k, -1 if not there
    path_od: np.ndarray  # (P,) index of the path's OD in scenario.ods
    path_index: np.ndarray  # (P,) index of the path within its OD
    path_queue: np.ndarray  # (P,) origin queue cell of the path
    path_links: tuple[np.ndarray, ...]  # per path: link indices including its queue first
    incident_first: np.ndarray  # (E,) first cell of each modelled incident link
    incident_last: np.ndarray  # (E,)
    incident_start: np.ndarray  # (E,) step
    incident_end: np.ndarray  # (E,) step
    incident_factor: np.ndarray  # (E,) capacity multiplier during the incident

    @property
    def n_cells(self) -> int:
        return len(self.cell_send)

    @property
    def n_paths(self) -> int:
        return len(self.path_od)

    @property
    def n_links(self) -> int:
        """Road links (queues excluded)."""
        return len(self.link_ids)


def link_fundamental_diagram(scenario: Scenario, link: str) -> LinkFD:
    """The calibrated (unperturbed) fundamental diagram of a link."""
    edge = scenario.network.edges[link]
    params = scenario.link_params.get(link)
    defaults = road_type(edge.speed)

    def pick(value: float | None, default: float) -> float:
        return default if value is None else value

    v = pick(params.free_flow_speed if params else None, edge.speed - DAWDLE_SPEED_LOSS)
    capacity = pick(params.capacity if params else None, defaults.capacity)
    jam = pick(params.jam_density if params else None, defaults.jam_density)
    drop = params.discharge_capacity if params else None
    return LinkFD(v=v, capacity=capacity * edge.lanes / 3600.0,
                  jam_density=jam * edge.lanes / 1000.0,
                  discharge=None if drop is None else min(drop, capacity) * edge.lanes / 3600.0)


def build_ctm(scenario: Scenario, config: CTMConfig | None = None) -> CTMNetwork:
    """Discretise ``scenario`` (see module docstring).

    Raises:
        ScenarioError: if dt breaks the CFL condition on a link or a parameter is unusable.
    """
    config = config or CTMConfig()
    dt = config.dt
    file = scenario.directory / "scenario.toml"
    if not (math.isfinite(dt) and dt > 0):
        raise ScenarioError(file, f"CTM time step must be positive, got {dt}")
    edges = scenario.network.edges
    for od in scenario.ods:
        for p, path in enumerate(od.paths):
            for a, b in zip(path[:-1], path[1:], strict=True):
                if edges[a].to_node != edges[b].from_node:
                    raise ScenarioError(file, f"od {od.id!r} path {p}: link {a!r} does not "
                                        f"end where {b!r} starts (disconnected path)")
    used = list(scenario.used_links)
    fds = [link_fundamental_diagram(scenario, link) for link in used]
    if config.mismatch is not None:
        factors = mismatch_factors(len(used), *config.mismatch, seed=config.mismatch_seed)
        fds = [LinkFD(v=fd.v * f[0], capacity=fd.capacity * f[1], jam_density=fd.jam_density,
                      discharge=None if fd.discharge is None else fd.discharge * f[1])
               for fd, f in zip(fds, factors, strict=True)]

    cells_per_link = []
    for link, fd in zip(used, fds, strict=True):
        length = scenario.network.edges[link].length
        if fd.capacity <= 0 or fd.v <= 0:
            raise ScenarioError(file, f"link {link!r}: capacity and free-flow speed must be > 0")
        if fd.jam_density <= fd.critical_density:
            raise ScenarioError(file, f"link {link!r}: jam density {fd.jam_density * 1000:.1f} "
                                "veh/km must exceed the critical density "
                                f"{fd.critical_density * 1000:.1f} veh/km")
        n = int(math.floor(length / (fd.v * dt) + 1e-9))
        if n < 1:
            raise ScenarioError(file, f"CTM dt = {dt:g} s breaks the CFL condition on link "
                                f"{link!r} ({length:.1f} m < v*dt = {fd.v * dt:.1f} m); use "
                                f"dt <= {length / fd.v:.2f} s")
        if fd.w * dt > length / n + 1e-9:
            raise ScenarioError(file, f"link {link!r}: wave speed {fd.w:.1f} m/s exceeds the "
                                "cell length per step (lower dt or raise the jam density)")
        cells_per_link.append(n)

    first = np.cumsum([0] + cells_per_link[:-1]).astype(np.int64)
    last = first + np.array(cells_per_link, dtype=np.int64) - 1
    n_road = int(sum(cells_per_link))
    send, recv, cap, storage, critical, discharge = [], [], [], [], [], []
    internal_up, internal_down = [], []
    for link, fd, n, c0 in zip(used, fds, cells_per_link, first, strict=True):
        cell_length = scenario.network.edges[link].length / n
        send += [fd.v * dt / cell_length] * n
        recv += [fd.w * dt / cell_length] * n
        cap += [fd.capacity * dt] * n
        storage += [fd.jam_density * cell_length] * n
        critical += [fd.critical_density * cell_length] * n
        first_cap = fd.capacity if fd.discharge is None else fd.discharge
        discharge += [first_cap * dt] + [fd.capacity * dt] * (n - 1)
        internal_up += list(range(c0, c0 + n - 1))
        internal_down += list(range(c0 + 1, c0 + n))

    link_index = {link: i for i, link in enumerate(used)}
    origins = list(scenario.origin_links)
    queue_cell = {o: n_road + q for q, o in enumerate(origins)}
    for origin in origins:  # insertion limited to the origin link's capacity
        send.append(1.0)
        recv.append(0.0)
        cap.append(fds[link_index[origin]].capacity * dt)
        storage.append(np.inf)
        critical.append(np.inf)
        discharge.append(fds[link_index[origin]].capacity * dt)

    nodes = sorted({edges[link].from_node for link in used} | {edges[link].to_node
                                                               for link in used})
    node_index = {node: k for k, node in enumerate(nodes)}
    incoming: list[list[int]] = [[] for _ in nodes]
    outgoing: list[list[int]] = [[] for _ in nodes]
    for link in used:
        incoming[node_index[edges[link].to_node]].append(int(last[link_index[link]]))
        outgoing[node_index[edges[link].from_node]].append(int(first[link_index[link]]))
    for origin in origins:
        incoming[node_index[edges[origin].from_node]].append(queue_cell[origin])
    destinations = sorted({od.destination for od in scenario.ods})
    for destination in destinations:
        outgoing[node_index[edges[destination].to_node]].append(SINK)

    paths = [(i, p, path) for i, od in enumerate(scenario.ods) for p, path in enumerate(od.paths)]
    turn_out = np.full((len(nodes), len(paths)), -1, dtype=np.int64)
    path_links = []
    for g, (i, _, path) in enumerate(paths):
        od = scenario.ods[i]
        # queue -> first link at the origin link's upstream node
        k = node_index[edges[path[0]].from_node]
        turn_out[k, g] = outgoing[k].index(int(first[link_index[path[0]]]))
        for a, b in zip(path[:-1], path[1:], strict=True):
            k = node_index[edges[a].to_node]
            turn_out[k, g] = outgoing[k].index(int(first[link_index[b]]))
        k = node_index[edges[path[-1]].to_node]
        turn_out[k, g] = outgoing[k].index(SINK)
        queue_link = len(used) + origins.index(od.origin)
        path_links.append(np.array([queue_link] + [link_index[e] for e in path], dtype=np.int64))

    def csr(groups: list[list[int]]) -> tuple[np.ndarray, np.ndarray]:
        ptr = np.cumsum([0] + [len(g) for g in groups]).astype(np.int64)
        flat = np.array([c for g in groups for c in g], dtype=np.int64)
        return ptr, flat

    in_ptr, in_cells = csr(incoming)
    out_ptr, out_cells = csr(outgoing)
    queue_cells = np.array([queue_cell[o] for o in origins], dtype=np.int64)
    fft = [edges[link].length / fd.v for link, fd in zip(used, fds, strict=True)]

    incidents = [scenario.incident(i) for i in config.incidents]
    inc_rows = []
    for inc in incidents:
        if inc.link not in link_index:
            continue
        lanes = edges[inc.link].lanes
        fd = fds[link_index[inc.link]]
        factor = (lanes - inc.lanes_closed) / lanes * min(1.0, inc.speed / fd.v)
        inc_rows.append((first[link_index[inc.link]], last[link_index[inc.link]],
                         int(inc.start // dt), int(math.ceil(inc.end / dt)), factor))
    inc = np.array(inc_rows, dtype=float).reshape(-1, 5)

    return CTMNetwork(
        scenario=scenario, config=config, link_ids=tuple(used), link_fd=tuple(fds),
        link_first_cell=np.concatenate([first, queue_cells]),
        link_last_cell=np.concatenate([last, queue_cells]),
        link_free_flow_time=np.array(fft + [0.0] * len(origins)),
        cell_send=np.array(send), cell_recv=np.array(recv), cell_capacity=np.array(cap),
        cell_storage=np.array(storage), cell_critical=np.array(critical),
        cell_discharge=np.array(discharge),
        internal_up=np.array(internal_up, dtype=np.int64),
        internal_down=np.array(internal_down, dtype=np.int64),
        node_in_ptr=in_ptr, node_in=in_cells, node_out_ptr=out_ptr, node_out=out_cells,
        turn_out=turn_out,
        path_od=np.array([i for i, _, _ in paths], dtype=np.int64),
        path_index=np.array([p for _, p, _ in paths], dtype=np.int64),
        path_queue=np.array([queue_cell[scenario.ods[i].origin] for i, _, _ in paths],
                            dtype=np.int64),
        path_links=tuple(path_links),
        incident_first=inc[:, 0].astype(np.int64), incident_last=inc[:, 1].astype(np.int64),
        incident_start=inc[:, 2].astype(np.int64), incident_end=inc[:, 3].astype(np.int64),
        incident_factor=inc[:, 4].copy(),
    )
