"""Link and path travel times and approximate path marginal costs from cumulative counts.

Link travel time (FIFO on the link aggregate): a vehicle entering link l at time t is vehicle
number A_l(t), and leaves when the exit curve reaches that number, so
``tau_l(t) = max(fft_l, D_l^{-1}(A_l(t)) - t)``; an empty link costs its free-flow time.
Vehicles that never leave before the end of the loading are charged up to that end.

Approximate link marginal cost (Qian, Shen & Zhang 2012, "System-optimal dynamic traffic
assignment with and without queue spillback: its path-based formulation and solution via
approximate path marginal cost", Transp. Res. B 46(7)): a link entered at t while congested
costs ``fft_l + (T_clear - t)``, with T_clear the first entry time >= t at which the link is
uncongested again: one more vehicle delays everybody behind it until the queue clears. Entered
uncongested, it costs its travel time. "Congested" means ``tau_l(t) > fft_l + tolerance_l``,
``tolerance_l = max(abs_tolerance, rel_tolerance * fft_l)``, so that the model's numerical
diffusion (CTM) or speed noise (SUMO) is not mistaken for a queue.

Path costs add link costs along the path using the actual arrival time at each link
(``t_{i+1} = t_i + tau_i(t_i)``), starting with the origin queue. The cost of an OD's path for a
departure interval is the mean over departure times spread evenly within the interval.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

import numpy as np
from numba import njit

from transrl_sumo.dta.loading import Loading


@dataclass(frozen=True)
class CongestionTolerance:
    """When a link counts as congested (see module docstring). Units: s and fraction."""

    abs_tolerance: float = 10.0
    rel_tolerance: float = 0.10


def inverse_curve(times: np.ndarray, curve: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Earliest time at which the non-decreasing ``curve`` reaches each of ``values``
    (linear between grid points; ``times[-1]`` where it never does)."""
    index = np.searchsorted(curve, values, side="left")
    result = np.full(values.shape, times[-1], dtype=float)
    inside = index < len(curve)
    i = index[inside]
    before = np.maximum(i - 1, 0)
    c0, c1 = curve[before], curve[i]
    t0, t1 = times[before], times[i]
    span = c1 - c0
    frac = np.where(span > 0, (values[inside] - c0) / np.where(span > 0, span, 1.0), 1.0)
    frac = np.where(i == 0, 1.0, np.clip(frac, 0.0, 1.0))
    result[inside] = t0 + frac * (t1 - t0)
    return result


def link_travel_times(loading: Loading) -> np.ndarray:
    """tau[k, l]: travel time (s) of link l for entry at grid time k."""
    times = np.ascontiguousarray(loading.times, dtype=float)
    # one compiled pass over every link (link-major copies): the same arithmetic as
    # :func:`inverse_curve` link by link, without a Python loop over the links
    entered = np.ascontiguousarray(np.asarray(loading.entered, dtype=float).T)
    exited = np.ascontiguousarray(np.asarray(loading.exited, dtype=float).T)
    fft = np.ascontiguousarray(loading.free_flow_time, dtype=float)
    return _link_travel_times(times, entered, exited, fft).T


@njit(cache=True)
def _link_travel_times(times: np.ndarray, entered: np.ndarray, exited: np.ndarray,
                       fft: np.ndarray) -> np.ndarray:
    """:func:`link_travel_times` on (L, K) link-major counts; returns (L, K), s."""
    n_links, n_times = entered.shape
    tau = np.empty((n_links, n_times))
    for link in range(n_links):
        curve = exited[link]
        # the vehicle entering at t is the last one counted in A(t); a tiny offset makes an
        # empty link (A flat) map to the moment its previous vehicle left
        values = entered[link] - 1e-9
        index = np.searchsorted(curve, values)  # side "left", as in inverse_curve
        for k in range(n_times):
            i = index[k]
            if i >= n_times:
                exit_time = times[-1]
            else:
                before = max(i - 1, 0)
                c0, c1 = curve[before], curve[i]
                t0, t1 = times[before], times[i]
                span = c1 - c0
                frac = (values[k] - c0) / span if span > 0 else 1.0
                frac = 1.0 if i == 0 else min(max(frac, 0.0), 1.0)
                exit_time = t0 + frac * (t1 - t0)
            tau[link, k] = max(exit_time - times[k], fft[link])
    return tau


def link_marginal_costs(loading: Loading, tau: np.ndarray,
                        tolerance: CongestionTolerance) -> np.ndarray:
    """mc[k, l]: approximate marginal cost (s) of link l for entry at grid time k."""
    times = loading.times
    fft = loading.free_flow_time
    limit = fft + np.maximum(tolerance.abs_tolerance, tolerance.rel_tolerance * fft)
    congested = tau > limit[None, :]
    mc = tau.copy()
    # clear[k, l] = first grid time >= times[k] where link l is uncongested (else the end):
    # a running minimum, from the end, of the uncongested entry times
    uncongested_at = np.where(congested, np.inf, times[:, None])
    clear = np.minimum(np.minimum.accumulate(uncongested_at[::-1], axis=0)[::-1], times[-1])
    queue_cost = fft[None, :] + clear - times[:, None]
    mc[congested] = np.maximum(tau, queue_cost)[congested]
    return mc


def _chain(loading: Loading, link_costs: np.ndarray, tau: np.ndarray, path: np.ndarray,
           departures: np.ndarray) -> np.ndarray:
    """Sum of link costs along ``path`` for each departure time, advancing with travel times."""
    times = loading.times
    t = departures.astype(float).copy()
    total = np.zeros_like(t)
    for link in path:
        total += np.interp(t, times, link_costs[:, link])
        t = t + np.interp(t, times, tau[:, link])
    return total


def path_costs(loading: Loading, interval: float, intervals: int, n_paths_per_od: list[int],
               kind: str, tolerance: CongestionTolerance | None = None,
               samples_per_interval: int | None = None,
               ods: Collection[int] | None = None) -> list[np.ndarray]:
    """Mean path cost per OD, departure interval and path (s): travel time or marginal cost.

    Args:
        kind: ``"travel_time"`` (DUE) or ``"marginal_cost"`` (SO).
        samples_per_interval: departure times per interval (default: one per grid step).
        ods: indices of the ODs whose costs are wanted (default: all); the others are left at
            0 (the solvers need only the controlled ODs: on a large network most are not).
    """
    tolerance = tolerance or CongestionTolerance()
    tau = link_travel_times(loading)
    if kind == "travel_time":
        link_costs = tau
    elif kind == "marginal_cost":
        link_costs = link_marginal_costs(loading, tau, tolerance)
    else:
        raise ValueError(f"kind must be 'travel_time' or 'marginal_cost', got {kind!r}")
    samples = samples_per_interval or max(1, int(round(interval / loading.step)))
    offsets = (np.arange(samples) + 0.5) * interval / samples
    departures = (np.arange(intervals)[:, None] * interval + offsets[None, :]).ravel()
    out = [np.zeros((intervals, n)) for n in n_paths_per_od]
    wanted = None if ods is None else set(ods)
    for path, od, p in zip(loading.path_links, loading.path_od, loading.path_index, strict=True):
        if wanted is not None and od not in wanted:
            continue
        cost = _chain(loading, link_costs, tau, path, departures)
        out[od][:, p] = cost.reshape(intervals, samples).mean(axis=1)
    return out
