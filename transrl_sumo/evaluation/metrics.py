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
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import pandas as pd

SECONDS_PER_HOUR = 3600.0
"""Divide veh·s by this to get veh·h."""

SUMMARY_VALUE_COLUMNS = (
    "policy",
    "episodes",
    "mean_ttt_veh_h",
    "sd_ttt_veh_h",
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


def _policy_row(ttt_veh_h: np.ndarray, reference_veh_h: np.ndarray | None,
                share: float) -> dict[str, float | int]:
    n = ttt_veh_h.size
    mean = float(ttt_veh_h.mean())
    row: dict[str, float | int] = {
        "episodes": n,
        "mean_ttt_veh_h": mean,
        "sd_ttt_veh_h": float(ttt_veh_h.std(ddof=1)) if n > 1 else math.nan,
        "cvar_veh_h": cvar(ttt_veh_h, share),
        "cttrar_veh_h": math.nan,
        "improvement_vs_reference": math.nan,
    }
    if reference_veh_h is not None:
        row["cttrar_veh_h"] = cttrar(reference_veh_h, ttt_veh_h, share)
        row["improvement_vs_reference"] = 1.0 - mean / float(reference_veh_h.mean())
    return row


def split_groups(episodes: pd.DataFrame,
                 group_cols: list[str]) -> list[tuple[tuple, pd.DataFrame]]:
    """(key tuple, rows) per experiment group in order of appearance; one group if none."""
    if not group_cols:
        return [((), episodes)]
    return [(key if isinstance(key, tuple) else (key,), rows)
            for key, rows in episodes.groupby(group_cols, sort=False, dropna=False)]


def summarise_policies(episodes: pd.DataFrame, reference: str = "ue", share: float = 0.1,
                       group_by: list[str] | None = None) -> pd.DataFrame:
    """One row per (group, policy): mean, SD, CVaR and CTTRaR of TTT, in veh·h.

    Args:
        episodes: one row per episode with at least ``policy``, ``seed`` and ``ttt`` (veh·s).
        reference: policy that CTTRaR and the improvement are measured against (UE).
        share: CVaR tail share in (0, 1]; 0.1 gives CVaR10% / CTTRaR10%.
        group_by: columns identifying experiment groups (e.g. ``["scenario", "beta"]``);
            each group is summarised on its own. ``None`` treats all rows as one group.

    Returns:
        Columns ``[*group_by, policy, episodes, mean_ttt_veh_h, sd_ttt_veh_h (ddof=1, NaN
        for one episode), cvar_veh_h, cttrar_veh_h, improvement_vs_reference]``; groups and
        policies in order of first appearance. ``cttrar_veh_h`` and
        ``improvement_vs_reference`` (``1 - mean / mean_reference``, a fraction) are NaN in
        groups without the reference policy. ``attrs`` holds ``share`` and ``reference``.

    Raises:
        ValueError: missing columns, no rows, non-finite TTT, or policies of a group that
            did not run the same seeds exactly once each (common random numbers).
    """
    group_cols = list(group_by or [])
    missing = [col for col in (*_REQUIRED_COLUMNS, *group_cols) if col not in episodes.columns]
    if missing:
        raise ValueError(f"episodes lack columns {missing}")
    if episodes.empty:
        raise ValueError("episodes is empty")
    tail_count(1, share)  # validates share

    groups = split_groups(episodes, group_cols)

    rows: list[dict[str, object]] = []
    for key, group in groups:
        label = _group_label(group_cols, key)
        check_common_seeds(group, label, reference)
        ttt_veh_h = {
            str(policy): _as_values(part["ttt"].to_numpy(dtype=float),
                                    f"ttt of {policy!r} ({label})") / SECONDS_PER_HOUR
            for policy, part in group.groupby("policy", sort=False)
        }
        reference_veh_h = ttt_veh_h.get(reference)
        for policy, values in ttt_veh_h.items():
            row: dict[str, object] = dict(zip(group_cols, key, strict=True))
            row["policy"] = policy
            row.update(_policy_row(values, reference_veh_h, share))
            rows.append(row)

    summary = pd.DataFrame(rows, columns=[*group_cols, *SUMMARY_VALUE_COLUMNS])
    summary["episodes"] = summary["episodes"].astype(int)
    summary.attrs["share"] = share
    summary.attrs["reference"] = reference
    return summary
