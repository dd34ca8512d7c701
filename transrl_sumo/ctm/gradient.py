"""Exact gradient of the CTM loading's total travel time by an adjoint (reverse) pass.

TTT (veh·s, :attr:`~transrl_sumo.ctm.loading.CTMResult.ttt`) depends on the departures per step
and path, which are linear in the vehicles per OD and interval times the path ratios
(:func:`~transrl_sumo.ctm.loading.departures_per_step`). :func:`ttt_gradient` returns
dTTT/d(ratio) per OD, interval and path, dTTT/d(vehicles) per OD and interval and
dTTT/d(departures) per step and path, exact (to rounding) for the loading of
:func:`~transrl_sumo.ctm.kernel.run_ctm` on the piece that contains the point: the loading is
continuous and piecewise smooth, with kinks where a min operator or a node-model decision
switches branch; within a piece it is not linear (the FIFO shares ``n_s / T_c`` are rational).

The step, as differentiated. With ``m`` the slots after the step's departures, ``T_c`` the
total of cell c and ``y_c`` its outflow (within-link boundary ``min(S_up, R_down)``, or the
node model's flow of the inflow), FIFO makes every slot of a cell leave in the same proportion
``g_c = y_c / T_c`` (the kernel's ``flows_ij n_s / (beta_ij T_c)`` is ``n_s q_i / T_c``), so

    n'_s = m_s (1 - g_c) + m_up(s) g_up,     arrivals_p += m_s g_c (last slot of path p),

and the reverse step is ``lambda_s = lambda'_s + g_c (lambda'_next(s) - lambda'_s) + dT/dm``
terms: the adjoint of g_c, ``sum_s m_s (lambda'_next(s) - lambda'_s)``, flows back through
``y_c / T_c`` into sending S, receiving R, the turn demands ``D_ij = S_i N_ij / T_i`` (N_ij: the
slots of inflow i turning to j) and the totals. The node model
(:func:`~transrl_sumo.ctm.node_model.node_flows_block`, turn capacities and merge weights
included) is
differentiated in forward mode inside its own algorithm: the same steps on the same values
(every branch decision is the kernel's), each quantity carrying its derivative with respect to
the node's inputs ``(D_ij, R_j)``; its Jacobian is then transposed. TTT =
``dt sum_r w_r (departed_r - arrived_r)`` (trapezoid weights) gives the arrivals' adjoint
``-dt (steps - k - 1/2)`` at step k and each departure's direct term ``+dt (steps - k - 1/2)``.

Rules at the kinks (at a kink the derivative of one piece is returned):

* ``min(a, b)``: the branch the kernel computes, the first argument on a tie (``a <= b``);
  the same for the node model's comparisons (demand- vs supply-constrained, which constraint
  binds).
* The capacity drop (a link's discharge applies while an upstream cell is above critical
  occupancy) is a switch of the kernel's state, held as the kernel decides it: the loading
  is discontinuous there, and a standing queue holds its cell at the threshold, so a point
  with a drop often lies on switches; the gradient is then a one-sided derivative (tested:
  on such a point one ratio's TTT jumps by 389 veh·s to one side).
* The number of simulated steps (the loading stops once the network is empty after the last
  departure) is held fixed; the clip of a slot at 0 (a rounding guard) is the identity.
* Empty cells (a cell whose outflow the kernel skips: no flow above ``EPS``) take the limit of
  a vanishing occupancy: their first vehicles leave at the free-flow sending rate ``v dt / L``
  if the receiving of their next cell (for a node inflow: of the slot's turn) and their own
  capacity are above ``EPS``, else not at all, and at a node they take their (infinitesimal)
  demand from the supply the other inflows see. So a path with ratio 0, or an interval with no
  demand, has the derivative of its first vehicles (right derivative), not 0. A turn that no
  vehicle takes stays out of the node's constraints (the FIFO blocking of a jammed turn by
  an infinitesimal share is a discontinuity, not a kink: not differentiated).

Compiled with numba (``error_model="numpy"``, as the kernel: every division is guarded), the
helpers of one step inlined into the two passes.

Memory (checkpointing): the forward pass keeps the slot state of every K-th step
(``checkpoint_every``); the backward pass recomputes each segment of K steps forward from its
checkpoint, keeps those K states and runs back through them. Memory is ``(steps / K + K) x
slots`` float64 plus the (steps + 1, paths) arrivals the TTT needs; work is one forward pass,
the recomputation ((K - 1) / K of one more) and one reverse pass. Default
(:func:`default_checkpoint_every`): K = 1 (every state stored, nothing recomputed) while all
states fit in :data:`STATE_BYTES` (1 GiB), else K = ``ceil(sqrt(steps))``. The gradient does not
depend on K (the recomputation is deterministic: the same bits).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from transrl_sumo.ctm.kernel import CTMArrays, movement_capacity
from transrl_sumo.ctm.loading import departures_per_step, only_paths_with_demand
from transrl_sumo.ctm.network import CTMNetwork, check_network_memory, cutoff_steps, demand_steps
from transrl_sumo.ctm.node_model import EPS, node_flows_block


@dataclass(frozen=True)
class TTTGradient:
    """TTT of one loading and its derivatives (veh·s per unit of each input).

    Attributes:
        ttt: total travel time, veh·s (as :func:`~transrl_sumo.ctm.loading.load` computes it).
        ratios: per OD, (intervals, n_paths) dTTT / d(path ratio), veh·s per unit ratio (the
            interval's vehicles of the OD times the path's dTTT per vehicle).
        vehicles: (n_ods, intervals) dTTT / d(vehicles of the OD in the interval), s per
            vehicle, at fixed ratios.
        departures: (demand steps, P) dTTT / d(departures of the step and path), s per vehicle.
        steps: simulated steps (held fixed, see the module docstring).
        checkpoint_every: K, steps between stored states.
    """

    ttt: float
    ratios: list[np.ndarray]
    vehicles: np.ndarray
    departures: np.ndarray
    steps: int
    checkpoint_every: int


def departure_matrix(network: CTMNetwork) -> np.ndarray:
    """(demand steps, intervals) matrix M of the linear map of
    :func:`~transrl_sumo.ctm.loading.departures_per_step`: a path's departures per step are
    ``M @ per_interval`` (vehicles of its OD per interval times its ratio)."""
    timing = network.scenario.timing
    dt = network.config.dt
    return _departure_matrix(timing.intervals, float(timing.interval), float(timing.horizon),
                             float(dt), demand_steps(timing, dt)).copy()


@functools.lru_cache(maxsize=16)
def _departure_matrix(intervals: int, interval: float, horizon: float, dt: float,
                      steps: int) -> np.ndarray:
    """:func:`departure_matrix` of a timing (s) and step (s), computed once per timing."""
    knots = np.arange(intervals + 1) * interval
    grid = np.minimum(np.arange(steps + 1) * dt, horizon)
    # cumulative = L @ per_interval, L (intervals + 1, intervals): row r sums the first r
    lower = np.tril(np.ones((intervals + 1, intervals)), k=-1)
    # np.interp is linear in the values at the knots: apply it to unit vectors
    at_grid = np.stack([np.interp(grid, knots, unit) for unit in np.eye(intervals + 1)], axis=1)
    matrix = np.diff(at_grid @ lower, axis=0)
    matrix.flags.writeable = False
    return matrix


#: Memory, bytes, up to which the backward pass stores the state of every step (K = 1: no
#: recomputation); above it the states of every K-th step, K = ceil(sqrt(steps)).
STATE_BYTES = 2**30


def default_checkpoint_every(n_steps: int, n_slots: int) -> int:
    """K for a loading of ``n_steps`` steps over ``n_slots`` slots: 1 if ``n_steps + 1``
    slot states of float64 fit in :data:`STATE_BYTES`, else ``ceil(sqrt(n_steps))`` (memory
    ``(steps / K + K) x slots`` values, about ``2 sqrt(steps)`` states, for one more forward
    pass of work)."""
    if (n_steps + 1) * n_slots * 8 <= STATE_BYTES:
        return 1
    return max(1, math.ceil(math.sqrt(n_steps)))


def ttt_gradient(network: CTMNetwork, vehicles: np.ndarray, ratios: list[np.ndarray],
                 checkpoint_every: int | None = None,
                 wanted: np.ndarray | None = None) -> TTTGradient:
    """TTT of :func:`~transrl_sumo.ctm.loading.load` and its exact gradient (see the module
    docstring for the rules at kinks and for the memory).

    Args:
        vehicles: (n_ods, intervals) vehicles per OD and demand interval.
        ratios: per OD, (intervals, n_paths) path ratios.
        checkpoint_every: K >= 1, steps between stored states (default
            :func:`default_checkpoint_every`).
        wanted: (P,) bool, the paths (``network`` order) whose derivatives are needed (default:
            all). A path neither wanted nor carrying a departure is left out of the passes
            (its slots stay empty: no other derivative changes) and its derivatives read 0;
            on a large network most paths are such (the unused alternatives of uncontrolled
            ODs), and leaving them out is most of the gradient's time.

    Raises:
        ScenarioError: if the loading's per-step arrays would exceed the memory limit.
        ValueError: if ``checkpoint_every`` < 1 or ``wanted`` has the wrong shape.
    """
    vehicles = np.asarray(vehicles, dtype=float)
    departures, arrived, steps, d_departures, every = _gradient(
        network, vehicles, ratios, checkpoint_every, 1.0, None, None, wanted)
    dt = network.config.dt
    rows = steps + 1
    departed = np.concatenate(([0.0], np.cumsum(departures.sum(axis=1))))
    if len(departed) < rows:
        departed = np.concatenate((departed, np.full(rows - len(departed), departed[-1])))
    in_system = departed[:rows] - arrived[:rows].sum(axis=1)
    ttt = float(dt * (in_system[:-1] + in_system[1:]).sum() / 2.0)
    d_ratios, d_vehicles = _per_interval(network, vehicles, ratios, d_departures)
    return TTTGradient(ttt=ttt, ratios=d_ratios, vehicles=d_vehicles, departures=d_departures,
                       steps=int(steps), checkpoint_every=int(every))


@dataclass(frozen=True)
class CountGradient:
    """Derivatives of a weighted sum of cumulative link counts (:func:`count_gradient`).

    Attributes:
        ratios: per OD, (intervals, n_paths) dJ / d(path ratio), J's unit per unit ratio.
        vehicles: (n_ods, intervals) dJ / d(vehicles of the OD in the interval) at fixed ratios.
        departures: (demand steps, P) dJ / d(departures of the step and path).
        steps: simulated steps (held fixed).
    """

    ratios: list[np.ndarray]
    vehicles: np.ndarray
    departures: np.ndarray
    steps: int


def count_gradient(network: CTMNetwork, vehicles: np.ndarray, ratios: list[np.ndarray],
                   entered_weights: np.ndarray | None = None,
                   exited_weights: np.ndarray | None = None,
                   checkpoint_every: int | None = None) -> CountGradient:
    """Exact gradient of ``J = sum(entered_weights * entered) + sum(exited_weights * exited)``,
    ``entered`` / ``exited`` the cumulative counts of :func:`~transrl_sumo.ctm.loading.load`
    (rows: steps 0.. of the cut-off, columns: road links in ``network.link_ids`` order, then
    origin queues), the weights of shape (cutoff steps + 1, L + O). Rows after the loading
    stopped (the network empty) hold the last counts. A count over rows (r0, r1] of link l is
    weight +1 at (r1, l) and -1 at (r0, l); a least-squares loss's gradient is this with the
    weights ``2 (estimate - observed)`` of each count. Same rules at kinks as
    :func:`ttt_gradient`.

    Raises:
        ValueError: if a weight array has the wrong shape.
    """
    vehicles = np.asarray(vehicles, dtype=float)
    shape = (cutoff_steps(network.scenario.timing, network.config.dt) + 1,
             len(network.arrays.links.first_cell))
    flows = []
    for name, weights in (("entered_weights", entered_weights),
                          ("exited_weights", exited_weights)):
        if weights is None:
            weights = np.zeros(shape)
        weights = np.asarray(weights, dtype=float)
        if weights.shape != shape:
            raise ValueError(f"{name} must have shape {shape}, got {weights.shape}")
        # a flow in step k adds to every cumulative row r > k: its weight is sum_{r > k} W_r
        flows.append(np.ascontiguousarray(np.cumsum(weights[::-1], axis=0)[::-1][1:]))
    _, _, steps, d_departures, _ = _gradient(network, vehicles, ratios, checkpoint_every, 0.0,
                                             flows[0], flows[1])
    d_ratios, d_vehicles = _per_interval(network, vehicles, ratios, d_departures)
    return CountGradient(ratios=d_ratios, vehicles=d_vehicles, departures=d_departures,
                         steps=int(steps))


def _gradient(network, vehicles, ratios, checkpoint_every, ttt_scale, entry_flow_weight,
              exit_flow_weight, wanted=None):
    """(departures, cumulative arrivals, steps, dJ / d departures, K) of the objective
    ``ttt_scale`` TTT + the link-flow terms (per-step weights, None: none), over the paths
    ``wanted`` or with a departure (``wanted`` None: every path)."""
    check_network_memory(network, record_cells=False)
    dt = network.config.dt
    departures = departures_per_step(network, vehicles, ratios)
    n_steps = cutoff_steps(network.scenario.timing, dt)
    arrays = network.arrays  # every path keeps its slots: a zero ratio has a gradient too
    if wanted is not None:
        wanted = np.asarray(wanted, dtype=bool)
        if wanted.shape != (network.n_paths,):
            raise ValueError(f"wanted must have shape ({network.n_paths},), got {wanted.shape}")
        arrays = only_paths_with_demand(arrays, wanted | (departures > 0.0).any(axis=0))
    if checkpoint_every is None:
        checkpoint_every = default_checkpoint_every(n_steps, len(arrays.slots.path))
    if checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be at least 1, got {checkpoint_every}")
    if entry_flow_weight is None:
        entry_flow_weight = exit_flow_weight = np.zeros((0, 0))
        entry_link = exit_link = np.zeros(0, dtype=np.int64)
    else:
        entry_link, exit_link = _count_links(arrays)
    arrived, steps, checkpoints = _forward(arrays, departures, n_steps, checkpoint_every)
    d_departures = _backward(arrays, departures, steps, checkpoints, checkpoint_every, dt,
                             ttt_scale, entry_flow_weight, exit_flow_weight, entry_link,
                             exit_link)
    return departures, arrived, steps, d_departures, checkpoint_every


def _count_links(arrays: CTMArrays) -> tuple[np.ndarray, np.ndarray]:
    """Per slot, the link (count column) its outflow enters and the one it leaves; -1 where
    the outflow stays inside a link (or, for entries, goes into a sink)."""
    links = arrays.links
    slots = arrays.slots
    cell_of_slot = np.repeat(np.arange(len(slots.cell_ptr) - 1), np.diff(slots.cell_ptr))
    n_cells = len(slots.cell_ptr) - 1
    link_of_last = np.full(n_cells, -1, dtype=np.int64)
    link_of_last[links.last_cell] = np.arange(len(links.last_cell))
    link_of_first = np.full(n_cells, -1, dtype=np.int64)
    link_of_first[links.first_cell] = np.arange(len(links.first_cell))
    exit_link = link_of_last[cell_of_slot]
    entry_link = np.full(len(slots.path), -1, dtype=np.int64)
    crossing = (exit_link >= 0) & (slots.next >= 0)
    entry_link[crossing] = link_of_first[cell_of_slot[slots.next[crossing]]]
    return entry_link, exit_link


def _per_interval(network: CTMNetwork, vehicles: np.ndarray, ratios: list[np.ndarray],
                  d_departures: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """dJ / d departures -> (per OD dJ / d ratios, dJ / d vehicles per OD and interval)."""
    timing = network.scenario.timing
    dt = network.config.dt
    matrix = _departure_matrix(timing.intervals, float(timing.interval), float(timing.horizon),
                               float(dt), demand_steps(timing, dt))
    per_interval = matrix.T @ d_departures  # (intervals, P)
    d_ratios = []
    d_vehicles = np.zeros_like(vehicles)
    for od in range(len(network.scenario.ods)):
        columns = np.flatnonzero(network.path_od == od)
        order = network.path_index[columns]
        g = np.zeros((vehicles.shape[1], len(columns)))
        g[:, order] = per_interval[:, columns]
        r = np.asarray(ratios[od], dtype=float)
        d_ratios.append(vehicles[od][:, None] * g)
        d_vehicles[od] = (r * g).sum(axis=1)
    return d_ratios, d_vehicles


# --- compiled passes -----------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _node_sizes(arrays):
    """Largest n_in, n_out over the nodes (at least 1)."""
    in_ptr, out_ptr = arrays.nodes.in_ptr, arrays.nodes.out_ptr
    max_in, max_out = 1, 1
    for k in range(in_ptr.shape[0] - 1):
        max_in = max(max_in, in_ptr[k + 1] - in_ptr[k])
        max_out = max(max_out, out_ptr[k + 1] - out_ptr[k])
    return max_in, max_out


@njit(cache=True, error_model="numpy")
def _cell_of_slot(arrays):
    ptr = arrays.slots.cell_ptr
    out = np.empty(arrays.slots.path.shape[0], dtype=np.int64)
    for c in range(ptr.shape[0] - 1):
        for i in range(ptr[c], ptr[c + 1]):
            out[i] = c
    return out


@njit(cache=True, error_model="numpy", inline="always")
def _set_capacity(arrays, step, capacity):
    """Cell capacities of ``step`` (incidents), as the kernel sets them."""
    cell_capacity = arrays.cells.capacity
    inc = arrays.incidents
    for e in range(inc.first_cell.shape[0]):
        factor = inc.factor[e] if inc.start[e] <= step < inc.end[e] else 1.0
        for c in range(inc.first_cell[e], inc.last_cell[e] + 1):
            capacity[c] = cell_capacity[c] * factor


@njit(cache=True, error_model="numpy", inline="always")
def _totals_and_rates(arrays, n, capacity, total, sending, receiving):
    """Totals (slots summed in path order, as the kernel), sending and receiving; returns the
    occupancy summed over cells."""
    cells = arrays.cells
    ptr = arrays.slots.cell_ptr
    occupied = 0.0
    for c in range(cells.send.shape[0]):
        s = 0.0
        for i in range(ptr[c], ptr[c + 1]):
            s += n[i]
        total[c] = s
        occupied += s
        sending[c] = min(cells.send[c] * s, capacity[c])
        receiving[c] = min(capacity[c], cells.recv[c] * (cells.storage[c] - s))
        if receiving[c] < 0.0:
            receiving[c] = 0.0
    return occupied


@njit(cache=True, error_model="numpy", inline="always")
def _node_inputs(arrays, k, n, total, sending, receiving, sending_buf, priority_buf,
                 turning_buf, receiving_buf, from_cell):
    """The kernel's node inputs at node k; ``from_cell[jj]``: the receiving is the outgoing
    cell's (not a sink's, not the capacity drop's constant). Returns whether any inflow has
    demand."""
    cells = arrays.cells
    nodes = arrays.nodes
    slot_ptr, slot_turn = arrays.slots.cell_ptr, arrays.slots.turn
    i0, i1 = nodes.in_ptr[k], nodes.in_ptr[k + 1]
    j0, j1 = nodes.out_ptr[k], nodes.out_ptr[k + 1]
    n_in, n_out = i1 - i0, j1 - j0
    any_demand = False
    upstream_congested = False
    for ii in range(n_in):
        ci = nodes.in_cells[i0 + ii]
        if total[ci] > EPS and sending[ci] > EPS:
            any_demand = True
        if total[ci] > cells.critical[ci]:
            upstream_congested = True
    for jj in range(n_out):
        cj = nodes.out_cells[j0 + jj]
        receiving_buf[jj] = np.inf if cj < 0 else receiving[cj]
        from_cell[jj] = cj >= 0
        if cj >= 0 and upstream_congested and cells.discharge[cj] < receiving_buf[jj]:
            receiving_buf[jj] = cells.discharge[cj]
            from_cell[jj] = False
    for ii in range(n_in):
        ci = nodes.in_cells[i0 + ii]
        priority_buf[ii] = max(cells.capacity[ci], EPS)
        sending_buf[ii] = 0.0
        for jj in range(n_out):
            turning_buf[ii, jj] = 0.0
        if total[ci] > EPS and sending[ci] > EPS:
            sending_buf[ii] = sending[ci]
            for i in range(slot_ptr[ci], slot_ptr[ci + 1]):
                if n[i] > 0.0:
                    turning_buf[ii, slot_turn[i]] += n[i] / total[ci]
    return any_demand


@njit(cache=True, error_model="numpy", inline="always")
def _node_values(arrays, k, step, n_in, n_out, sending_buf, turning_buf, priority_buf,
                 receiving_buf, flows_buf, demand_buf, supply_buf, active_buf, movement_buf,
                 weight_buf):
    """The kernel's node flows (same calls, same arithmetic)."""
    mov = arrays.movements
    m0 = mov.ptr[k]
    capped = mov.ptr[k + 1] > m0
    if n_in == 1 and n_out == 1:
        if capped:
            flows_buf[0, 0] = min(sending_buf[0], receiving_buf[0] / mov.weight[m0],
                                  movement_capacity(mov.capacity, mov.signal, mov.green, m0,
                                                    step))
        else:
            flows_buf[0, 0] = min(sending_buf[0], receiving_buf[0])
    elif capped:
        for ii in range(n_in):
            for jj in range(n_out):
                movement_buf[ii, jj] = movement_capacity(mov.capacity, mov.signal, mov.green,
                                                         m0 + ii * n_out + jj, step)
                weight_buf[ii, jj] = mov.weight[m0 + ii * n_out + jj]
        node_flows_block(n_in, n_out, sending_buf, turning_buf, priority_buf, receiving_buf,
                         flows_buf, demand_buf, supply_buf, active_buf, movement_buf,
                         weight_buf)
    else:
        node_flows_block(n_in, n_out, sending_buf, turning_buf, priority_buf, receiving_buf,
                         flows_buf, demand_buf, supply_buf, active_buf, None, None)


@njit(cache=True, error_model="numpy", inline="always")
def _advance(arrays, n, step, departures, capacity, total, sending, receiving, share_down,
             flows_down, node_outflow, node_inflow, node_out_of, node_into, arrivals, bufs):
    """One step of the kernel on the slot state ``n`` (in place), without counts; adds the
    step's arrivals per path to ``arrivals``. Returns False where the kernel stops (network
    empty after the last departure) before moving anything."""
    (sending_buf, priority_buf, active_buf, receiving_buf, supply_buf, turning_buf, flows_buf,
     demand_buf, movement_buf, weight_buf, from_cell) = bufs
    links, nodes = arrays.links, arrays.nodes
    slot_ptr, slot_path = arrays.slots.cell_ptr, arrays.slots.path
    slot_next, slot_turn = arrays.slots.next, arrays.slots.turn
    queue_slot = arrays.paths.queue_slot
    _set_capacity(arrays, step, capacity)
    last_departure = departures.shape[0]
    if step < last_departure:
        for p in range(departures.shape[1]):
            d = departures[step, p]
            if d > 0.0:
                n[queue_slot[p]] += d
    occupied = _totals_and_rates(arrays, n, capacity, total, sending, receiving)
    if step >= last_departure and occupied < 1e-9:
        return False
    internal_up, internal_down = links.internal_up, links.internal_down
    for m in range(internal_up.shape[0]):
        u = internal_up[m]
        y = min(sending[u], receiving[internal_down[m]])
        flows_down[u] = y > EPS
        if flows_down[u]:
            share_down[u] = y / total[u]
    for k in range(nodes.in_ptr.shape[0] - 1):
        i0 = nodes.in_ptr[k]
        j0 = nodes.out_ptr[k]
        n_in, n_out = nodes.in_ptr[k + 1] - i0, nodes.out_ptr[k + 1] - j0
        if not _node_inputs(arrays, k, n, total, sending, receiving, sending_buf, priority_buf,
                            turning_buf, receiving_buf, from_cell):
            continue
        _node_values(arrays, k, step, n_in, n_out, sending_buf, turning_buf, priority_buf,
                     receiving_buf, flows_buf, demand_buf, supply_buf, active_buf, movement_buf,
                     weight_buf)
        for ii in range(n_in):
            ci = nodes.in_cells[i0 + ii]
            if sending_buf[ii] <= 0.0:
                continue
            node_out_of[ci] = True
            for i in range(slot_ptr[ci], slot_ptr[ci + 1]):
                if n[i] <= 0.0:
                    continue
                jj = slot_turn[i]
                f = flows_buf[ii, jj] * n[i] / (turning_buf[ii, jj] * total[ci])
                node_outflow[i] += f
                target = slot_next[i]
                if target < 0:
                    arrivals[slot_path[i]] += f
                else:
                    node_inflow[target] += f
                    node_into[nodes.out_cells[j0 + jj]] = True
    for link in range(links.first_cell.shape[0]):
        first, last = links.first_cell[link], links.last_cell[link]
        for c in range(last, first - 1, -1):
            into = node_into[c] if c == first else flows_down[c - 1]
            out_of = node_out_of[c] if c == last else flows_down[c]
            if not (into or out_of):
                continue
            b0, b1 = slot_ptr[c], slot_ptr[c + 1]
            up = slot_ptr[c - 1] - b0 if c > first else 0
            share_in = share_down[c - 1] if c > first and into else 0.0
            share_out = share_down[c] if c < last and out_of else 0.0
            for i in range(b0, b1):
                if c == first:
                    f_in = node_inflow[i]
                    node_inflow[i] = 0.0
                else:
                    f_in = n[i + up] * share_in
                if c == last:
                    f_out = node_outflow[i]
                    node_outflow[i] = 0.0
                else:
                    f_out = n[i] * share_out
                value = n[i] + f_in - f_out
                n[i] = value if value > 0.0 else 0.0
            if c == first:
                node_into[c] = False
            if c == last:
                node_out_of[c] = False
    return True


@njit(cache=True, error_model="numpy")
def _work(arrays, n_paths):
    """Work arrays shared by the forward and backward passes."""
    n_cells = arrays.cells.send.shape[0]
    n_slots = arrays.slots.path.shape[0]
    max_in, max_out = _node_sizes(arrays)
    bufs = (np.zeros(max_in), np.zeros(max_in), np.zeros(max_in, dtype=np.bool_),
            np.zeros(max_out), np.zeros(max_out), np.zeros((max_in, max_out)),
            np.zeros((max_in, max_out)), np.zeros((max_in, max_out)),
            np.full((max_in, max_out), np.inf), np.ones((max_in, max_out)),
            np.zeros(max_out, dtype=np.bool_))
    return (arrays.cells.capacity.copy(), np.zeros(n_cells), np.zeros(n_cells),
            np.zeros(n_cells), np.zeros(n_cells), np.zeros(n_cells, dtype=np.bool_),
            np.zeros(n_slots), np.zeros(n_slots), np.zeros(n_cells, dtype=np.bool_),
            np.zeros(n_cells, dtype=np.bool_), bufs)


@njit(cache=True, error_model="numpy")
def _forward(arrays, departures, n_steps, every):
    """Run the loading; returns cumulative arrivals (n_steps + 1, P), the simulated steps and
    the slot state at the start of steps 0, K, 2K, ... (before the step's departures)."""
    n_paths = departures.shape[1]
    n_slots = arrays.slots.path.shape[0]
    (capacity, total, sending, receiving, share_down, flows_down, node_outflow, node_inflow,
     node_out_of, node_into, bufs) = _work(arrays, n_paths)
    n = np.zeros(n_slots)
    arrived = np.zeros((n_steps + 1, n_paths))
    checkpoints = np.zeros((n_steps // every + 1, n_slots))
    step = 0
    arrivals = np.zeros(n_paths)
    for step in range(n_steps):
        if step % every == 0:
            checkpoints[step // every] = n
        arrivals[:] = 0.0
        if not _advance(arrays, n, step, departures, capacity, total, sending, receiving,
                        share_down, flows_down, node_outflow, node_inflow, node_out_of,
                        node_into, arrivals, bufs):
            break
        for p in range(n_paths):
            arrived[step + 1, p] = arrived[step, p] + arrivals[p]
    else:
        step = n_steps
    return arrived, step, checkpoints


@njit(cache=True, error_model="numpy", inline="always")
def _node_tangent(n_in, n_out, sending, turning, priority, receiving, flows, demand,
                  supply, active, movement, weight, capped, empty_seed, dbeta, dsupply, dweight,
                  dbest, dq):
    """:func:`~transrl_sumo.ctm.node_model.node_flows_block` (same values, same branches) with
    forward-mode derivatives with respect to ``x = (D_ij row by row, R_j)``, D_ij the demand of
    inflow i for turn j and R_j the receiving of outflow j. Writes ``dq[i, :]``, the derivative
    of inflow i's total flow (an inflow without demand, ``empty_seed[i]``, is treated as
    demand-constrained with infinitesimal demand: it takes its D_ij from the supply of the turns
    ``j`` with ``R_j > EPS``; its own flow is not in ``dq``). ``weight`` (merge weights) is read
    only where ``capped``."""
    nx = n_in * n_out + n_out
    for i in range(n_in):
        for x in range(nx):
            dq[i, x] = 0.0
    for j in range(n_out):
        for x in range(nx):
            dsupply[j, x] = 0.0
        dsupply[j, n_in * n_out + j] = 1.0
    # d beta_ij / d D_ij' = (delta_jj' - beta_ij) / S_i for an inflow with demand
    for i in range(n_in):
        for j in range(n_out):
            for x in range(nx):
                dbeta[i, j, x] = 0.0
            if sending[i] > EPS:
                for jp in range(n_out):
                    dbeta[i, j, i * n_out + jp] = -turning[i, j] / sending[i]
                dbeta[i, j, i * n_out + j] += 1.0 / sending[i]
    for i in range(n_in):
        if empty_seed[i]:
            for j in range(n_out):
                if receiving[j] > EPS:
                    dsupply[j, i * n_out + j] -= weight[i, j] if capped else 1.0
    if n_in == 1 and n_out == 1:
        w = weight[0, 0] if capped else 1.0
        flows[0, 0] = min(sending[0], receiving[0] / w)
        if capped and movement[0, 0] < flows[0, 0]:
            flows[0, 0] = movement[0, 0]
        elif sending[0] <= receiving[0] / w:
            dq[0, 0] = 1.0
        else:
            dq[0, 1] = 1.0 / w
        return
    for i in range(n_in):
        for j in range(n_out):
            flows[i, j] = 0.0
            demand[i, j] = sending[i] * turning[i, j]
    for j in range(n_out):
        supply[j] = receiving[j]
    for i in range(n_in):
        active[i] = sending[i] > EPS
    while True:
        best_j = -1
        best_i = -1
        best_a = np.inf
        for j in range(n_out):
            total = 0.0
            for x in range(nx):
                dweight[x] = 0.0
            for i in range(n_in):
                if active[i] and demand[i, j] > EPS:
                    w = weight[i, j] if capped else 1.0
                    total += priority[i] * turning[i, j] * w
                    for x in range(nx):
                        dweight[x] += priority[i] * dbeta[i, j, x] * w
            if total > 0.0:
                a = max(supply[j], 0.0) / total
                if a < best_a:
                    best_a = a
                    best_j = j
                    positive = 1.0 if supply[j] >= 0.0 else 0.0
                    for x in range(nx):
                        dbest[x] = (positive * dsupply[j, x] - a * dweight[x]) / total
        if capped:
            for i in range(n_in):
                if active[i]:
                    for j in range(n_out):
                        if demand[i, j] > movement[i, j] and demand[i, j] > EPS:
                            a = movement[i, j] / (priority[i] * turning[i, j])
                            if a < best_a:
                                best_a = a
                                best_j = j
                                best_i = i
                                for x in range(nx):
                                    dbest[x] = -a * dbeta[i, j, x] / turning[i, j]
        if best_j < 0:
            for i in range(n_in):
                if active[i]:
                    for j in range(n_out):
                        if demand[i, j] > EPS:
                            for jj in range(n_out):
                                flows[i, jj] = demand[i, jj]
                                dq[i, i * n_out + jj] = 1.0
                            break
            break
        any_demand_constrained = False
        for i in range(n_in):
            if active[i] and sending[i] <= best_a * priority[i] + EPS:
                any_demand_constrained = True
                active[i] = False
                for j in range(n_out):
                    w = weight[i, j] if capped else 1.0
                    flows[i, j] = demand[i, j]
                    supply[j] -= w * demand[i, j]  # w = 1.0 uncapped: the same bits
                    dq[i, i * n_out + j] = 1.0
                    dsupply[j, i * n_out + j] -= w
        if any_demand_constrained:
            continue
        for i in range(n_in):
            if active[i] and demand[i, best_j] > EPS and (best_i < 0 or i == best_i):
                active[i] = False
                q = best_a * priority[i]
                for x in range(nx):
                    dq[i, x] = priority[i] * dbest[x]
                for j in range(n_out):
                    w = weight[i, j] if capped else 1.0
                    flows[i, j] = q * turning[i, j]
                    supply[j] -= w * flows[i, j]
                    for x in range(nx):
                        dsupply[j, x] -= w * (priority[i] * dbest[x] * turning[i, j]
                                              + q * dbeta[i, j, x])


@njit(cache=True, error_model="numpy", inline="always")
def _reverse_step(arrays, step, m, lam_next, arrival_adjoint, out_adjoint, lam, capacity,
                  total, sending, receiving, g_slot, has_flow, gbar, tbar, sbar, rbar,
                  node_store, bufs, tangent_bufs, cell_of_slot):
    """Adjoint of one step: ``lam`` (adjoint of ``m``, the slots after the step's departures)
    from ``lam_next`` (adjoint of the slots after the step), the adjoint of every arrival of
    the step, ``arrival_adjoint`` (per path), and the direct adjoint of each slot's outflow of
    the step, ``out_adjoint`` (per slot: the objective's weight on the link counts it
    crosses)."""
    (sending_buf, priority_buf, active_buf, receiving_buf, supply_buf, turning_buf, flows_buf,
     demand_buf, movement_buf, weight_buf, from_cell) = bufs
    dbeta, dsupply, dweight, dbest, dq, empty_seed = tangent_bufs
    (j_ptr, t_ptr, store_j, store_turning, store_sending, store_recv, store_from,
     store_seed) = node_store
    cells, links, nodes = arrays.cells, arrays.links, arrays.nodes
    slot_ptr, slot_next, slot_turn = arrays.slots.cell_ptr, arrays.slots.next, arrays.slots.turn
    slot_path = arrays.slots.path
    n_cells = cells.send.shape[0]
    n_slots = m.shape[0]
    _set_capacity(arrays, step, capacity)
    _totals_and_rates(arrays, m, capacity, total, sending, receiving)
    for c in range(n_cells):
        has_flow[c] = False
        gbar[c] = 0.0
        tbar[c] = 0.0
        sbar[c] = 0.0
        rbar[c] = 0.0
    # 1. values: the share g leaving each cell (per slot), the node Jacobians
    internal_up, internal_down = links.internal_up, links.internal_down
    for mm in range(internal_up.shape[0]):
        u, d = internal_up[mm], internal_down[mm]
        y = min(sending[u], receiving[d])
        if total[u] > EPS:
            # the kernel moves nothing for y <= EPS, but y still depends on S and R
            has_flow[u] = True
            g = y / total[u] if y > EPS else 0.0
        else:
            g = cells.send[u] if capacity[u] > EPS and receiving[d] > EPS else 0.0
        for i in range(slot_ptr[u], slot_ptr[u + 1]):
            g_slot[i] = g
    mov = arrays.movements
    for k in range(nodes.in_ptr.shape[0] - 1):
        i0, j0 = nodes.in_ptr[k], nodes.out_ptr[k]
        n_in, n_out = nodes.in_ptr[k + 1] - i0, nodes.out_ptr[k + 1] - j0
        nx = n_in * n_out + n_out
        any_demand = _node_inputs(arrays, k, m, total, sending, receiving, sending_buf,
                                  priority_buf, turning_buf, receiving_buf, from_cell)
        for ii in range(n_in):
            ci = nodes.in_cells[i0 + ii]
            empty_seed[ii] = sending_buf[ii] <= 0.0 and capacity[ci] > EPS
        for jj in range(n_out):
            store_recv[j0 + jj] = receiving_buf[jj]
            store_from[j0 + jj] = from_cell[jj]
        for ii in range(n_in):
            store_sending[i0 + ii] = sending_buf[ii]
            store_seed[i0 + ii] = empty_seed[ii]
            for jj in range(n_out):
                store_turning[t_ptr[k] + ii * n_out + jj] = turning_buf[ii, jj]
        if any_demand:
            m0 = mov.ptr[k]
            capped = mov.ptr[k + 1] > m0
            if capped:
                for ii in range(n_in):
                    for jj in range(n_out):
                        movement_buf[ii, jj] = movement_capacity(
                            mov.capacity, mov.signal, mov.green, m0 + ii * n_out + jj, step)
                        weight_buf[ii, jj] = mov.weight[m0 + ii * n_out + jj]
            _node_tangent(n_in, n_out, sending_buf, turning_buf, priority_buf,
                          receiving_buf, flows_buf, demand_buf, supply_buf, active_buf,
                          movement_buf, weight_buf, capped, empty_seed, dbeta, dsupply,
                          dweight, dbest, dq)
            for ii in range(n_in):
                for x in range(nx):
                    store_j[j_ptr[k] + ii * nx + x] = dq[ii, x]
        for ii in range(n_in):
            ci = nodes.in_cells[i0 + ii]
            if any_demand and sending_buf[ii] > 0.0:
                q = 0.0
                for jj in range(n_out):
                    q += flows_buf[ii, jj]
                has_flow[ci] = True
                for i in range(slot_ptr[ci], slot_ptr[ci + 1]):
                    g_slot[i] = q / total[ci]
            else:
                for i in range(slot_ptr[ci], slot_ptr[ci + 1]):
                    g_slot[i] = (cells.send[ci] if empty_seed[ii]
                                 and receiving_buf[slot_turn[i]] > EPS else 0.0)
    # 2. the slots' own moves, and the adjoint of each cell's share
    for i in range(n_slots):
        target = slot_next[i]
        ahead = arrival_adjoint[slot_path[i]] if target < 0 else lam_next[target]
        diff = ahead + out_adjoint[i] - lam_next[i]
        lam[i] = lam_next[i] + g_slot[i] * diff
        c = cell_of_slot[i]
        if has_flow[c]:
            gbar[c] += m[i] * diff
    # 3. shares g = y / T -> outflows y and totals T; outflows -> S, R, node inputs
    for mm in range(internal_up.shape[0]):
        u, d = internal_up[mm], internal_down[mm]
        if has_flow[u]:
            ybar = gbar[u] / total[u]
            tbar[u] -= gbar[u] * g_slot[slot_ptr[u]] / total[u]
            if sending[u] <= receiving[d]:
                sbar[u] += ybar
            else:
                rbar[d] += ybar
    for k in range(nodes.in_ptr.shape[0] - 1):
        i0, j0 = nodes.in_ptr[k], nodes.out_ptr[k]
        n_in, n_out = nodes.in_ptr[k + 1] - i0, nodes.out_ptr[k + 1] - j0
        nx = n_in * n_out + n_out
        any_flow = False
        for ii in range(n_in):
            ci = nodes.in_cells[i0 + ii]
            if has_flow[ci]:
                any_flow = True
        if not any_flow:
            continue
        for x in range(nx):
            dweight[x] = 0.0  # reused: the adjoint of x
        for ii in range(n_in):
            ci = nodes.in_cells[i0 + ii]
            if has_flow[ci]:
                qbar = gbar[ci] / total[ci]
                tbar[ci] -= gbar[ci] * g_slot[slot_ptr[ci]] / total[ci]
                for x in range(nx):
                    dweight[x] += store_j[j_ptr[k] + ii * nx + x] * qbar
        for jj in range(n_out):
            if store_from[j0 + jj]:
                rbar[nodes.out_cells[j0 + jj]] += dweight[n_in * n_out + jj]
        for ii in range(n_in):
            ci = nodes.in_cells[i0 + ii]
            s_i = store_sending[i0 + ii]
            if s_i > 0.0:
                # D_ij = S_i N_ij / T_i
                for jj in range(n_out):
                    dbar = dweight[ii * n_out + jj]
                    beta = store_turning[t_ptr[k] + ii * n_out + jj]
                    sbar[ci] += dbar * beta
                    tbar[ci] -= dbar * s_i * beta / total[ci]
                for i in range(slot_ptr[ci], slot_ptr[ci + 1]):
                    lam[i] += dweight[ii * n_out + slot_turn[i]] * s_i / total[ci]
            elif store_seed[i0 + ii]:
                # an empty inflow: D_ij = (v dt / L) N_ij, taken from turns with R_j > EPS
                for i in range(slot_ptr[ci], slot_ptr[ci + 1]):
                    jj = slot_turn[i]
                    if store_recv[j0 + jj] > EPS:
                        lam[i] += dweight[ii * n_out + jj] * cells.send[ci]
    # 4. S = min(v dt / L T, Q dt), R = max(0, min(Q dt, w dt / L (kj L - T))) -> T; T -> slots
    for c in range(n_cells):
        if sbar[c] != 0.0 and cells.send[c] * total[c] <= capacity[c]:
            tbar[c] += sbar[c] * cells.send[c]
        if rbar[c] != 0.0:
            free = cells.recv[c] * (cells.storage[c] - total[c])
            if free >= 0.0 and not (capacity[c] <= free):
                tbar[c] -= rbar[c] * cells.recv[c]
    for i in range(n_slots):
        lam[i] += tbar[cell_of_slot[i]]


@njit(cache=True, error_model="numpy")
def _node_store(arrays):
    """Offsets and per-step storage of the node Jacobians and inputs."""
    nodes = arrays.nodes
    n_nodes = nodes.in_ptr.shape[0] - 1
    j_ptr = np.zeros(n_nodes + 1, dtype=np.int64)
    t_ptr = np.zeros(n_nodes + 1, dtype=np.int64)
    for k in range(n_nodes):
        n_in = nodes.in_ptr[k + 1] - nodes.in_ptr[k]
        n_out = nodes.out_ptr[k + 1] - nodes.out_ptr[k]
        j_ptr[k + 1] = j_ptr[k] + n_in * (n_in * n_out + n_out)
        t_ptr[k + 1] = t_ptr[k] + n_in * n_out
    n_in_all = nodes.in_cells.shape[0]
    n_out_all = nodes.out_cells.shape[0]
    return (j_ptr, t_ptr, np.zeros(j_ptr[n_nodes]), np.zeros(t_ptr[n_nodes]),
            np.zeros(n_in_all), np.zeros(n_out_all), np.zeros(n_out_all, dtype=np.bool_),
            np.zeros(n_in_all, dtype=np.bool_))


@njit(cache=True, error_model="numpy")
def _backward(arrays, departures, steps, checkpoints, every, dt, ttt_scale, entry_flow_weight,
              exit_flow_weight, entry_link, exit_link):
    """dJ / d departures (rows, P) of J = ``ttt_scale`` TTT + sum over steps and links of
    ``entry_flow_weight[step, l]`` x (vehicles entering l in the step) + the same for exits
    (weights of shape (steps, L + O), or (0, 0) for none; ``entry_link[i]`` / ``exit_link[i]``:
    the link slot i's outflow enters / leaves, -1 for none): reverse over the simulated steps,
    each segment of ``every`` steps recomputed forward from its checkpoint."""
    n_paths = departures.shape[1]
    n_slots = arrays.slots.path.shape[0]
    n_cells = arrays.cells.send.shape[0]
    rows = departures.shape[0]
    queue_slot = arrays.paths.queue_slot
    (capacity, total, sending, receiving, share_down, flows_down, node_outflow, node_inflow,
     node_out_of, node_into, bufs) = _work(arrays, n_paths)
    max_in, max_out = _node_sizes(arrays)
    max_x = max_in * max_out + max_out
    tangent_bufs = (np.zeros((max_in, max_out, max_x)), np.zeros((max_out, max_x)),
                    np.zeros(max_x), np.zeros(max_x), np.zeros((max_in, max_x)),
                    np.zeros(max_in, dtype=np.bool_))
    node_store = _node_store(arrays)
    cell_of_slot = _cell_of_slot(arrays)
    g_slot = np.zeros(n_slots)
    has_flow = np.zeros(n_cells, dtype=np.bool_)
    gbar, tbar = np.zeros(n_cells), np.zeros(n_cells)
    sbar, rbar = np.zeros(n_cells), np.zeros(n_cells)
    grad = np.zeros((rows, n_paths))
    lam_next = np.zeros(n_slots)
    lam = np.zeros(n_slots)
    segment = np.zeros((every, n_slots))  # slots after each step's departures
    n = np.zeros(n_slots)
    arrivals = np.zeros(n_paths)
    arrival_adjoint = np.zeros(n_paths)
    out_adjoint = np.zeros(n_slots)
    counts = entry_flow_weight.shape[0] > 0
    n_segments = (steps + every - 1) // every
    for seg in range(n_segments - 1, -1, -1):
        start = seg * every
        stop = min(start + every, steps)
        n[:] = checkpoints[seg]
        for step in range(start, stop):
            # the state after the step's departures, then the step itself
            segment[step - start] = n
            if step < rows:
                for p in range(n_paths):
                    d = departures[step, p]
                    if d > 0.0:
                        segment[step - start, queue_slot[p]] += d
            if step < stop - 1:  # the segment's last state after its step is not needed
                _advance(arrays, n, step, departures, capacity, total, sending, receiving,
                         share_down, flows_down, node_outflow, node_inflow, node_out_of,
                         node_into, arrivals, bufs)
        for step in range(stop - 1, start - 1, -1):
            weight = ttt_scale * dt * (steps - step - 0.5)  # dt sum_{r > step} w_r
            for p in range(n_paths):
                arrival_adjoint[p] = -weight
            if counts:
                for i in range(n_slots):
                    a = 0.0
                    if entry_link[i] >= 0:
                        a += entry_flow_weight[step, entry_link[i]]
                    if exit_link[i] >= 0:
                        a += exit_flow_weight[step, exit_link[i]]
                    out_adjoint[i] = a
            _reverse_step(arrays, step, segment[step - start], lam_next, arrival_adjoint,
                          out_adjoint, lam, capacity, total, sending, receiving, g_slot,
                          has_flow, gbar, tbar, sbar, rbar, node_store, bufs, tangent_bufs,
                          cell_of_slot)
            if step < rows:
                for p in range(n_paths):
                    if queue_slot[p] >= 0:  # a dropped path (no slots): 0
                        grad[step, p] = lam[queue_slot[p]] + weight
            lam_next, lam = lam, lam_next
    return grad
