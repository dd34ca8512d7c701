"""Reference for the TTT gradient: the CTM loading re-implemented step by step in torch, its
gradient by autograd.

:func:`ttt_torch` runs the same loading as :func:`transrl_sumo.ctm.kernel.run_ctm` (sparse
slots, within-link boundaries, the node model of :mod:`transrl_sumo.ctm.node_model` with turn
capacities, capacity drop, incidents, early stop) on float64 tensors; every branch is decided
on the values, as in the kernel, and autograd differentiates the branch taken (``min`` as
``where(a <= b, a, b)``: the first argument on a tie, as the adjoint). It shares no code with
the compiled adjoint of ``transrl_sumo/ctm/gradient.py`` except the (tested) linear map of
departures per step, so the two check each other. Slow (Python loops over steps and nodes):
for tests on small networks only. Not used by the package.
"""

from __future__ import annotations

import numpy as np
import torch

from transrl_sumo.ctm import CTMNetwork
from transrl_sumo.ctm.gradient import departure_matrix
from transrl_sumo.ctm.network import cutoff_steps
from transrl_sumo.ctm.node_model import EPS

INF = float("inf")
F64 = torch.float64


def _value(x) -> float:
    """The value of a number or a 0-dim tensor (branches are decided on values)."""
    return x.detach().item() if isinstance(x, torch.Tensor) else float(x)


def _min(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.where(a <= b, a, b)


def _node_flows(sending, turning, priority, receiving, movement, weight):
    """node_flows_block on lists of 0-dim tensors (values decide every branch); ``weight``
    (merge weights) is read where ``movement`` is given."""
    n_in, n_out = len(sending), len(receiving)
    zero = sending[0] * 0.0
    flows = [[zero for _ in range(n_out)] for _ in range(n_in)]
    demand = [[sending[i] * turning[i][j] for j in range(n_out)] for i in range(n_in)]
    supply = list(receiving)
    active = [_value(s) > EPS for s in sending]
    while True:
        best_j, best_i, best_a = -1, -1, None
        for j in range(n_out):
            total = None
            for i in range(n_in):
                if active[i] and _value(demand[i][j]) > EPS:
                    term = priority[i] * turning[i][j]
                    if movement is not None:
                        term = term * float(weight[i][j])
                    total = term if total is None else total + term
            if total is not None and _value(total) > 0.0:
                a = torch.where(supply[j] >= 0.0, supply[j], zero) / total
                if best_a is None or _value(a) < _value(best_a):
                    best_a, best_j = a, j
        if movement is not None:
            for i in range(n_in):
                if active[i]:
                    for j in range(n_out):
                        if _value(demand[i][j]) > movement[i][j] and _value(demand[i][j]) > EPS:
                            a = movement[i][j] / (priority[i] * turning[i][j])
                            if best_a is None or _value(a) < _value(best_a):
                                best_a, best_j, best_i = a, j, i
        if best_j < 0:
            for i in range(n_in):
                if active[i] and any(_value(demand[i][j]) > EPS for j in range(n_out)):
                    flows[i] = list(demand[i])
            break
        fits = [i for i in range(n_in)
                if active[i] and _value(sending[i]) <= _value(best_a) * _value(priority[i]) + EPS]
        if fits:
            for i in fits:
                active[i] = False
                flows[i] = list(demand[i])
                supply = [supply[j] - _weighted(weight, movement, i, j, demand[i][j])
                          for j in range(n_out)]
            continue
        for i in range(n_in):
            if (active[i] and _value(demand[i][best_j]) > EPS
                    and (best_i < 0 or i == best_i)):
                active[i] = False
                q = best_a * priority[i]
                flows[i] = [q * turning[i][j] for j in range(n_out)]
                supply = [supply[j] - _weighted(weight, movement, i, j, flows[i][j])
                          for j in range(n_out)]
    return flows


def _weighted(weight, movement, i, j, flow):
    """The supply ``flow`` of movement (i, j) uses (its merge weight times it)."""
    return flow if movement is None else flow * float(weight[i][j])


def ttt_torch(network: CTMNetwork, vehicles: np.ndarray, ratios: list[np.ndarray]):
    """TTT (0-dim tensor, veh·s) and the leaf tensors it was computed from: vehicles
    (n_ods, intervals) and per OD its (intervals, n_paths) ratios (``requires_grad``)."""
    a = network.arrays
    cells, links, nodes, slots = a.cells, a.links, a.nodes, a.slots
    dt = network.config.dt
    v = torch.tensor(np.asarray(vehicles, dtype=float), dtype=F64, requires_grad=True)
    r = [torch.tensor(np.asarray(x, dtype=float), dtype=F64, requires_grad=True) for x in ratios]
    matrix = torch.tensor(departure_matrix(network))
    columns = [matrix @ (v[od] * r[od][:, p])
               for od, p in zip(network.path_od, network.path_index, strict=True)]
    departures = torch.stack(columns, dim=1)  # (rows, P)
    n_cells, n_slots = len(cells.send), len(slots.path)
    cell_of_slot = torch.tensor(np.repeat(np.arange(n_cells), np.diff(slots.cell_ptr)))
    send, recv = torch.tensor(cells.send), torch.tensor(cells.recv)
    storage, base_capacity = torch.tensor(cells.storage), cells.capacity
    nxt = slots.next
    to_slot = torch.tensor(np.flatnonzero(nxt >= 0))
    into = torch.tensor(nxt[nxt >= 0])
    sink_slots = np.flatnonzero(nxt < 0)
    queue_slot = torch.tensor(a.paths.queue_slot)
    n = torch.zeros(n_slots, dtype=F64)
    in_system = [torch.zeros((), dtype=F64)]
    departed = torch.zeros((), dtype=F64)
    arrived = torch.zeros((), dtype=F64)
    n_steps = cutoff_steps(network.scenario.timing, dt)
    rows = departures.shape[0]
    is_last = np.zeros(n_cells, dtype=bool)
    is_last[links.last_cell] = True
    for step in range(n_steps):
        capacity = base_capacity.copy()
        inc = a.incidents
        for e in range(len(inc.first_cell)):
            factor = inc.factor[e] if inc.start[e] <= step < inc.end[e] else 1.0
            capacity[inc.first_cell[e]:inc.last_cell[e] + 1] *= factor
        cap = torch.tensor(capacity)
        if step < rows:
            n = n.index_add(0, queue_slot, departures[step])
            departed = departed + departures[step].sum()
        total = torch.zeros(n_cells, dtype=F64).index_add(0, cell_of_slot, n)
        if step >= rows and _value(total.sum()) < 1e-9:
            break
        sending = _min(send * total, cap)
        free = torch.where(torch.isinf(storage), cap, recv * (storage - total))
        receiving = _min(cap, free)
        receiving = torch.where(receiving < 0.0, torch.zeros((), dtype=F64), receiving)
        g = torch.zeros(n_cells, dtype=F64)
        for u, d in zip(links.internal_up, links.internal_down, strict=True):
            y = _min(sending[u], receiving[d])
            if _value(y) > EPS:
                g = g.index_put((torch.tensor([u]),), (y / total[u]).reshape(1))
        share = g[cell_of_slot]  # within links: the same share for every slot of a cell
        outflow = n * share * torch.tensor(~is_last[cell_of_slot.numpy()], dtype=torch.float64)
        for k in range(len(nodes.in_ptr) - 1):
            ins = nodes.in_cells[nodes.in_ptr[k]:nodes.in_ptr[k + 1]]
            outs = nodes.out_cells[nodes.out_ptr[k]:nodes.out_ptr[k + 1]]
            included = [_value(total[c]) > EPS and _value(sending[c]) > EPS for c in ins]
            if not any(included):
                continue
            congested = any(_value(total[c]) > cells.critical[c] for c in ins)
            recv_k = []
            for c in outs:
                if c < 0:
                    recv_k.append(torch.tensor(INF, dtype=F64))
                elif congested and cells.discharge[c] < _value(receiving[c]):
                    recv_k.append(torch.tensor(float(cells.discharge[c]), dtype=F64))
                else:
                    recv_k.append(receiving[c])
            zero = torch.zeros((), dtype=F64)
            send_k = [sending[c] if ok else zero for c, ok in zip(ins, included, strict=True)]
            turning = [[zero] * len(outs) for _ in ins]
            for ii, c in enumerate(ins):
                if included[ii]:
                    for i in range(slots.cell_ptr[c], slots.cell_ptr[c + 1]):
                        if _value(n[i]) > 0.0:
                            jj = slots.turn[i]
                            turning[ii][jj] = turning[ii][jj] + n[i] / total[c]
            priority = [max(cells.capacity[c], EPS) for c in ins]
            m0, m1 = a.movements.ptr[k], a.movements.ptr[k + 1]
            movement = None
            if m1 > m0:  # signalised movements: saturation capacity x the step's green share
                timed = a.movements.signal[m0:m1]
                green = np.array([a.movements.green[r, min(step, a.movements.green.shape[1] - 1)]
                                  if r >= 0 else 1.0 for r in timed])
                movement = (a.movements.capacity[m0:m1] * green).reshape(len(ins), len(outs))
            weight = (a.movements.weight[m0:m1].reshape(len(ins), len(outs))
                      if m1 > m0 else None)
            if len(ins) == 1 and len(outs) == 1:
                q = _min(send_k[0], recv_k[0] if weight is None
                         else recv_k[0] / float(weight[0, 0]))
                if movement is not None and movement[0, 0] < _value(q):
                    q = torch.tensor(float(movement[0, 0]), dtype=F64)
                flows = [[q]]
            else:
                flows = _node_flows(send_k, turning, priority, recv_k, movement, weight)
            for ii, c in enumerate(ins):
                if not included[ii]:
                    continue
                for i in range(slots.cell_ptr[c], slots.cell_ptr[c + 1]):
                    if _value(n[i]) > 0.0:
                        jj = slots.turn[i]
                        f = flows[ii][jj] * n[i] / (turning[ii][jj] * total[c])
                        outflow = outflow.index_put((torch.tensor([i]),), f.reshape(1))
        inflow = torch.zeros(n_slots, dtype=F64).index_add(0, into, outflow[to_slot])
        arrived = arrived + outflow[sink_slots].sum()
        value = n + inflow - outflow
        # the kernel's clip at 0 (a rounding guard), differentiated as the identity
        n = value + (torch.clamp(value, min=0.0) - value).detach()
        in_system.append(departed - arrived)
    else:
        step = n_steps
    series = torch.stack(in_system)
    ttt = dt * (series[:-1] + series[1:]).sum() / 2.0
    return ttt, v, r
