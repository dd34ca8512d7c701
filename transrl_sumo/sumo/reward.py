"""The paper's arrival reward at interval ends, its stationary baseline and its scale N.

``arrivals`` reward: with ``F_k`` the *cumulative* number of vehicles finished by the end of
interval ``k``, ``Fbar_k`` a stationary baseline and ``N`` the scale below, the term of interval
end ``k`` is ``(F_k - Fbar_k) / N``. The ends are those of the ``K = intervals`` control
intervals and of the ``C = ceil(clearance / interval)`` clearance intervals after the horizon
(the last one cut at the cut-off): :func:`interval_ends`. An episode keeps exactly ``K`` steps;
step ``k < K - 1`` earns the term of end ``k``, the last step the terms of ends ``K - 1 ..
K + C - 1`` (:func:`step_rewards`). When the network empties before the cut-off, the remaining
ends have ``F = vehicles``. The undiscounted return is therefore always the full sum over the
``K + C`` ends, and since ``F_k = S_k - I_k`` (``S_k`` vehicles scheduled before the end,
``I_k`` vehicles in the system there, insertion backlog included),

    return x N = sum_k (S_k - Fbar_k) - sum_k I_k,

where the first sum depends on the demand draw only: on one seed, a difference of returns x N
is minus the difference of vehicles in the system summed over the interval ends, i.e. the
difference of TTT sampled at interval resolution (divided by the interval).

``Fbar`` is one vector over the ``K + C`` ends shared by every worker of a run
(``EnvConfig.reward_baseline``; None means zeros). It is estimated before learning from
reference rollouts (:mod:`transrl_sumo.policies.reward_reference`) and never changes during
a run, so every transition in a replay buffer has the same reward definition.

**The scale N** (:func:`reward_scale`): ``[reward] scale`` of scenario.toml when given (it
wins, as before), else the rule ``N = V / K``: the mean demand's vehicles per control interval
(``V`` over every OD and interval). The bundled networks give ``scale`` = this rule rounded
(two-route 1517 / 12 = 126.4 -> 125, corridor 3438 / 12 = 286.5 -> 285). Per-step rewards then
lie in about [-10, 10], the paper's range (measured with fixed policies: README "Semantics:
Reward", ``benchmarks/reward_ranges.py``). The last step carries ``C + 1`` terms, most of their
spread being the demand draw's total (``(C + 1) (V_drawn - V_mean)``): a scenario with many
more clearance intervals than the bundled ones (C = 12) should set ``scale`` itself.
"""

from __future__ import annotations

import math

import numpy as np

from transrl_sumo.demand import mean_rates, vehicle_counts
from transrl_sumo.scenario.model import Scenario, Timing


def clearance_intervals(timing: Timing) -> int:
    """``C``: intervals of the control interval's length covering the clearance (the last one
    possibly cut at the cut-off)."""
    return math.ceil(timing.clearance / timing.interval)


def interval_ends(timing: Timing) -> np.ndarray:
    """End times (s) of the ``K + C`` intervals of an episode: ``(k + 1) * interval``, the last
    clearance one cut at the cut-off."""
    count = timing.intervals + clearance_intervals(timing)
    ends = (np.arange(count, dtype=np.int64) + 1) * timing.interval
    return np.minimum(ends, timing.cutoff)


def mean_vehicles(scenario: Scenario) -> int:
    """``V``: vehicles of the mean demand (every OD and interval, rounded as the draws are)."""
    return int(vehicle_counts(mean_rates(scenario), scenario.timing.interval).sum())


def reward_scale(scenario: Scenario) -> float:
    """``N`` (veh): ``[reward] scale`` if scenario.toml gives it, else the mean demand's
    vehicles per control interval, ``V / intervals`` (at least 1 vehicle)."""
    if scenario.reward_scale is not None:
        return float(scenario.reward_scale)
    return max(mean_vehicles(scenario) / scenario.timing.intervals, 1.0)


def check_baseline(baseline: tuple[float, ...] | None, timing: Timing) -> str | None:
    """None if ``baseline`` fits a scenario with this timing (None, or one number per
    interval end), else the problem in words."""
    if baseline is None:
        return None
    ends = len(interval_ends(timing))
    if len(baseline) != ends:
        return (f"must hold one value per interval end ({timing.intervals} intervals + "
                f"{ends - timing.intervals} clearance intervals = {ends}), got {len(baseline)}")
    return None


def baseline_problem(value: object) -> str | None:
    """A settings ``check``: None or a tuple of finite numbers (vehicles; an estimate of an
    expected count may lie slightly below 0)."""
    if value is None:
        return None
    if not isinstance(value, tuple) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in value):
        return "must be None or a tuple of finite numbers (vehicles per interval end)"
    return None


def step_rewards(finished: np.ndarray, baseline: np.ndarray, scale: float,
                 intervals: int) -> np.ndarray:
    """Per-step rewards of an episode of ``intervals`` steps: ``(F_k - Fbar_k) / N`` per
    interval end, the terms of ends ``intervals - 1 ..`` (the clearance) folded into the last
    step. ``finished`` and ``baseline`` hold one value per interval end."""
    terms = (np.asarray(finished, dtype=float) - np.asarray(baseline, dtype=float)) / scale
    rewards = terms[:intervals].copy()
    rewards[-1] = terms[intervals - 1:].sum()
    return rewards
