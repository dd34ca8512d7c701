"""The compiled time loop of the path-based (multi-commodity) CTM.

State ``n[c, p]``: vehicles of path p in cell c (origin queues are cells too). Each step:

1. departures of the step join their origin queue;
2. sending ``S_c`` and receiving ``R_c`` of every cell from its total occupancy;
3. within-link boundaries: ``y = min(S_up, R_down)``; every node: the general node model
   (receiving capped by a link's discharge capacity while an incoming cell is congested)
   (:func:`~transrl_sumo.ctm.node_model.general_node_flows`) with turning fractions given by the
   path composition of each incoming cell and priorities equal to incoming capacities;
4. each boundary flow is split over paths by their occupancy share of the upstream cell, which
   keeps the paths' order (FIFO) at diverges;
5. all flows are applied at once (explicit scheme) and cumulative counts are recorded.

The network is passed as one :class:`CTMArrays`, a named tuple of named tuples of arrays (numba
compiles field access by name). Indices are positions in these arrays: cells ``0..C-1`` are road
cells and ``C..C+O-1`` the origin queues; "links" in the cumulative counts are the road links
``0..L-1`` followed by the O origin queues; nodes ``0..K-1``; paths ``0..P-1``; incidents
``0..E-1``. Flows, capacities and storages are in vehicles per step or vehicles (one step is the
CTM's ``dt`` seconds).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from transrl_sumo.ctm.node_model import EPS, node_flows_into


class CellArrays(NamedTuple):
    """Per cell (C road cells, then O origin queues), shape (C + O,) each, float64."""

    send: np.ndarray  # v dt / L: share of a cell's vehicles that may leave per step (1: queues)
    recv: np.ndarray  # w dt / L: receiving per veh of free storage (0 for queues)
    capacity: np.ndarray  # Q dt, veh per step
    storage: np.ndarray  # kj L, veh (inf for queues)
    critical: np.ndarray  # kc L, veh at critical density (inf for queues)
    discharge: np.ndarray  # veh per step admitted while an upstream cell is congested


class LinkArrays(NamedTuple):
    """Links as chains of cells (int64)."""

    first_cell: np.ndarray  # (L + O,) first cell of each link / origin queue
    last_cell: np.ndarray  # (L + O,) last cell of each link / origin queue
    internal_up: np.ndarray  # (M,) upstream cell of each within-link boundary
    internal_down: np.ndarray  # (M,) downstream cell of each within-link boundary


class NodeArrays(NamedTuple):
    """Junctions in CSR form (int64): node k's cells are ``in_cells[in_ptr[k]:in_ptr[k + 1]]``."""

    in_ptr: np.ndarray  # (K + 1,) offsets into in_cells
    in_cells: np.ndarray  # incoming cells: last cells of links, origin queues
    out_ptr: np.ndarray  # (K + 1,) offsets into out_cells
    out_cells: np.ndarray  # outgoing cells: first cells of links, or -1 for a sink


class PathArrays(NamedTuple):
    """Where each path starts and which way it turns (int64)."""

    queue: np.ndarray  # (P,) origin queue cell of the path
    turn_out: np.ndarray  # (K, P) local outgoing index of path p at node k, -1 if not there


class IncidentArrays(NamedTuple):
    """Capacity reductions of whole links during a step window, shape (E,) each."""

    first_cell: np.ndarray  # int64, first cell of the incident link
    last_cell: np.ndarray  # int64, last cell of the incident link
    start: np.ndarray  # int64, first step of the window
    end: np.ndarray  # int64, first step after the window
    factor: np.ndarray  # float64, capacity multiplier during the window


class CTMArrays(NamedTuple):
    """Everything :func:`run_ctm` needs to know about the network."""

    cells: CellArrays
    links: LinkArrays
    nodes: NodeArrays
    paths: PathArrays
    incidents: IncidentArrays


@njit(cache=True)
def run_ctm(arrays, departures, n_steps, record_cells):
    """Simulate ``n_steps`` steps (or fewer, once the network is empty after the last departure).

    Args:
        arrays: the network (:class:`CTMArrays`).
        departures: (steps_with_demand, P) vehicles departing per step and path.
        n_steps: hard limit on steps (the cut-off).
        record_cells: also return the occupancy of every cell at every step.

    Returns:
        entered: (n_steps + 1, L+O) cumulative vehicles entered per link / queue.
        exited: (n_steps + 1, L+O) cumulative vehicles left per link / queue.
        arrived: (n_steps + 1, P) cumulative arrivals per path.
        steps: number of steps actually simulated.
        occupancy: (n_steps + 1, C+O) vehicles per cell if ``record_cells``, else (1, C+O).
    """
    cells, links, nodes = arrays.cells, arrays.links, arrays.nodes
    cell_send, cell_recv, cell_capacity = cells.send, cells.recv, cells.capacity
    cell_storage, cell_critical, cell_discharge = cells.storage, cells.critical, cells.discharge
    link_first_cell, link_last_cell = links.first_cell, links.last_cell
    internal_up, internal_down = links.internal_up, links.internal_down
    node_in_ptr, node_in = nodes.in_ptr, nodes.in_cells
    node_out_ptr, node_out = nodes.out_ptr, nodes.out_cells
    path_queue, turn_out = arrays.paths.queue, arrays.paths.turn_out
    incident_first, incident_last = arrays.incidents.first_cell, arrays.incidents.last_cell
    incident_start, incident_end = arrays.incidents.start, arrays.incidents.end
    incident_factor = arrays.incidents.factor
    n_cells = cell_send.shape[0]
    n_paths = departures.shape[1]
    n_links = link_first_cell.shape[0]
    n_nodes = node_in_ptr.shape[0] - 1
    n = np.zeros((n_cells, n_paths))
    inflow = np.zeros((n_cells, n_paths))
    outflow = np.zeros((n_cells, n_paths))
    total = np.zeros(n_cells)
    sending = np.zeros(n_cells)
    receiving = np.zeros(n_cells)
    capacity = cell_capacity.copy()
    entered = np.zeros((n_steps + 1, n_links))
    exited = np.zeros((n_steps + 1, n_links))
    arrived = np.zeros((n_steps + 1, n_paths))
    last_departure = departures.shape[0]
    occupancy = np.zeros((n_steps + 1 if record_cells else 1, n_cells))
    # cell -> link (or queue) it starts / ends, for the cumulative counts
    starts_link = np.full(n_cells, -1)
    ends_link = np.full(n_cells, -1)
    for link in range(n_links):
        starts_link[link_first_cell[link]] = link
        ends_link[link_last_cell[link]] = link
    # node work arrays, sized for the largest node and reused (views) at every node and step
    max_in, max_out = 1, 1
    for k in range(n_nodes):
        max_in = max(max_in, node_in_ptr[k + 1] - node_in_ptr[k])
        max_out = max(max_out, node_out_ptr[k + 1] - node_out_ptr[k])
    sending_buf = np.zeros(max_in)
    priority_buf = np.zeros(max_in)
    active_buf = np.zeros(max_in, dtype=np.bool_)
    receiving_buf = np.zeros(max_out)
    supply_buf = np.zeros(max_out)
    turning_buf = np.zeros((max_in, max_out))
    flows_buf = np.zeros((max_in, max_out))
    demand_buf = np.zeros((max_in, max_out))
    step = 0
    for step in range(n_steps):
        entered[step + 1] = entered[step]
        exited[step + 1] = exited[step]
        arrived[step + 1] = arrived[step]
        # incidents change capacities of their cells during their window
        for e in range(incident_first.shape[0]):
            factor = incident_factor[e] if incident_start[e] <= step < incident_end[e] else 1.0
            for c in range(incident_first[e], incident_last[e] + 1):
                capacity[c] = cell_capacity[c] * factor
        # 1. departures join the origin queues
        if step < last_departure:
            for p in range(n_paths):
                d = departures[step, p]
                if d > 0.0:
                    q = path_queue[p]
                    n[q, p] += d
                    entered[step + 1, ends_link[q]] += d
        # 2. sending and receiving
        occupied = 0.0
        for c in range(n_cells):
            s = 0.0
            for p in range(n_paths):
                s += n[c, p]
            total[c] = s
            occupied += s
            sending[c] = min(cell_send[c] * s, capacity[c])
            receiving[c] = min(capacity[c], cell_recv[c] * (cell_storage[c] - s))
            if receiving[c] < 0.0:
                receiving[c] = 0.0
        if step >= last_departure and occupied < 1e-9:
            break
        inflow[:, :] = 0.0
        outflow[:, :] = 0.0
        # 3a. within-link boundaries (1x1)
        for m in range(internal_up.shape[0]):
            u = internal_up[m]
            y = min(sending[u], receiving[internal_down[m]])
            if y > EPS:
                share = y / total[u]
                for p in range(n_paths):
                    f = n[u, p] * share
                    outflow[u, p] += f
                    inflow[internal_down[m], p] += f
        # 3b. nodes
        for k in range(n_nodes):
            i0, i1 = node_in_ptr[k], node_in_ptr[k + 1]
            j0, j1 = node_out_ptr[k], node_out_ptr[k + 1]
            n_in, n_out = i1 - i0, j1 - j0
            node_sending = sending_buf[:n_in]
            turning = turning_buf[:n_in, :n_out]
            priority = priority_buf[:n_in]
            node_receiving = receiving_buf[:n_out]
            flows = flows_buf[:n_in, :n_out]
            node_sending[:] = 0.0
            turning[:, :] = 0.0
            upstream_congested = False
            for ii in range(n_in):
                ci = node_in[i0 + ii]
                if total[ci] > cell_critical[ci]:
                    upstream_congested = True
            for jj in range(n_out):
                cj = node_out[j0 + jj]
                node_receiving[jj] = np.inf if cj < 0 else receiving[cj]
                # capacity drop: a queue upstream is discharged at the lower rate
                if cj >= 0 and upstream_congested and cell_discharge[cj] < node_receiving[jj]:
                    node_receiving[jj] = cell_discharge[cj]
            any_demand = False
            for ii in range(n_in):
                ci = node_in[i0 + ii]
                priority[ii] = max(cell_capacity[ci], EPS)
                if total[ci] > EPS and sending[ci] > EPS:
                    node_sending[ii] = sending[ci]
                    any_demand = True
                    for p in range(n_paths):
                        if n[ci, p] > 0.0:
                            turning[ii, turn_out[k, p]] += n[ci, p] / total[ci]
            if not any_demand:
                continue
            if n_in == 1 and n_out == 1:
                flows[0, 0] = min(node_sending[0], node_receiving[0])
            else:
                node_flows_into(node_sending, turning, priority, node_receiving, flows,
                                demand_buf[:n_in, :n_out], supply_buf[:n_out],
                                active_buf[:n_in])
            # 4. split every turning flow over the paths making that turn (occupancy shares)
            for ii in range(n_in):
                ci = node_in[i0 + ii]
                if node_sending[ii] <= 0.0:
                    continue
                for p in range(n_paths):
                    if n[ci, p] <= 0.0:
                        continue
                    jj = turn_out[k, p]
                    f = flows[ii, jj] * n[ci, p] / (turning[ii, jj] * total[ci])
                    outflow[ci, p] += f
                    cj = node_out[j0 + jj]
                    if cj < 0:
                        arrived[step + 1, p] += f
                    else:
                        inflow[cj, p] += f
        # 5. apply and count
        for c in range(n_cells):
            in_c = 0.0
            out_c = 0.0
            for p in range(n_paths):
                value = n[c, p] + inflow[c, p] - outflow[c, p]
                n[c, p] = value if value > 0.0 else 0.0
                in_c += inflow[c, p]
                out_c += outflow[c, p]
            if starts_link[c] >= 0:
                entered[step + 1, starts_link[c]] += in_c
            if ends_link[c] >= 0:
                exited[step + 1, ends_link[c]] += out_c
            if record_cells:
                occupancy[step + 1, c] = n[c].sum()
    else:
        step = n_steps
    return entered, exited, arrived, step, occupancy
