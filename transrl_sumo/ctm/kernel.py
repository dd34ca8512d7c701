"""The compiled time loop of the path-based (multi-commodity) CTM.

State ``n[s]``: vehicles in *slot* s, one slot per cell and path using that cell (origin queues
are cells too): a sparse form of the dense ``n[cell, path]``, whose entries off a path are always
zero. The slots of cell c are ``cell_ptr[c]:cell_ptr[c + 1]`` in increasing path order, and every
sum over a cell's paths runs in that order, so the results are bit-for-bit those of the dense
state (which adds the same numbers, plus exact zeros, in the same order). Memory and work per
step are proportional to the number of slots, sum over paths of their cells, not to cells x
paths. Each step:

1. departures of the step join their origin queue;
2. sending ``S_c`` and receiving ``R_c`` of every cell from its total occupancy;
3. within-link boundaries: ``y = min(S_up, R_down)``; every node: the general node model
   (receiving capped by a link's discharge capacity while an incoming cell is congested)
   (:func:`~transrl_sumo.ctm.node_model.general_node_flows`) with turning fractions given by the
   path composition of each incoming cell and priorities equal to incoming capacities, and
   the node's turn capacities and merge weights, if it has any (:class:`MovementArrays`,
   :func:`~transrl_sumo.ctm.node_model.capped_node_flows`);
4. each boundary flow is split over paths by their occupancy share of the upstream cell, which
   keeps the paths' order (FIFO) at diverges; a slot's share is stored with the slot it leaves
   and taken from there by the slot of the same path in the downstream cell (the inverse of
   ``SlotArrays.next``), or arrives at a sink;
5. all flows are applied at once (explicit scheme) and cumulative counts are recorded: link by
   link, its last cell first, so that a cell's update can read the old state of the cell
   upstream of it in place; a cell across whose boundaries nothing moved is left as it is, and
   every cell's total is summed once, when it changes (in path order, as the dense kernel did).
   Inside a link the slot update and the cell's sum are two loops (the first is vectorised, with
   each slot's arithmetic unchanged). Updating a cell by flows of exactly 0.0 changes no bit, so
   the flags that let a cell be skipped may be conservative (every outgoing cell of a node with
   demand is updated).

Work per step is about one pass over the slots of the paths that carry demand (the loader drops
the others, :func:`~transrl_sumo.ctm.loading.only_paths_with_demand`) plus the node model.
Compiled with ``error_model="numpy"`` (no zero-division checks: every division is guarded by a
positive denominator), which changes no result.

The network is passed as one :class:`CTMArrays`, a named tuple of named tuples of arrays (numba
compiles field access by name). Indices are positions in these arrays: cells ``0..C-1`` are road
cells and ``C..C+O-1`` the origin queues; "links" in the cumulative counts are the road links
``0..L-1`` followed by the O origin queues; nodes ``0..K-1``; paths ``0..P-1``; slots
``0..S-1``; incidents ``0..E-1``. The cells of a link are consecutive, first to last. Flows,
capacities and storages are in vehicles per step or vehicles (one step is the CTM's ``dt``
seconds).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from transrl_sumo.ctm.node_model import EPS, node_flows_block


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


class MovementArrays(NamedTuple):
    """Turn capacities, merge weights and signal timing per node: node k's are
    ``capacity[ptr[k]:ptr[k + 1]]`` (and the same range of ``weight`` and ``signal``), empty if
    it has none, else its (n_in, n_out) movements (in the order of ``NodeArrays``) row by row.
    A signalised movement's capacity in step t is ``capacity * green[signal, t]``
    (:func:`movement_capacity`)."""

    ptr: np.ndarray  # (K + 1,) int64 offsets into capacity, weight and signal
    capacity: np.ndarray  # float64, veh per step; inf for a movement without a capacity
    weight: np.ndarray  # float64, supply of the outflow used per vehicle; 1 for none
    signal: np.ndarray  # int64, row of ``green`` of a signalised movement; -1 for none
    green: np.ndarray  # (rows, steps) float64, share of each step the movement may pass


class PathArrays(NamedTuple):
    """Where each path starts (int64)."""

    queue: np.ndarray  # (P,) origin queue cell of the path
    queue_slot: np.ndarray  # (P,) the path's slot in that queue


class SlotArrays(NamedTuple):
    """The (cell, path) pairs that can hold vehicles, S of them (int64). Cell c's slots are
    ``cell_ptr[c]:cell_ptr[c + 1]``, ordered by path; every cell of a link has the same paths."""

    cell_ptr: np.ndarray  # (C + O + 1,) offsets into the slots
    path: np.ndarray  # (S,) path of the slot
    next: np.ndarray  # (S,) slot of the same path in the downstream cell, -1 into a sink
    turn: np.ndarray  # (S,) local outgoing index at the downstream node (last cells, queues),
    #                   -1 for slots of cells inside a link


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
    slots: SlotArrays
    incidents: IncidentArrays
    movements: MovementArrays


@njit(cache=True, error_model="numpy")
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
    node_movement_ptr, node_movement = arrays.movements.ptr, arrays.movements.capacity
    node_weight = arrays.movements.weight
    node_signal, node_green = arrays.movements.signal, arrays.movements.green
    path_queue, queue_slot = arrays.paths.queue, arrays.paths.queue_slot
    slot_ptr, slot_path = arrays.slots.cell_ptr, arrays.slots.path
    slot_next, slot_turn = arrays.slots.next, arrays.slots.turn
    incident_first, incident_last = arrays.incidents.first_cell, arrays.incidents.last_cell
    incident_start, incident_end = arrays.incidents.start, arrays.incidents.end
    incident_factor = arrays.incidents.factor
    n_cells = cell_send.shape[0]
    n_paths = departures.shape[1]
    n_links = link_first_cell.shape[0]
    n_nodes = node_in_ptr.shape[0] - 1
    n_slots = slot_path.shape[0]
    n = np.zeros(n_slots)
    # node flow out of each slot of a link's last cell / queue this step (0.0 elsewhere); the
    # slot of the same path downstream takes it from there (``previous``); entry n_slots is 0.0
    node_outflow = np.zeros(n_slots + 1)
    previous = previous_slots(slot_next)
    sink_slots = np.flatnonzero(slot_next < 0)  # the last slot of every path
    outflow_set = np.zeros(n_cells, dtype=np.bool_)  # node_outflow of the cell may be nonzero
    node_out_of = np.zeros(n_cells, dtype=np.bool_)  # cell has a node outflow this step
    node_into = np.zeros(n_cells, dtype=np.bool_)  # cell may have a node inflow this step
    share_down = np.zeros(n_cells)  # share of the cell crossing its within-link boundary
    flows_down = np.zeros(n_cells, dtype=np.bool_)  # ... if it carries a flow this step
    total = np.zeros(n_cells)
    sending = np.zeros(n_cells)
    receiving = np.zeros(n_cells)
    capacity = cell_capacity.copy()
    entered = np.zeros((n_steps + 1, n_links))
    exited = np.zeros((n_steps + 1, n_links))
    arrived = np.zeros((n_steps + 1, n_paths))
    last_departure = departures.shape[0]
    occupancy = np.zeros((n_steps + 1 if record_cells else 1, n_cells))
    # the count column of each origin queue cell, and the queue cells
    queue_column = np.full(n_cells, -1)
    for link in range(n_links):
        queue_column[link_last_cell[link]] = link
    is_queue = np.zeros(n_cells, dtype=np.bool_)
    for p in range(n_paths):
        is_queue[path_queue[p]] = True
    queue_cells = np.flatnonzero(is_queue)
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
    movement_buf = np.full((max_in, max_out), np.inf)
    weight_buf = np.ones((max_in, max_out))
    denominator_buf = np.zeros(max_out)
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
        # 1. departures join the origin queues (their totals are summed again below; every
        # other cell's total was summed when the previous step was applied)
        if step < last_departure:
            for p in range(n_paths):
                d = departures[step, p]
                if d > 0.0:
                    n[queue_slot[p]] += d
                    entered[step + 1, queue_column[path_queue[p]]] += d
            for q in queue_cells:
                s = 0.0
                for i in range(slot_ptr[q], slot_ptr[q + 1]):
                    s += n[i]
                total[q] = s
        # 2. sending and receiving
        occupied = 0.0
        for c in range(n_cells):
            s = total[c]
            occupied += s
            sending[c] = min(cell_send[c] * s, capacity[c])
            receiving[c] = min(capacity[c], cell_recv[c] * (cell_storage[c] - s))
            if receiving[c] < 0.0:
                receiving[c] = 0.0
        if step >= last_departure and occupied < 1e-9:
            break
        # 3a. within-link boundaries (1x1): the share of the upstream cell that moves on
        for m in range(internal_up.shape[0]):
            u = internal_up[m]
            y = min(sending[u], receiving[internal_down[m]])
            flows_down[u] = y > EPS
            if flows_down[u]:
                share_down[u] = y / total[u]
        # 3b. nodes (one set of buffers for all nodes: node k uses their leading n_in x n_out)
        for k in range(n_nodes):
            i0, i1 = node_in_ptr[k], node_in_ptr[k + 1]
            j0, j1 = node_out_ptr[k], node_out_ptr[k + 1]
            n_in, n_out = i1 - i0, j1 - j0
            any_demand = False
            for ii in range(n_in):
                ci = node_in[i0 + ii]
                if total[ci] > EPS and sending[ci] > EPS:
                    any_demand = True
            if not any_demand:
                for ii in range(n_in):
                    clear_outflow(node_in[i0 + ii], slot_ptr, outflow_set, node_outflow)
                continue
            upstream_congested = False
            for ii in range(n_in):
                ci = node_in[i0 + ii]
                if total[ci] > cell_critical[ci]:
                    upstream_congested = True
            for jj in range(n_out):
                cj = node_out[j0 + jj]
                receiving_buf[jj] = np.inf if cj < 0 else receiving[cj]
                # capacity drop: a queue upstream is discharged at the lower rate
                if cj >= 0 and upstream_congested and cell_discharge[cj] < receiving_buf[jj]:
                    receiving_buf[jj] = cell_discharge[cj]
            for ii in range(n_in):
                ci = node_in[i0 + ii]
                priority_buf[ii] = max(cell_capacity[ci], EPS)
                sending_buf[ii] = 0.0
                for jj in range(n_out):
                    turning_buf[ii, jj] = 0.0
                if total[ci] > EPS and sending[ci] > EPS:
                    sending_buf[ii] = sending[ci]
                    b0, b1 = slot_ptr[ci], slot_ptr[ci + 1]
                    add_turning(n[b0:b1], slot_turn[b0:b1], total[ci], turning_buf[ii])
            m0 = node_movement_ptr[k]
            capped = node_movement_ptr[k + 1] > m0
            if n_in == 1 and n_out == 1:
                if capped:
                    flows_buf[0, 0] = min(sending_buf[0], receiving_buf[0] / node_weight[m0],
                                          movement_capacity(node_movement, node_signal,
                                                            node_green, m0, step))
                else:
                    flows_buf[0, 0] = min(sending_buf[0], receiving_buf[0])
            else:
                if capped:
                    for ii in range(n_in):
                        for jj in range(n_out):
                            movement_buf[ii, jj] = movement_capacity(
                                node_movement, node_signal, node_green, m0 + ii * n_out + jj,
                                step)
                            weight_buf[ii, jj] = node_weight[m0 + ii * n_out + jj]
                    node_flows_block(n_in, n_out, sending_buf, turning_buf, priority_buf,
                                     receiving_buf, flows_buf, demand_buf, supply_buf,
                                     active_buf, movement_buf, weight_buf)
                else:
                    node_flows_block(n_in, n_out, sending_buf, turning_buf, priority_buf,
                                     receiving_buf, flows_buf, demand_buf, supply_buf,
                                     active_buf, None, None)
            # 4. split every turning flow over the paths making that turn (occupancy shares)
            for ii in range(n_in):
                ci = node_in[i0 + ii]
                if sending_buf[ii] <= 0.0:
                    clear_outflow(ci, slot_ptr, outflow_set, node_outflow)
                    continue
                node_out_of[ci] = True
                outflow_set[ci] = True
                for jj in range(n_out):
                    denominator_buf[jj] = turning_buf[ii, jj] * total[ci]
                b0, b1 = slot_ptr[ci], slot_ptr[ci + 1]
                split_outflow(n[b0:b1], slot_turn[b0:b1], flows_buf[ii], denominator_buf,
                              node_outflow[b0:b1])
            # (every outgoing cell: one that gets nothing is updated by 0.0, which changes no bit)
            for jj in range(n_out):
                if node_out[j0 + jj] >= 0:
                    node_into[node_out[j0 + jj]] = True
        for i in sink_slots:
            arrived[step + 1, slot_path[i]] += node_outflow[i]
        # 5. apply and count, link by link from its last cell up: a cell's update reads the
        # old state of the cell upstream of it, whose slots line up with its own (offset up)
        for link in range(n_links):
            first, last = link_first_cell[link], link_last_cell[link]
            for c in range(last, first - 1, -1):
                into = node_into[c] if c == first else flows_down[c - 1]
                out_of = node_out_of[c] if c == last else flows_down[c]
                if not (into or out_of):
                    continue  # nothing moves: state, total and counts stay as they are
                b0, b1 = slot_ptr[c], slot_ptr[c + 1]
                up = slot_ptr[c - 1] - b0 if c > first else 0
                # a share of 0.0 adds an exact 0.0: the same as no flow
                share_in = share_down[c - 1] if c > first and into else 0.0
                share_out = share_down[c] if c < last and out_of else 0.0
                if first < c < last:  # inside a link: no node flows, no counts
                    cell = n[b0:b1]
                    move_inside(cell, n[b0 + up:b1 + up], share_in, share_out)
                    total[c] = ordered_sum(cell)
                    continue
                s = 0.0
                in_c = 0.0
                out_c = 0.0
                for i in range(b0, b1):
                    if c == first:
                        f_in = node_outflow[previous[i]]
                    else:
                        f_in = n[i + up] * share_in
                    if c == last:
                        f_out = node_outflow[i]
                    else:
                        f_out = n[i] * share_out
                    value = n[i] + f_in - f_out
                    n[i] = value if value > 0.0 else 0.0
                    in_c += f_in
                    out_c += f_out
                    s += n[i]
                total[c] = s
                if c == first:
                    entered[step + 1, link] += in_c
                    node_into[c] = False
                if c == last:
                    exited[step + 1, link] += out_c
                    node_out_of[c] = False
        if record_cells:
            occupancy[step + 1] = total
    else:
        step = n_steps
    return entered, exited, arrived, step, occupancy


@njit(cache=True, error_model="numpy", inline="always")
def movement_capacity(capacity, signal, green, m, step):
    """Capacity of movement entry ``m`` in ``step``, veh per step: a signalised movement's
    saturation capacity times its share of green in the step (the schedule covers the
    scenario's cut-off; a longer run keeps its last step's share), else the constant."""
    row = signal[m]
    if row < 0:
        return capacity[m]
    return capacity[m] * green[row, min(step, green.shape[1] - 1)]


@njit(cache=True, error_model="numpy")
def move_inside(cell, upstream, share_in, share_out):
    """One step of a cell inside a link, in place: every slot gains ``share_in`` of the same
    path's slot in ``upstream`` (the cell before it, old values) and loses ``share_out`` of its
    own, clipped at 0 (a rounding guard). Both are (width,) views, veh; shares are 0.0 when
    nothing crosses. No sum here, so the loop is vectorised (each slot's arithmetic unchanged).
    """
    for q in range(cell.shape[0]):
        value = cell[q] + upstream[q] * share_in - cell[q] * share_out
        cell[q] = value if value > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def ordered_sum(values):
    """Sum of ``values`` in index order (the order every cell total is defined by), veh."""
    s = 0.0
    for q in range(values.shape[0]):
        s += values[q]
    return s


@njit(cache=True)
def previous_slots(next_slot):
    """(S,) the slot each slot's vehicles come from (same path, the cell before), or S for
    the slots of origin queues (filled by departures)."""
    n_slots = next_slot.shape[0]
    previous = np.full(n_slots, n_slots, dtype=np.int64)
    for i in range(n_slots):
        if next_slot[i] >= 0:
            previous[next_slot[i]] = i
    return previous


@njit(cache=True, error_model="numpy")
def add_turning(cell, turns, total, turning):
    """Add the occupancy shares ``cell[q] / total`` of one incoming cell's slots (veh / veh) to
    ``turning[turns[q]]``, in slot order; an empty slot would add an exact 0.0 (skipped)."""
    for q in range(cell.shape[0]):
        if cell[q] > 0.0:
            turning[turns[q]] += cell[q] / total


@njit(cache=True, error_model="numpy")
def split_outflow(cell, turns, flows, denominators, out):
    """Each slot's share of its turn's flow, ``flows[t] * cell[q] / denominators[t]`` (veh per
    step) with t = ``turns[q]`` and ``denominators[t]`` = turning fraction x cell total, into
    ``out`` (0.0 for an empty slot)."""
    for q in range(cell.shape[0]):
        t = turns[q]
        out[q] = flows[t] * cell[q] / denominators[t] if cell[q] > 0.0 else 0.0


@njit(cache=True)
def clear_outflow(cell, slot_ptr, outflow_set, node_outflow):
    """Zero the node outflow of ``cell``'s slots if a previous step set it."""
    if outflow_set[cell]:
        node_outflow[slot_ptr[cell]:slot_ptr[cell + 1]] = 0.0
        outflow_set[cell] = False
