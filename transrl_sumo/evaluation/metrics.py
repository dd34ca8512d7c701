"""Reliability metrics over episodes run on common random demand.

Definitions (the paper's reliability measure, ``x`` = ``share``, 10 % by default):

* ``CVaR_x(TTT)`` is the mean of the worst ``x`` share of episodes, i.e. those with the
  highest TTT. With ``n`` episodes it is the mean of the ``k = ceil(x * n)`` largest values
  (at least one). ``x * n`` is rounded to 9 decimals before the ceiling, so that floating
  point noise such as ``0.07 * 100 = 7.000000000000001`` still gives ``k = 7``. No
  interpolation between order statistics is done.
* ``CTTRaR_x = CVaR_x(TTT_reference) - CVaR_x(TTT_method)``, the reference being UE (the
  ``"ue"`` policy, no control). Positive means the method is more reliable than no control.

Episode data (a :class:`pandas.DataFrame`, one row per episode) holds TTT in veh·s in the
column ``ttt``; :func:`summarise_policies` reports veh·h.

Telling methods apart (paired comparison on common random demand):

* The paired difference of a policy to a reference (pre-DSO by default) is, per common demand
  seed ``s``, ``d_s = TTT_policy(s) - TTT_reference(s)``; its mean with the Student-t
  interval ``mean -/+ t_{0.975, n-1} * SD(d) / sqrt(n)`` over the ``n`` demand seeds
  (:func:`paired_difference`, :func:`mean_interval`; t quantiles by :func:`t_quantile`,
  no SciPy needed).
* Pooling over training seeds (a policy *family*, :func:`with_families`) and over cells such
  as mismatch draws (``pool_over``): per demand seed, ``d_s`` is averaged over the training
  seeds of the family (within each cell, against that cell's reference) and then over the
  cells; the t-interval is taken over demand seeds of these averages. Its mean is the mean of
  the per-training-seed (per-draw) mean differences, the pairing by demand seed is kept, and
  the interval covers demand variability conditional on the trained models and the draws
  (two training seeds cannot estimate the spread between training runs; the per-seed rows
  show it).
* :func:`episodes_for_half_width` turns pilot differences into an evaluation count.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from statistics import NormalDist

import numpy as np
import numpy.typing as npt
import pandas as pd

SECONDS_PER_HOUR = 3600.0
"""Divide veh·s by this to get veh·h."""

SUMMARY_VALUE_COLUMNS = (
    "policy",
    "units",
    "episodes",
    "mean_ttt_veh_h",
    "sd_ttt_veh_h",
    "se_veh_h",
    "cvar_veh_h",
    "cttrar_veh_h",
    "improvement_vs_reference",
)
"""Columns of :func:`summarise_policies` after the group columns, in order."""

_REQUIRED_COLUMNS = ("policy", "seed", "ttt")


def _as_values(values: npt.ArrayLike, name: str) -> np.ndarray:
    """``values`` as a non-empty, finite, one-dimensional float array."""
    array = np.asarray(values, dtype=float)
    if array.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {array.shape}")
    if array.size == 0:
        raise ValueError(f"{name} is empty")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return array


def tail_count(n: int, share: float = 0.1) -> int:
    """Number of worst episodes that CVaR averages: ``max(1, ceil(share * n))``.

    Args:
        n: number of episodes (> 0).
        share: tail share in (0, 1], e.g. 0.1 for CVaR10%.
    """
    if n <= 0:
        raise ValueError(f"the number of episodes must be positive, got {n}")
    if not 0.0 < share <= 1.0:
        raise ValueError(f"the CVaR share must be in (0, 1], got {share}")
    return max(1, math.ceil(round(share * n, 9)))


def cvar(values: npt.ArrayLike, share: float = 0.1) -> float:
    """Conditional value at risk: mean of the ``ceil(share * n)`` largest values.

    Args:
        values: one value per episode, e.g. TTT in veh·s (the result has the same unit).
        share: worst share of episodes averaged, in (0, 1]; 0.1 gives CVaR10%.

    Returns:
        The mean of the worst (highest) values, in the unit of ``values``.
    """
    array = _as_values(values, "values")
    k = tail_count(array.size, share)
    return float(np.sort(array)[-k:].mean())


def cttrar(reference_values: npt.ArrayLike, values: npt.ArrayLike, share: float = 0.1) -> float:
    """``CVaR_share(reference_values) - CVaR_share(values)``, in the unit of the inputs.

    Args:
        reference_values: TTT per episode of the reference (UE, no control).
        values: TTT per episode of the method, same unit.
        share: tail share in (0, 1].

    Returns:
        Positive when the method's worst episodes are better than the reference's.
    """
    return cvar(reference_values, share) - cvar(values, share)


def worse_than_reference_share(ttt: npt.ArrayLike, reference_ttt: npt.ArrayLike) -> float:
    """Share of paired episodes in which the method's TTT is strictly above the reference's.

    Args:
        ttt: the method's TTT per episode.
        reference_ttt: the reference's TTT, same unit; element ``i`` must come from the same
            seed as ``ttt[i]`` (common random numbers).

    Returns:
        A fraction in [0, 1]; ties count as not worse.
    """
    method = _as_values(ttt, "ttt")
    reference = _as_values(reference_ttt, "reference_ttt")
    if method.shape != reference.shape:
        raise ValueError(
            f"paired episodes required: ttt has {method.size} values, "
            f"reference_ttt has {reference.size}"
        )
    return float(np.mean(method > reference))


# --- Student t interval ------------------------------------------------------------------

_NORMAL_DF = 1e7
"""Degrees of freedom from which the t distribution is replaced by the standard normal."""


def _beta_fraction(a: float, b: float, x: float) -> float:
    """Continued fraction of the regularized incomplete beta function (modified Lentz)."""
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    result = d
    for m in range(1, 1000):
        for numerator in (m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
                          -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))):
            d = 1.0 + numerator * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + numerator / c
            c = c if abs(c) > tiny else tiny
            result *= c * d
        if abs(c * d - 1.0) < 1e-15:
            break
    return result


def regularized_incomplete_beta(a: float, b: float, x: float) -> float:
    """``I_x(a, b)`` for ``a, b > 0`` and ``x`` in [0, 1] (continued fraction, ~1e-14)."""
    if not (a > 0 and b > 0):
        raise ValueError(f"a and b must be positive, got a={a}, b={b}")
    if not 0.0 <= x <= 1.0:
        raise ValueError(f"x must be in [0, 1], got {x}")
    if x in (0.0, 1.0):
        return x
    log_front = (math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
                 + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(log_front) * _beta_fraction(a, b, x) / a
    return 1.0 - math.exp(log_front) * _beta_fraction(b, a, 1.0 - x) / b


def _check_df(df: float) -> None:
    if not df > 0:  # also rejects NaN
        raise ValueError(f"degrees of freedom must be positive, got {df}")


def t_cdf(t: float, df: float) -> float:
    """``P(T <= t)`` for Student's t with ``df > 0`` degrees of freedom (may be non-integer)."""
    _check_df(df)
    if df >= _NORMAL_DF:
        return NormalDist().cdf(t)
    tail = 0.5 * regularized_incomplete_beta(df / 2.0, 0.5, df / (df + t * t))
    return 1.0 - tail if t > 0 else tail


@lru_cache(maxsize=4096)
def t_quantile(p: float, df: float) -> float:
    """The ``p`` quantile of Student's t with ``df`` degrees of freedom.

    Computed by bisection on :func:`t_cdf` to a relative 1e-13 (no SciPy needed); the
    standard normal quantile for ``df >= 1e7`` or ``df = inf``.

    Args:
        p: probability in (0, 1), e.g. 0.975 for a two-sided 95 % interval.
        df: degrees of freedom, > 0 (``n - 1`` for the mean of ``n`` values).
    """
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must be in (0, 1), got {p}")
    _check_df(df)
    if df >= _NORMAL_DF:
        return NormalDist().inv_cdf(p)
    if p < 0.5:
        return -t_quantile(1.0 - p, df)
    if p == 0.5:
        return 0.0
    low, high = 0.0, 1.0
    while t_cdf(high, df) < p:
        low, high = high, 2.0 * high
    while high - low > 1e-13 * high:
        middle = 0.5 * (low + high)
        if t_cdf(middle, df) < p:
            low = middle
        else:
            high = middle
    return 0.5 * (low + high)


def _check_confidence(confidence: float) -> None:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"the confidence level must be in (0, 1), got {confidence}")


@dataclass(frozen=True)
class Interval:
    """A mean with its standard error and two-sided Student-t confidence interval.

    Attributes:
        mean: mean of the values (their unit, e.g. veh·h).
        se: standard error ``SD / sqrt(n)`` (SD with ddof=1); NaN for ``n = 1``.
        low, high: ``mean -/+ t_{(1 + confidence) / 2, n - 1} * se``; NaN for ``n = 1``.
        n: number of values (for a paired difference: of common demand seeds).
        confidence: coverage of the interval, e.g. 0.95.
    """

    mean: float
    se: float
    low: float
    high: float
    n: int
    confidence: float

    @property
    def half_width(self) -> float:
        """``(high - low) / 2``; NaN for ``n = 1``."""
        return 0.5 * (self.high - self.low)


def standard_error(values: npt.ArrayLike) -> float:
    """``SD / sqrt(n)`` of the mean of ``values`` (SD with ddof=1); NaN for one value."""
    array = _as_values(values, "values")
    if array.size < 2:
        return math.nan
    return float(array.std(ddof=1) / math.sqrt(array.size))


def mean_interval(values: npt.ArrayLike, confidence: float = 0.95) -> Interval:
    """Mean of ``values`` with its Student-t interval (``n - 1`` degrees of freedom).

    For paired differences on common seeds this is the paired t-interval.
    """
    _check_confidence(confidence)
    array = _as_values(values, "values")
    mean = float(array.mean())
    se = standard_error(array)
    if math.isnan(se):
        return Interval(mean, se, math.nan, math.nan, int(array.size), confidence)
    half = t_quantile(0.5 + confidence / 2.0, array.size - 1) * se
    return Interval(mean, se, mean - half, mean + half, int(array.size), confidence)


def episodes_for_half_width(diffs: npt.ArrayLike, target: float,
                            confidence: float = 0.95) -> int:
    """Episodes needed for a paired-difference interval of half-width at most ``target``.

    Takes the pilot's sample SD ``s`` (ddof=1) of the per-seed paired differences as the true
    SD and returns the smallest ``n >= 2`` with ``t_{(1 + confidence) / 2, n - 1} * s /
    sqrt(n) <= target``.

    Args:
        diffs: pilot paired differences, one per common demand seed (e.g. veh·h), >= 2.
        target: wanted half-width, same unit, > 0 (e.g. 1 veh·h).
        confidence: coverage of the interval.
    """
    _check_confidence(confidence)
    array = _as_values(diffs, "diffs")
    if array.size < 2:
        raise ValueError(f"diffs needs at least 2 pilot differences, got {array.size}")
    if not target > 0:
        raise ValueError(f"target half-width must be positive, got {target}")
    sd = float(array.std(ddof=1))
    p = 0.5 + confidence / 2.0

    def half_width(n: int) -> float:
        return t_quantile(p, n - 1) * sd / math.sqrt(n)

    # the normal approximation is a lower bound (t > z); the half-width falls with n
    n = max(2, math.ceil((NormalDist().inv_cdf(p) * sd / target) ** 2))
    while half_width(n) > target:
        n += 1
    while n > 2 and half_width(n - 1) <= target:
        n -= 1
    return n


def _group_label(group_by: Sequence[str], key: tuple) -> str:
    if not group_by:
        return "all episodes"
    return ", ".join(f"{col}={value!r}" for col, value in zip(group_by, key, strict=True))


def check_common_seeds(group: pd.DataFrame, label: str = "all episodes",
                       reference: str | None = None) -> None:
    """Raise ``ValueError`` unless every policy in ``group`` ran the same set of seeds once.

    Common random numbers are required for the paired comparison. The seed set of
    ``reference`` (or, if absent, of the first policy) is the one the others must match.
    """
    seeds: dict[str, pd.Series] = {
        str(policy): rows["seed"] for policy, rows in group.groupby("policy", sort=False)
    }
    for policy, policy_seeds in seeds.items():
        duplicated = sorted(policy_seeds[policy_seeds.duplicated()].unique().tolist())
        if duplicated:
            raise ValueError(
                f"{label}: policy {policy!r} ran seeds {duplicated} more than once; "
                "each seed must appear once per policy"
            )
    base = reference if reference in seeds else next(iter(seeds))
    base_set = set(seeds[base].tolist())
    for policy, policy_seeds in seeds.items():
        policy_set = set(policy_seeds.tolist())
        if policy_set != base_set:
            missing = sorted(base_set - policy_set)
            extra = sorted(policy_set - base_set)
            raise ValueError(
                f"{label}: policies have different seed sets (common random numbers are "
                f"required): {policy!r} compared with {base!r} lacks seeds {missing} and "
                f"has extra seeds {extra}"
            )


def split_groups(episodes: pd.DataFrame,
                 group_cols: list[str]) -> list[tuple[tuple, pd.DataFrame]]:
    """(key tuple, rows) per experiment group in order of appearance; one group if none."""
    if not group_cols:
        return [((), episodes)]
    return [(key if isinstance(key, tuple) else (key,), rows)
            for key, rows in episodes.groupby(group_cols, sort=False, dropna=False)]


# --- Policy families (training seeds) and pooling ----------------------------------------

def member_name(family: str, train_seed: int) -> str:
    """Policy name of one training seed of a learned policy family: ``"<family> #<seed>"``."""
    return f"{family} #{train_seed}"


def with_families(episodes: pd.DataFrame) -> pd.DataFrame:
    """A copy of ``episodes`` with the columns ``family`` and ``train_seed`` filled.

    Representation: ``policy`` names one evaluated policy and is unique per trained model
    (e.g. ``"transrl(sigma=0.1) #0"``, see :func:`member_name`); ``family`` names the method
    whose training seeds are pooled (``"transrl(sigma=0.1)"``) and ``train_seed`` the seed the
    model was trained with. Missing or NaN ``family`` defaults to ``policy``, missing
    ``train_seed`` to NaN (a policy that is not learned, e.g. ``ue`` or ``pre-dso``).
    """
    frame = episodes.copy()
    if "family" not in frame.columns:
        frame["family"] = frame["policy"]
    else:
        frame["family"] = frame["family"].where(frame["family"].notna(), frame["policy"])
    if "train_seed" not in frame.columns:
        frame["train_seed"] = math.nan
    return frame


def assign_training_seeds(episodes: pd.DataFrame, train_seeds: Mapping[str, int],
                          column: str = "spec") -> pd.DataFrame:
    """Tag the episodes of learned models with their family and training seed.

    Rows whose ``column`` (by default the evaluated policy specification, e.g. the path of
    a ``model.zip``) is a key of ``train_seeds`` get ``family`` = their ``policy``,
    ``train_seed`` = the mapped seed and ``policy`` = :func:`member_name` of both; the other
    rows keep their policy (family = policy, train_seed = NaN). Returns a copy.
    """
    if column not in episodes.columns:
        raise ValueError(f"episodes lack column {column!r}")
    frame = with_families(episodes)
    seeds = frame[column].map(train_seeds).to_numpy(dtype=float)
    learned = ~np.isnan(seeds)
    family = frame["policy"].to_numpy()[learned]
    frame.loc[learned, "family"] = family
    frame.loc[learned, "train_seed"] = seeds[learned]
    frame.loc[learned, "policy"] = [member_name(str(f), int(s))
                                    for f, s in zip(family, seeds[learned], strict=True)]
    return frame


def broadcast_shared_rows(episodes: pd.DataFrame, column: str) -> pd.DataFrame:
    """Copy rows whose ``column`` is NaN into every value of ``column`` present elsewhere.

    For policies that do not depend on a mismatch draw (``ue``, ``so-sumo``: SUMO only),
    evaluated once with ``mismatch_seed`` = NaN: afterwards every draw holds their rows, so
    per-draw and pooled summaries compare against them on the same demand seeds.
    """
    if column not in episodes.columns:
        raise ValueError(f"episodes lack column {column!r}")
    shared = episodes[episodes[column].isna()]
    own = episodes[episodes[column].notna()]
    values = list(dict.fromkeys(own[column].tolist()))
    if shared.empty or not values:
        return episodes.copy()
    copies = [shared.assign(**{column: value}) for value in values]
    return pd.concat([own, *copies], ignore_index=True)


@dataclass(frozen=True)
class _Pooled:
    """One summary row's data: TTT per demand seed (veh·h) averaged over its units."""

    values: pd.Series  # index: demand seed (sorted)
    cvar: float  # mean over cells of the mean over members of the per-member CVaR
    units: int  # members summed over cells (1 for a plain policy)


def _cells(group: pd.DataFrame, pool_over: list[str], label: str,
           reference: str | None = None) -> list[tuple[str, pd.DataFrame]]:
    """The cells pooled into one group, each checked for common seeds, with equal seeds."""
    cells = [(label if not pool_over else f"{label}, {_group_label(pool_over, key)}", rows)
             for key, rows in split_groups(group, pool_over)]
    seed_sets = []
    for cell_label, rows in cells:
        check_common_seeds(rows, cell_label, reference)
        seed_sets.append(set(rows["seed"].tolist()))
    for (cell_label, _), seeds in zip(cells, seed_sets, strict=True):
        if seeds != seed_sets[0]:
            raise ValueError(
                f"{cell_label}: pooling over {pool_over} needs the same demand seeds in every "
                f"cell, got {sorted(seeds)} here and {sorted(seed_sets[0])} in {cells[0][0]}")
    return cells


def _pool(cells: list[tuple[str, pd.DataFrame]], key_col: str, key: str,
          share: float) -> _Pooled | None:
    """Average ``key``'s TTT per demand seed over its members, then over cells (None if absent).

    Raises ``ValueError`` if ``key`` is in some cells only.
    """
    per_cell, cvars, units, missing = [], [], 0, []
    for cell_label, cell in cells:
        rows = cell[cell[key_col] == key]
        if rows.empty:
            missing.append(cell_label)
            continue
        table = rows.pivot(index="seed", columns="policy", values="ttt").sort_index()
        table = table / SECONDS_PER_HOUR
        per_cell.append(table.mean(axis=1))
        cvars.append(float(np.mean([cvar(table[col].to_numpy(), share)
                                    for col in table.columns])))
        units += table.shape[1]
    if not per_cell:
        return None
    if missing:
        raise ValueError(f"{missing[0]}: {key_col} {key!r} has no episodes, but it has in other "
                         "cells pooled with it; every policy must run in every cell")
    values = pd.concat(per_cell, axis=1).mean(axis=1)
    return _Pooled(values, float(np.mean(cvars)), units)


def _check_episodes(episodes: pd.DataFrame, columns: Sequence[str]) -> None:
    missing = [col for col in (*_REQUIRED_COLUMNS, *columns) if col not in episodes.columns]
    if missing:
        raise ValueError(f"episodes lack columns {missing}")
    if episodes.empty:
        raise ValueError("episodes is empty")


def _check_finite(group: pd.DataFrame, label: str) -> None:
    for policy, part in group.groupby("policy", sort=False):
        _as_values(part["ttt"].to_numpy(dtype=float), f"ttt of {policy!r} ({label})")


def _prepare(episodes: pd.DataFrame, by_family: bool, pool_over: Sequence[str],
             group_by: Sequence[str] = ()) -> tuple[pd.DataFrame, str]:
    _check_episodes(episodes, [*group_by, *pool_over])
    overlap = set(group_by) & set(pool_over)
    if overlap:
        raise ValueError(f"columns {sorted(overlap)} are both grouped by and pooled over")
    if by_family:
        return with_families(episodes), "family"
    return episodes, "policy"


def paired_differences(episodes: pd.DataFrame, policy: str, reference: str, *,
                       by_family: bool = False, pool_over: Sequence[str] = ()) -> pd.Series:
    """Per common demand seed, TTT(policy) - TTT(reference) in veh·h.

    ``episodes`` holds one experiment group (e.g. one beta). With ``by_family`` ``policy``
    and ``reference`` name families and each family's TTT is first averaged over its
    members (training seeds) per demand seed; with ``pool_over`` (e.g. ``["mismatch_seed"]``)
    the differences are then averaged per demand seed over the cells of those columns, the
    reference being matched within each cell. The pairing by demand seed is kept throughout.

    Returns:
        A Series indexed by demand seed (sorted), named ``diff_veh_h``.
    """
    frame, key_col = _prepare(episodes, by_family, pool_over)
    _check_finite(frame, "all episodes")
    cells = _cells(frame, list(pool_over), "all episodes", reference)
    pooled = {}
    for name in (policy, reference):
        pooled[name] = _pool(cells, key_col, name, 0.1)
        if pooled[name] is None:
            raise ValueError(f"episodes hold no {key_col} {name!r}")
    return (pooled[policy].values - pooled[reference].values).rename("diff_veh_h")


def paired_difference(episodes: pd.DataFrame, policy: str, reference: str, *,
                      confidence: float = 0.95, by_family: bool = False,
                      pool_over: Sequence[str] = ()) -> Interval:
    """Mean paired difference TTT(policy) - TTT(reference) (veh·h) with its t-interval.

    The interval is Student's t over the ``n`` common demand seeds of
    :func:`paired_differences` (``n - 1`` degrees of freedom): with pooling, the seed-wise
    average over training seeds / cells is the paired observation, so the mean equals the
    mean of the per-training-seed (per-cell) mean differences. The interval expresses
    demand variability only, conditional on the trained models and mismatch draws.
    """
    _check_confidence(confidence)
    diffs = paired_differences(episodes, policy, reference, by_family=by_family,
                               pool_over=pool_over)
    return mean_interval(diffs.to_numpy(), confidence)


def diff_column(paired_with: str) -> str:
    """Summary column of the mean paired difference against ``paired_with``."""
    return f"diff_vs_{paired_with}_veh_h"


_DIFF_COLUMN = re.compile(r"^diff_vs_(.+)_veh_h$")


def paired_column(summary: pd.DataFrame) -> tuple[str, str] | None:
    """``(column, paired policy)`` of a summary's paired difference (found by name, so also
    after a CSV round trip), or ``None`` if it has none or only NaN values."""
    for column in summary.columns:
        match = _DIFF_COLUMN.match(str(column))
        if match and summary[column].notna().any():
            return str(column), match.group(1)
    return None


DIFF_VALUE_COLUMNS = ("diff_se_veh_h", "diff_ci_low_veh_h", "diff_ci_high_veh_h", "n_pairs")
"""Columns after :func:`diff_column` in a summary with ``paired_with``, in order."""


def _summary_row(pooled: _Pooled, reference: _Pooled | None, paired: _Pooled | None,
                 confidence: float) -> dict[str, float | int]:
    values = pooled.values.to_numpy()
    n = values.size
    mean = float(values.mean())
    row: dict[str, float | int] = {
        "units": pooled.units,
        "episodes": n,
        "mean_ttt_veh_h": mean,
        "sd_ttt_veh_h": float(values.std(ddof=1)) if n > 1 else math.nan,
        "se_veh_h": standard_error(values),
        "cvar_veh_h": pooled.cvar,
        "cttrar_veh_h": math.nan,
        "improvement_vs_reference": math.nan,
    }
    if reference is not None:
        row["cttrar_veh_h"] = reference.cvar - pooled.cvar
        row["improvement_vs_reference"] = 1.0 - mean / float(reference.values.mean())
    row["diff"], row["diff_se_veh_h"] = math.nan, math.nan
    row["diff_ci_low_veh_h"], row["diff_ci_high_veh_h"], row["n_pairs"] = math.nan, math.nan, 0
    if paired is not None:
        interval = mean_interval(values - paired.values.to_numpy(), confidence)
        row.update({"diff": interval.mean, "diff_se_veh_h": interval.se,
                    "diff_ci_low_veh_h": interval.low, "diff_ci_high_veh_h": interval.high,
                    "n_pairs": interval.n})
    return row


def summarise_policies(episodes: pd.DataFrame, reference: str = "ue", share: float = 0.1,
                       group_by: list[str] | None = None, *,
                       paired_with: str | None = "pre-dso", confidence: float = 0.95,
                       by_family: bool = False,
                       pool_over: Sequence[str] = ()) -> pd.DataFrame:
    """One row per (group, policy): mean, SD, SE, CVaR, CTTRaR of TTT and the paired
    difference to ``paired_with`` with its confidence interval, in veh·h.

    Args:
        episodes: one row per episode with at least ``policy``, ``seed`` (the demand seed)
            and ``ttt`` (veh·s); optionally ``family`` / ``train_seed`` (see
            :func:`with_families`).
        reference: policy that CTTRaR and the improvement are measured against (UE).
        share: CVaR tail share in (0, 1]; 0.1 gives CVaR10% / CTTRaR10%.
        group_by: columns identifying experiment groups (e.g. ``["beta"]`` or ``["beta",
            "mismatch_seed"]``); each group is summarised on its own. ``None``: one group.
        paired_with: policy (family with ``by_family``) of the paired difference; ``None``
            leaves the difference columns out. Groups without it get NaN and ``n_pairs`` 0.
        confidence: coverage of the difference's interval.
        by_family: one row per ``family`` instead of per ``policy``: its members (training
            seeds) are averaged per demand seed.
        pool_over: columns (e.g. ``["mismatch_seed"]``) whose cells are pooled within each
            group: every policy must run in every cell on the same demand seeds; the
            reference and ``paired_with`` are matched within each cell.

    Returns:
        Columns ``[*group_by, policy, units, episodes, mean_ttt_veh_h, sd_ttt_veh_h,
        se_veh_h, cvar_veh_h, cttrar_veh_h, improvement_vs_reference]`` and, with
        ``paired_with``, ``[diff_vs_<paired_with>_veh_h, diff_se_veh_h, diff_ci_low_veh_h,
        diff_ci_high_veh_h, n_pairs]``; groups and policies in order of first appearance.
        ``policy`` holds the family name with ``by_family``. Per row, with ``y_s`` the TTT
        on demand seed ``s`` averaged over the row's units (members x cells; ``units`` of
        them; 1 and the raw TTT for a plain policy): ``episodes`` = number of demand seeds,
        mean, SD (ddof=1; NaN for one seed) and ``se`` = SD / sqrt(n) of ``y_s``; CVaR =
        mean over units of each unit's CVaR; CTTRaR = CVaR(reference) - CVaR; improvement
        = ``1 - mean / mean_reference``; the difference is the mean over demand seeds of
        ``y_s - y_s(paired_with)`` with its Student-t interval (``n - 1`` degrees of
        freedom) and standard error, ``n_pairs`` = seeds paired. ``attrs`` holds
        ``share``, ``reference``, ``paired_with``, ``confidence``, ``by_family`` and
        ``pool_over``.

    Raises:
        ValueError: missing columns, no rows, non-finite TTT, policies of a cell that did
            not run the same seeds exactly once each (common random numbers), or pooled
            cells with different demand seeds or policies.
    """
    group_cols = list(group_by or [])
    pool_cols = list(pool_over)
    tail_count(1, share)  # validates share
    _check_confidence(confidence)
    frame, key_col = _prepare(episodes, by_family, pool_cols, group_cols)

    rows: list[dict[str, object]] = []
    for key, group in split_groups(frame, group_cols):
        label = _group_label(group_cols, key)
        _check_finite(group, label)
        cells = _cells(group, pool_cols, label, reference)
        pooled = {str(name): _pool(cells, key_col, name, share)
                  for name in dict.fromkeys(group[key_col].tolist())}
        for name, data in pooled.items():
            assert data is not None
            row: dict[str, object] = dict(zip(group_cols, key, strict=True))
            row["policy"] = name
            row.update(_summary_row(data, pooled.get(reference),
                                    pooled.get(paired_with) if paired_with else None,
                                    confidence))
            rows.append(row)

    diff_cols = [diff_column(paired_with), *DIFF_VALUE_COLUMNS] if paired_with else []
    summary = pd.DataFrame(rows).rename(
        columns={"diff": diff_column(paired_with)} if paired_with else {})
    summary = summary.reindex(columns=[*group_cols, *SUMMARY_VALUE_COLUMNS, *diff_cols])
    for col in ("units", "episodes", *(["n_pairs"] if paired_with else [])):
        summary[col] = summary[col].astype(int)
    summary.attrs.update({"share": share, "reference": reference, "paired_with": paired_with,
                          "confidence": confidence, "by_family": by_family,
                          "pool_over": pool_cols})
    return summary
