"""First-order node models (flows across a junction in one time step).

:func:`general_node_flows` is the generic supply-constrained, invariant node model of Tampère,
Corthout, Cattrysse & Immers (2011), "A generic class of first order node models for dynamic
macroscopic simulation of traffic flows", Transp. Res. B 45(1). With priorities equal to the
incoming capacities it reduces exactly to the special cases used elsewhere:

* 1x1: ``q = min(S, R)``;
* FIFO diverge: ``q = min(S, min_j R_j / beta_j)``, ``q_j = beta_j q``;
* merge with capacity-proportional priorities (the median formula of Daganzo 1995 / Ni-Leonard
  2005): ``q_i = mid(S_i, R - sum_{k != i} S_k, p_i R)`` for two inflows.

FIFO holds per incoming link (all its turning flows are reduced by the same factor), and the
result is invariant: raising the demand of a supply-constrained inflow changes no flow.

Turn (movement) capacities, :func:`capped_node_flows`: movement (i, j) may pass at most C_ij
veh per step (``np.inf``: no limit). In the generic class this is one more supply constraint,
used by movement (i, j) alone: its reduction factor is ``C_ij / (alpha_i beta_ij)``, and when it
is the most restrictive one, inflow i is supply-constrained by it, ``q_i = C_ij / beta_ij`` and
every turning flow of i is ``q_i beta_ij`` (FIFO). The supply it leaves unused on the outgoing
links goes to the other inflows (invariance and maximality as above). A movement whose whole
demand fits, ``S_i beta_ij <= C_ij``, cannot bind and is skipped, so when no movement capacity
binds the flows are bit for bit those of :func:`general_node_flows`.

Merge weights, ``weight[i, j]`` = w_ij > 0: each vehicle of movement (i, j) uses w_ij units of
outflow j's supply, ``sum_i w_ij q_ij <= R_j`` (a merging stream that needs larger gaps, e.g. a
zipper or an on-ramp, costs the merge more than one vehicle's share). In the generic class
this is the same supply constraint with weighted demand: the reduction factor of j is
``R~_j / sum_i alpha_i beta_ij w_ij``, and a fixed flow takes ``w_ij q_ij`` of the supply.
With every weight 1 the flows are bit for bit those without weights (products by 1.0).

The functions are compiled with numba and are called inside the loading loop; they are also
plain callables for tests.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Flows and capacities below this many vehicles are treated as zero.
EPS = 1e-12


@njit(cache=True)
def general_node_flows(sending: np.ndarray, turning: np.ndarray, priority: np.ndarray,
                       receiving: np.ndarray) -> np.ndarray:
    """Turning flows ``q[i, j]`` (veh per step) of one node.

    Args:
        sending: S_i, demand of each incoming link (veh), shape (I,).
        turning: beta_ij, turning fractions, rows sum to 1 where S_i > 0, shape (I, J).
        priority: alpha_i > 0, e.g. the incoming capacities, shape (I,).
        receiving: R_j, supply of each outgoing link (veh; ``np.inf`` for a sink), shape (J,).
    """
    n_in, n_out = turning.shape
    flows = np.empty((n_in, n_out))
    node_flows_into(sending, turning, priority, receiving, flows, np.empty((n_in, n_out)),
                    np.empty(n_out), np.empty(n_in, dtype=np.bool_))
    return flows


@njit(cache=True)
def capped_node_flows(sending: np.ndarray, turning: np.ndarray, priority: np.ndarray,
                      receiving: np.ndarray, movement: np.ndarray,
                      weight: np.ndarray | None = None) -> np.ndarray:
    """:func:`general_node_flows` with turn capacities ``movement[i, j]`` = C_ij, the most
    movement (i, j) passes (veh per step; ``np.inf`` where it has none), shape (I, J), and
    merge weights ``weight[i, j]`` = w_ij (supply used per vehicle; None: all 1)."""
    n_in, n_out = turning.shape
    flows = np.empty((n_in, n_out))
    if weight is None:
        weight = np.ones((n_in, n_out))
    node_flows_block(n_in, n_out, sending, turning, priority, receiving, flows,
                     np.empty((n_in, n_out)), np.empty(n_out), np.empty(n_in, dtype=np.bool_),
                     movement, weight)
    return flows


@njit(cache=True)
def node_flows_into(sending: np.ndarray, turning: np.ndarray, priority: np.ndarray,
                    receiving: np.ndarray, flows: np.ndarray, demand: np.ndarray,
                    supply: np.ndarray, active: np.ndarray) -> None:
    """:func:`general_node_flows` writing into ``flows`` (I, J), with caller-owned work arrays
    ``demand`` (I, J), ``supply`` (J,) and ``active`` (I,), so the loading loop allocates
    nothing per node and step."""
    n_in, n_out = turning.shape
    node_flows_block(n_in, n_out, sending, turning, priority, receiving, flows, demand, supply,
                     active, None, None)


@njit(cache=True)
def node_flows_block(n_in: int, n_out: int, sending: np.ndarray, turning: np.ndarray,
                     priority: np.ndarray, receiving: np.ndarray, flows: np.ndarray,
                     demand: np.ndarray, supply: np.ndarray, active: np.ndarray,
                     movement: np.ndarray | None, weight: np.ndarray | None) -> None:
    """:func:`node_flows_into` on the leading ``n_in`` x ``n_out`` block of larger buffers
    (the loading loop reuses one set of buffers for every node without taking views), with
    the turn capacities ``movement`` (veh per step, ``np.inf`` for none, same block) and the
    merge weights ``weight`` (same block) unless they are None (both or neither; numba then
    compiles the function without them)."""
    for i in range(n_in):
        for j in range(n_out):
            flows[i, j] = 0.0
            demand[i, j] = sending[i] * turning[i, j]
    for j in range(n_out):
        supply[j] = receiving[j]
    # an inflow takes part while it still has demand towards some outflow
    for i in range(n_in):
        active[i] = sending[i] > EPS
    while True:
        # reduction factor a_j = R~_j / sum_{i in U_j} alpha_i beta_ij for outflows still contested
        best_j = -1
        best_i = -1  # >= 0: the most restrictive constraint is movement (best_i, best_j)
        best_a = np.inf
        for j in range(n_out):
            total = 0.0
            for i in range(n_in):
                if active[i] and demand[i, j] > EPS:
                    if weight is None:
                        total += priority[i] * turning[i, j]
                    else:
                        total += priority[i] * turning[i, j] * weight[i, j]
            if total > 0.0:
                a = max(supply[j], 0.0) / total
                if a < best_a:
                    best_a = a
                    best_j = j
        if movement is not None:
            # a movement's own constraint, a_ij = C_ij / (alpha_i beta_ij), only if its whole
            # demand does not fit (else it cannot bind); only inflow i competes for it
            for i in range(n_in):
                if active[i]:
                    for j in range(n_out):
                        if demand[i, j] > movement[i, j] and demand[i, j] > EPS:
                            a = movement[i, j] / (priority[i] * turning[i, j])
                            if a < best_a:
                                best_a = a
                                best_j = j
                                best_i = i
        if best_j < 0:
            # no finite constraint left: every remaining turn goes to a sink, and the inflows
            # still demanding one are demand-constrained
            for i in range(n_in):
                if active[i]:
                    for j in range(n_out):
                        if demand[i, j] > EPS:
                            for jj in range(n_out):
                                flows[i, jj] = demand[i, jj]
                            break
            break
        # inflows whose whole demand fits under the most restrictive factor are demand-constrained
        any_demand_constrained = False
        for i in range(n_in):
            if active[i] and sending[i] <= best_a * priority[i] + EPS:
                any_demand_constrained = True
                active[i] = False
                for j in range(n_out):
                    flows[i, j] = demand[i, j]
                    supply[j] -= demand[i, j] if weight is None else weight[i, j] * demand[i, j]
        if any_demand_constrained:
            continue
        # otherwise every inflow competing for best_j (for a movement: inflow best_i alone) is
        # limited by it (FIFO over its turns)
        for i in range(n_in):
            if active[i] and demand[i, best_j] > EPS and (best_i < 0 or i == best_i):
                active[i] = False
                q = best_a * priority[i]
                for j in range(n_out):
                    flows[i, j] = q * turning[i, j]
                    supply[j] -= flows[i, j] if weight is None else weight[i, j] * flows[i, j]
