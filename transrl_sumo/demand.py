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

import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np

from transrl_sumo.errors import UsageError
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.settings import SEED_MAX, setting

#: Default demand variation (SD = beta * mean), shared by every configuration that has one.
DEFAULT_BETA = 0.1
#: Largest beta a configuration accepts: with SD = beta * mean, beyond 1 more than 16 % of the
#: draws are clipped at 0 and the demand is no longer the Gaussian model of the paper.
MAX_BETA = 1.0
#: Most vehicles one episode may schedule (mean or drawn): far above any bundled network
#: (two-route ~5,000, corridor ~10,000), low enough to refuse before allocating for them.
MAX_EPISODE_VEHICLES = 10_000_000


def beta_setting(help: str = "demand coefficient of variation") -> Any:
    """The ``beta`` field of a configuration: default :data:`DEFAULT_BETA`, in
    ``[0, MAX_BETA]``."""
    return setting(DEFAULT_BETA, help=help, low=0.0, high=MAX_BETA,
                   why="SD = beta x mean demand; above 1 it is no longer a demand model")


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
    """Draw ``q ~ N(mu, beta*mu)`` per OD and interval, clipped at 0 (veh/h).

    Raises:
        UsageError: if beta is not a finite number >= 0 or seed not an integer in
            ``[0, SEED_MAX]``.
    """
    if isinstance(beta, bool) or not isinstance(beta, numbers.Real) or not np.isfinite(beta) \
            or beta < 0:
        raise UsageError(f"beta must be a finite number >= 0, got {beta!r}")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) \
            or not 0 <= seed <= SEED_MAX:
        raise UsageError(f"demand seed must be an integer in [0, {SEED_MAX}], got {seed!r}")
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
    """The demand of one episode; ``seed=None`` gives the deterministic mean demand.

    Raises:
        UsageError: for an invalid beta or seed (:func:`sample_rates`), or a demand of more
            than :data:`MAX_EPISODE_VEHICLES` vehicles (refused before any is scheduled).
    """
    rates = mean_rates(scenario) if seed is None else sample_rates(scenario, beta, seed)
    check_total(rates, scenario.timing.interval, "mean demand" if seed is None
                else f"demand of seed {seed} with beta {beta:g}")
    return DemandRealisation(seed=seed, rates=rates,
                             counts=vehicle_counts(rates, scenario.timing.interval))


def check_total(rates: np.ndarray, interval: float, what: str) -> None:
    """Refuse rates (veh/h per OD and interval of ``interval`` s) totalling more than
    :data:`MAX_EPISODE_VEHICLES` vehicles; ``what`` names the demand in the message."""
    total = float(np.sum(rates)) * interval / 3600.0
    if total > MAX_EPISODE_VEHICLES:
        raise UsageError(f"{what} totals {total:.3g} vehicles, above the limit of "
                         f"{MAX_EPISODE_VEHICLES:,} per episode")


def departure_times(count: int, start: int, interval: int) -> np.ndarray:
    """Scheduled departure seconds of ``count`` vehicles in ``[start, start + interval)``."""
    i = np.arange(count, dtype=np.int64)
    return start + (i * interval) // max(count, 1)
