"""Network loading on the CTM: demand and path ratios in, cumulative counts and TTT out."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from transrl_sumo.ctm.kernel import CTMArrays, SlotArrays, run_ctm
from transrl_sumo.ctm.network import CTMNetwork, check_network_memory, cutoff_steps, demand_steps


@dataclass(frozen=True)
class CTMResult:
    """Outcome of one loading (times in s, counts in veh).

    Attributes:
        times: (T+1,) grid 0, dt, 2 dt, ... up to the last simulated step.
        entered, exited: (T+1, L+O) cumulative counts per road link, then per origin queue.
        departed: (T+1,) cumulative departures (all paths).
        arrived: (T+1, P) cumulative arrivals per path.
        ttt: total travel time, veh·s, origin queues included, vehicles still in the network
            at the cut-off counted up to it.
        occupancy: (T+1, C+O) vehicles per cell, only when requested (else None).
    """

    times: np.ndarray
    entered: np.ndarray
    exited: np.ndarray
    departed: np.ndarray
    arrived: np.ndarray
    ttt: float
    occupancy: np.ndarray | None = None

    @property
    def in_system_at_end(self) -> float:
        return float(self.departed[-1] - self.arrived[-1].sum())


def departures_per_step(network: CTMNetwork, vehicles: np.ndarray,
                        ratios: list[np.ndarray]) -> np.ndarray:
    """Vehicles departing per CTM step and path, spreading each interval's vehicles uniformly.

    Args:
        vehicles: (n_ods, intervals) vehicles per OD and demand interval.
        ratios: per OD, (intervals, n_paths) path ratios.
    """
    timing = network.scenario.timing
    dt = network.config.dt
    steps = demand_steps(timing, dt)
    knots = np.arange(timing.intervals + 1) * timing.interval
    grid = np.minimum(np.arange(steps + 1) * dt, timing.horizon)
    out = np.zeros((steps, network.n_paths))
    for g in range(network.n_paths):
        od, p = network.path_od[g], network.path_index[g]
        per_interval = np.asarray(vehicles[od], dtype=float) * np.asarray(ratios[od])[:, p]
        if not per_interval.any():
            continue  # no demand on this path (e.g. an unused alternative): zeros
        cumulative = np.concatenate(([0.0], np.cumsum(per_interval)))
        out[:, g] = np.diff(np.interp(grid, knots, cumulative))
    return out


def load(network: CTMNetwork, vehicles: np.ndarray, ratios: list[np.ndarray],
         record_cells: bool = False) -> CTMResult:
    """Run the CTM from time 0 to the scenario's cut-off (stopping early once empty).

    Args:
        vehicles: (n_ods, intervals) vehicles per OD and demand interval.
        ratios: per OD, (intervals, n_paths) path ratios.
        record_cells: keep every cell's occupancy at every step (for analysis and tests).

    Raises:
        ScenarioError: if the per-step arrays would need more than
            :data:`~transrl_sumo.ctm.network.MAX_LOADING_BYTES`.
    """
    dt = network.config.dt
    check_network_memory(network, record_cells)
    departures = departures_per_step(network, vehicles, ratios)
    n_steps = cutoff_steps(network.scenario.timing, dt)
    arrays = only_paths_with_demand(network.arrays, (departures > 0.0).any(axis=0))
    counts = run_ctm(arrays, departures, n_steps, record_cells)
    return result_of_run(network, departures, *counts, record_cells=record_cells)


def only_paths_with_demand(arrays: CTMArrays, has_demand: np.ndarray) -> CTMArrays:
    """``arrays`` with the slots of the paths without any departure removed (``has_demand``:
    (P,) bool). Such slots stay exactly zero through a loading, and the kernel adds a cell's
    slots in path order, so dropping them changes no bit of the result; it only saves their
    work (e.g. the unused alternatives of ODs on a single path). ``queue_slot`` of a dropped
    path is -1 (the kernel never reads it: the path has no departure)."""
    slots = arrays.slots
    keep = has_demand[slots.path]
    if keep.all():
        return arrays
    renumber = np.cumsum(keep) - 1  # new index of every kept slot
    cell_of_slot = np.repeat(np.arange(len(slots.cell_ptr) - 1), np.diff(slots.cell_ptr))
    per_cell = np.bincount(cell_of_slot[keep], minlength=len(slots.cell_ptr) - 1)
    next_slot = slots.next[keep]
    kept = SlotArrays(cell_ptr=np.concatenate(([0], np.cumsum(per_cell))).astype(np.int64),
                      path=slots.path[keep],
                      next=np.where(next_slot >= 0, renumber[next_slot], -1).astype(np.int64),
                      turn=slots.turn[keep])
    queue_slot = np.where(has_demand, renumber[arrays.paths.queue_slot], -1).astype(np.int64)
    return arrays._replace(slots=kept, paths=arrays.paths._replace(queue_slot=queue_slot))


def result_of_run(network: CTMNetwork, departures: np.ndarray, entered: np.ndarray,
                  exited: np.ndarray, arrived: np.ndarray, steps: int, occupancy: np.ndarray,
                  record_cells: bool) -> CTMResult:
    """The :class:`CTMResult` of one run of the kernel (its outputs trimmed to the simulated
    steps; departures per step as given to it)."""
    dt = network.config.dt
    rows = steps + 1
    entered, exited, arrived = entered[:rows], exited[:rows], arrived[:rows]
    departed = np.concatenate(([0.0], np.cumsum(departures.sum(axis=1))))
    if len(departed) < rows:
        departed = np.concatenate((departed, np.full(rows - len(departed), departed[-1])))
    departed = departed[:rows]
    in_system = departed - arrived.sum(axis=1)
    # departures and arrivals are uniform within a step: the trapezoid rule is exact
    ttt = float(dt * (in_system[:-1] + in_system[1:]).sum() / 2.0)
    return CTMResult(times=np.arange(rows) * dt, entered=entered, exited=exited,
                     departed=departed, arrived=arrived, ttt=ttt,
                     occupancy=occupancy[:rows] if record_cells else None)
