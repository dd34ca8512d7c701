"""Reference for the sparse CTM state: the dense (cell, path) kernel it replaced.

:func:`run_ctm_dense` is the kernel of ``transrl_sumo/ctm/kernel.py`` before the slots (state
``n[cell, path]``, turns as a dense (node, path) table), kept verbatim so that tests can check
that the sparse kernel gives the same numbers on any network small enough for the dense one.
Not used by the package.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from transrl_sumo.ctm import CTMNetwork, CTMResult
from transrl_sumo.ctm.kernel import CTMArrays
from transrl_sumo.ctm.loading import departures_per_step, result_of_run
from transrl_sumo.ctm.network import cutoff_steps
from transrl_sumo.ctm.node_model import EPS, node_flows_into


def dense_turn_out(arrays: CTMArrays) -> np.ndarray:
    """(K, P) local outgoing index of path p at node k (-1 where p does not cross k), read off
    the slots of every node's incoming cells."""
    nodes, slots = arrays.nodes, arrays.slots
    turn_out = np.full((len(nodes.in_ptr) - 1, len(arrays.paths.queue)), -1, dtype=np.int64)
    for k in range(len(nodes.in_ptr) - 1):
        for cell in nodes.in_cells[nodes.in_ptr[k]:nodes.in_ptr[k + 1]]:
            s = slice(slots.cell_ptr[cell], slots.cell_ptr[cell + 1])
            turn_out[k, slots.path[s]] = slots.turn[s]
    return turn_out


def load_dense(network: CTMNetwork, vehicles: np.ndarray, ratios: list[np.ndarray],
               record_cells: bool = False) -> CTMResult:
    """:func:`transrl_sumo.ctm.load` on the dense kernel."""
    departures = departures_per_step(network, vehicles, ratios)
    n_steps = cutoff_steps(network.scenario.timing, network.config.dt)
    counts = run_ctm_dense(network.arrays, dense_turn_out(network.arrays), departures, n_steps,
                           record_cells)
    return result_of_run(network, departures, *counts, record_cells=record_cells)


@njit(cache=True)
def run_ctm_dense(arrays, turn_out, departures, n_steps, record_cells):
    """The dense kernel: :func:`transrl_sumo.ctm.kernel.run_ctm` as it was before the sparse
    state, verbatim except that the (K, P) ``turn_out`` is an argument.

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
    path_queue = arrays.paths.queue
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
