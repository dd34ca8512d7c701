"""Does a training curve fall? TTT in excess of UE on the same demand seed, first vs last third.

A training run's episode ``k`` has its own random demand (seed ``s + k``), and that demand
decides most of the episode's TTT: raw TTT per episode cannot show learning (per-episode TTT of
different learners are 0.98-correlated on the same seeds). Every training episode also records
``ue_ttt``, the TTT of UE (no control) on the same demand seed, so the curve is judged on

* the **excess** ``e_k = (ttt_k - ue_ttt_k) / 3600`` veh·h of episode ``k`` (:func:`excess`);
* its mean over the **first third** and the **last third** of the run's episodes by index: the
  first and the last ``m = floor(n / 3)`` of ``n`` episodes (warm-up episodes included; with
  ``n < 6`` there are fewer than 2 per third and everything is NaN);
* the **change** ``mean(last) - mean(first)`` with a two-sided **Welch** interval
  (:func:`welch_interval`: unequal variances, ``se = sqrt(s_f^2 / m + s_l^2 / m)``,
  Welch-Satterthwaite degrees of freedom, Student-t quantile), 95 % by default;
* the **verdict** (:func:`verdict`): ``falls`` only when the interval lies below 0, ``rises``
  when it lies above 0, else ``inconclusive`` (``no interval`` without one).

The interval treats the episodes of a third as independent draws (their demand seeds are), so
it covers the demand noise given the run, not the spread between training runs.

**Pooled over training seeds** (:func:`pooled_excess`, as the evaluation tables pool): the
excess is averaged per episode index over the runs, and the statistic is taken over these
averages; the pooled first/last-third means and change are the means of the per-run ones.

All functions are pure functions of data frames (training ``episodes.csv`` tables: columns
``episode``, ``ttt`` and ``ue_ttt`` in veh·s).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pandas as pd

from transrl_sumo.evaluation.metrics import SECONDS_PER_HOUR, t_quantile

#: Verdicts of :func:`verdict`.
FALLS, RISES, INCONCLUSIVE, NOT_AVAILABLE = "falls", "rises", "inconclusive", "no interval"
#: Columns of :func:`trend_columns`, in order (veh·h, then the verdict).
TREND_COLUMNS = ("excess_first_third_veh_h", "excess_last_third_veh_h", "excess_change_veh_h",
                 "excess_change_ci_low_veh_h", "excess_change_ci_high_veh_h", "curve")
#: Methods line for reports.
METHOD = ("Training curve: per training episode the excess e = TTT − TTT(UE on the same demand "
          "seed), veh·h; first / last third = the first / last ⌊n/3⌋ of the run's n episodes by "
          "index (warm-up episodes included); Δ = mean(last third) − mean(first third) with a "
          "95 % Welch interval (unequal variances, Welch–Satterthwaite degrees of freedom, "
          "Student-t quantile; the episodes of a third taken as independent, so the interval "
          "covers the demand noise given the run); `curve` = falls only when the interval lies "
          "below 0 (rises: above 0; no interval: under 6 episodes; else inconclusive). Pooled "
          "over training seeds (with draws also over them: `mismatch_seed` = pooled): e "
          "averaged per episode index over the runs first (the means are the means of the "
          "per-run ones).")


@dataclass(frozen=True)
class WelchInterval:
    """``mean(b) - mean(a)`` with its Welch interval.

    Attributes:
        diff: the difference of the means (the values' unit, e.g. veh·h).
        se: ``sqrt(var(a) / n_a + var(b) / n_b)`` (variances with ddof=1).
        df: Welch-Satterthwaite degrees of freedom (NaN if ``se`` is 0 or undefined).
        low, high: ``diff -/+ t_{(1 + confidence) / 2, df} * se`` (``diff`` itself if
            ``se`` is 0; NaN with fewer than 2 values on a side).
        n_a, n_b: the sample sizes; confidence: coverage, e.g. 0.95.
    """

    diff: float
    se: float
    df: float
    low: float
    high: float
    n_a: int
    n_b: int
    confidence: float


def _finite(values: npt.ArrayLike, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float).ravel()
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite")
    return array


def welch_interval(a: npt.ArrayLike, b: npt.ArrayLike, confidence: float = 0.95
                   ) -> WelchInterval:
    """``mean(b) - mean(a)`` with Welch's two-sided interval (unequal variances)."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"the confidence level must be in (0, 1), got {confidence}")
    first, last = _finite(a, "a"), _finite(b, "b")
    n_a, n_b = first.size, last.size
    diff = float(last.mean() - first.mean()) if n_a and n_b else math.nan
    if n_a < 2 or n_b < 2:
        return WelchInterval(diff, math.nan, math.nan, math.nan, math.nan, n_a, n_b, confidence)
    va, vb = float(first.var(ddof=1)) / n_a, float(last.var(ddof=1)) / n_b
    se = math.sqrt(va + vb)
    if se == 0.0:
        return WelchInterval(diff, 0.0, math.nan, diff, diff, n_a, n_b, confidence)
    df = (va + vb) ** 2 / (va ** 2 / (n_a - 1) + vb ** 2 / (n_b - 1))
    half = t_quantile(0.5 + confidence / 2.0, df) * se
    return WelchInterval(diff, se, df, diff - half, diff + half, n_a, n_b, confidence)


def verdict(low: float, high: float) -> str:
    """``falls`` if ``high < 0``, ``rises`` if ``low > 0``, ``no interval`` if either is NaN, else
    ``inconclusive``."""
    if math.isnan(low) or math.isnan(high):
        return NOT_AVAILABLE
    return FALLS if high < 0 else RISES if low > 0 else INCONCLUSIVE


def excess(episodes: pd.DataFrame, name: str = "training episodes") -> pd.Series:
    """Per training episode ``(ttt - ue_ttt) / 3600`` veh·h, indexed by ``episode`` (sorted).

    Raises:
        ValueError: (naming ``name``) without the columns ``episode``, ``ttt``, ``ue_ttt``,
            with a repeated episode index or a non-finite value.
    """
    missing = [c for c in ("episode", "ttt", "ue_ttt") if c not in episodes.columns]
    if missing:
        raise ValueError(f"{name} lack columns {missing}")
    if episodes["episode"].duplicated().any():
        raise ValueError(f"{name} repeat an episode index")
    ordered = episodes.sort_values("episode")
    values = (_finite(ordered["ttt"], f"ttt of {name}")
              - _finite(ordered["ue_ttt"], f"ue_ttt of {name}")) / SECONDS_PER_HOUR
    return pd.Series(values, index=ordered["episode"].to_numpy(), name="excess_veh_h")


def pooled_excess(tables: Sequence[pd.DataFrame], name: str = "training runs") -> pd.Series:
    """The excess averaged per episode index over the runs ``tables`` (one per training seed).

    Raises:
        ValueError: no tables, or runs with different episode indices (pooling pairs them).
    """
    if not tables:
        raise ValueError(f"{name}: nothing to pool")
    series = [excess(table, f"{name}, run {i}") for i, table in enumerate(tables)]
    for i, other in enumerate(series[1:], start=1):
        if not other.index.equals(series[0].index):
            raise ValueError(f"{name}: run {i} has other episode indices than run 0; pooling "
                             "needs the same episodes in every run")
    return pd.concat(series, axis=1).mean(axis=1).rename("excess_veh_h")


@dataclass(frozen=True)
class CurveTrend:
    """A training curve's first- and last-third mean excess and their change.

    Attributes:
        first_mean, last_mean: mean excess over UE (veh·h) of the first / last third.
        change: ``last_mean - first_mean`` with its Welch interval.
        episodes: episodes of the curve; per_third: ``floor(episodes / 3)``.
    """

    first_mean: float
    last_mean: float
    change: WelchInterval
    episodes: int
    per_third: int

    @property
    def verdict(self) -> str:
        return verdict(self.change.low, self.change.high)


def curve_trend(values: pd.Series | npt.ArrayLike, confidence: float = 0.95) -> CurveTrend:
    """First vs last third of ``values`` (one per episode, in episode order, e.g. veh·h)."""
    array = _finite(values, "curve values")
    third = array.size // 3
    first, last = array[:third], array[array.size - third:]
    change = welch_interval(first, last, confidence)
    return CurveTrend(_mean(first), _mean(last), change, int(array.size), third)


def _mean(values: np.ndarray) -> float:
    return float(values.mean()) if values.size else math.nan


def trend_columns(trend: CurveTrend) -> dict[str, float | str]:
    """:data:`TREND_COLUMNS` of one curve (veh·h; NaN below 6 episodes)."""
    values = (trend.first_mean, trend.last_mean, trend.change.diff, trend.change.low,
              trend.change.high, trend.verdict)
    return dict(zip(TREND_COLUMNS, values, strict=True))


def run_trend_columns(episodes: pd.DataFrame, name: str = "training episodes"
                      ) -> dict[str, float | str]:
    """:func:`trend_columns` of one run's episodes table; all NaN (and ``no interval``) if it lacks
    ``ue_ttt`` (a run trained without the UE comparison)."""
    if "ue_ttt" not in episodes.columns:
        return dict(zip(TREND_COLUMNS, (*[math.nan] * 5, NOT_AVAILABLE), strict=True))
    return trend_columns(curve_trend(excess(episodes, name)))


def curve_table(episodes: pd.DataFrame, group_by: Sequence[str] = ("beta",),
                member: str = "train_seed", family: str = "run",
                pool_over: str | None = None, pooled: str = "pooled") -> pd.DataFrame:
    """Per group and family one row per member (training seed) and, with more than one
    member, a ``pooled`` row (:func:`pooled_excess`), with :data:`TREND_COLUMNS`.

    Args:
        episodes: the training episodes of every run, long: the ``group_by`` columns,
            ``family`` (the run's name), ``member`` (its training seed), ``episode``, ``ttt``
            and ``ue_ttt`` (veh·s).
        group_by: columns of the experiment groups (e.g. ``beta``, ``mismatch_seed``).
        member, family: column names.
        pool_over: one of ``group_by`` (e.g. ``mismatch_seed``): a family found in more than
            one of its cells also gets a row with ``pooled`` there and as ``member``, pooled
            over every run of those cells (each cell's runs weigh by their number).
        pooled: the value marking pooled rows.

    Returns:
        Columns ``*group_by, family, member, episodes, *TREND_COLUMNS``, in the order of
        first appearance (members sorted, the pooled row after them; the rows pooled over
        ``pool_over`` last).
    """
    keys = [*group_by, family, member]
    missing = [c for c in (*keys, "episode", "ttt", "ue_ttt") if c not in episodes.columns]
    if missing:
        raise ValueError(f"training episodes lack columns {missing}")
    if pool_over is not None and pool_over not in group_by:
        raise ValueError(f"pool_over {pool_over!r} is not one of group_by {list(group_by)}")
    rows = []

    def add(key: tuple, seed: object, series: pd.Series) -> None:
        rows.append([*key, seed, len(series), *trend_columns(curve_trend(series)).values()])

    for key, runs in episodes.groupby([*group_by, family], sort=False, dropna=False):
        label = ", ".join(f"{c}={v}" for c, v in zip([*group_by, family], key, strict=True))
        tables = [run for _, run in sorted(runs.groupby(member, sort=False),
                                           key=lambda item: item[0])]
        for run in tables:
            seed = run[member].iloc[0]
            add(key, seed, excess(run, f"training episodes of {label}, {member}={seed}"))
        if len(tables) > 1:
            add(key, pooled, pooled_excess(tables, f"training runs of {label}"))
    if pool_over is not None:
        outer = [c for c in group_by if c != pool_over]
        for key, runs in episodes.groupby([*outer, family], sort=False, dropna=False):
            if runs[pool_over].nunique(dropna=False) < 2:
                continue
            label = ", ".join(f"{c}={v}" for c, v in zip([*outer, family], key, strict=True))
            tables = [run for _, run in runs.groupby([pool_over, member], sort=True)]
            values = dict(zip([*outer, family], key, strict=True)) | {pool_over: pooled}
            add(tuple(values[c] for c in [*group_by, family]), pooled,
                pooled_excess(tables, f"training runs of {label} over {pool_over}"))
    columns = [*group_by, family, member, "episodes", *TREND_COLUMNS]
    return pd.DataFrame(rows, columns=columns)


__all__ = ["CurveTrend", "FALLS", "METHOD", "TREND_COLUMNS", "WelchInterval", "curve_table",
           "curve_trend", "excess", "pooled_excess", "run_trend_columns", "trend_columns",
           "verdict", "welch_interval"]
