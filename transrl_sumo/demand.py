"""Random OD demand and the departure schedule derived from it.

Demand model (paper): for every OD pair and demand interval t, the demand rate is
``q_t ~ N(mu_t, (beta * mu_t)^2)``, i.e. the standard deviation is ``beta * mu_t``, clipped at 0
(for beta <= 0.2 a negative draw is a >= 5-sigma event). Draws come from
``numpy.random.default_rng(seed)`` in a fixed order (OD-major, then interval), so the same
episode seed gives the same demand to every policy, in any process.

Vehicle counts: rates (veh/h) become integer counts per interval by *cumulative rounding* per OD,
``n_t = round(C_t) - round(C_{t-1})`` with ``C_t = sum_{s<=t} q_s * interval / 3600``; the total
is within half a vehicle of the expected total and no interval is systematically rounded down.

Departure times: the ``n`` vehicles of an interval starting at ``t0`` are scheduled at the
integer seconds ``t0 + floor(i * interval / n)``, i = 0..n-1 (uniform headways, as a constant
inflow in the physics model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from transrl_sumo.scenario.model import Scenario


@dataclass(frozen=True)
class DemandRealisation:
    """One episode's demand.

    Attributes:
        seed: the episode seed it was drawn with (None for the mean demand).
        rates: demand per OD and interval, veh/h, shape (n_ods, intervals).
        counts: vehicles per OD and interval, shape (n_ods, intervals).
    """

    seed: int | None
    rates: np.ndarray
    counts: np.ndarray


def mean_rates(scenario: Scenario) -> np.ndarray:
    """Mean demand per OD and interval, veh/h, shape (n_ods, intervals)."""
    return np.array([od.demand for od in scenario.ods], dtype=float)


def sample_rates(scenario: Scenario, beta: float, seed: int) -> np.ndarray:
    """Draw ``q ~ N(mu, beta*mu)`` per OD and interval, clipped at 0 (veh/h)."""
    if not np.isfinite(beta) or beta < 0:
        raise ValueError(f"beta must be a finite number >= 0, got {beta!r}")
    mu = mean_rates(scenario)
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal(mu.shape)
    return np.maximum(mu + beta * mu * noise, 0.0)


def vehicle_counts(rates: np.ndarray, interval: float) -> np.ndarray:
    """Integer vehicles per OD and interval by cumulative rounding of ``rates * interval/3600``."""
    expected = np.cumsum(np.asarray(rates, dtype=float) * interval / 3600.0, axis=-1)
    rounded = np.floor(expected + 0.5).astype(np.int64)
    return np.diff(rounded, axis=-1, prepend=0)


def realise_demand(scenario: Scenario, beta: float, seed: int | None) -> DemandRealisation:
    """The demand of one episode; ``seed=None`` gives the deterministic mean demand."""
    rates = mean_rates(scenario) if seed is None else sample_rates(scenario, beta, seed)
    return DemandRealisation(seed=seed, rates=rates,
                             counts=vehicle_counts(rates, scenario.timing.interval))


def departure_times(count: int, start: int, interval: int) -> np.ndarray:
    """Scheduled departure seconds of ``count`` vehicles in ``[start, start + interval)``."""
    i = np.arange(count, dtype=np.int64)
    return start + (i * interval) // max(count, 1)
