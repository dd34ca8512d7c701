"""Reliability metrics against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from transrl_sumo.evaluation.metrics import (
    assign_training_seeds,
    broadcast_shared_rows,
    cttrar,
    cvar,
    episodes_for_half_width,
    mean_interval,
    member_name,
    paired_difference,
    paired_differences,
    regularized_incomplete_beta,
    standard_error,
    summarise_policies,
    t_cdf,
    t_quantile,
    tail_count,
    with_families,
    worse_than_reference_share,
)

H = 3600.0  # veh·s per veh·h


def test_cvar_takes_the_ceil_share_largest_values() -> None:
    values = list(range(1, 11))
    assert cvar(values, 0.1) == 10.0
    assert cvar(values, 0.25) == 9.0  # ceil(2.5) = 3 largest: (8 + 9 + 10) / 3
    assert cvar(values, 0.2) == 9.5
    assert cvar(values, 1.0) == 5.5
    assert cvar(np.array(values[::-1]), 0.3) == 9.0  # order does not matter


def test_cvar_tail_count_is_robust_to_float_noise() -> None:
    assert 0.07 * 100 > 7  # 7.000000000000001
    assert tail_count(100, 0.07) == 7
    assert cvar(np.arange(1.0, 101.0), 0.07) == 97.0  # mean of 94..100
    assert tail_count(30, 0.1) == 3
    assert tail_count(5, 0.1) == 1  # ceil(0.5)


@pytest.mark.parametrize("values,share", [([], 0.1), ([1.0, math.nan], 0.1),
                                          ([1.0, 2.0], 0.0), ([1.0, 2.0], 1.5),
                                          ([[1.0, 2.0]], 0.1)])
def test_cvar_rejects_bad_input(values: list, share: float) -> None:
    with pytest.raises(ValueError):
        cvar(values, share)


def test_cttrar_by_hand() -> None:
    reference = [10.0, 20.0, 30.0, 40.0, 50.0]
    method = [12.0, 18.0, 25.0, 30.0, 34.0]
    # share 0.4 -> ceil(2) = 2 worst: UE (40 + 50) / 2 = 45, method (30 + 34) / 2 = 32
    assert cttrar(reference, method, 0.4) == pytest.approx(13.0)
    # share 0.1 -> ceil(0.5) = 1 worst: 50 - 34
    assert cttrar(reference, method, 0.1) == pytest.approx(16.0)
    assert cttrar(method, reference, 0.1) == pytest.approx(-16.0)


def test_worse_than_reference_share_by_hand() -> None:
    assert worse_than_reference_share([1.0, 5.0, 3.0, 4.0], [2.0, 4.0, 3.0, 1.0]) == 0.5
    assert worse_than_reference_share([1.0, 2.0], [3.0, 4.0]) == 0.0
    with pytest.raises(ValueError, match="paired"):
        worse_than_reference_share([1.0, 2.0], [1.0])


def _episodes() -> pd.DataFrame:
    """Two policies on seeds 1-4; TTT in veh·s (hours x 3600). ``tr`` appears first."""
    rows = []
    for seed, tr_h, ue_h in zip([1, 2, 3, 4], [1, 1, 2, 3], [1, 2, 3, 4], strict=True):
        rows.append({"policy": "tr", "seed": seed, "ttt": tr_h * H})
        rows.append({"policy": "ue", "seed": seed, "ttt": ue_h * H})
    frame = pd.DataFrame(rows)
    frame["episode"] = frame["seed"] - 1
    frame["arrived"] = 100
    frame["teleports"] = 0
    return frame


def test_summarise_policies_every_value() -> None:
    summary = summarise_policies(_episodes(), reference="ue", share=0.5)
    assert list(summary.columns) == ["policy", "units", "episodes", "mean_ttt_veh_h",
                                     "sd_ttt_veh_h", "se_veh_h", "cvar_veh_h", "cttrar_veh_h",
                                     "improvement_vs_reference", "diff_vs_pre-dso_veh_h",
                                     "diff_se_veh_h", "diff_ci_low_veh_h",
                                     "diff_ci_high_veh_h", "n_pairs"]
    assert summary["policy"].tolist() == ["tr", "ue"]
    tr, ue = summary.iloc[0], summary.iloc[1]
    assert tr["episodes"] == 4 and ue["episodes"] == 4
    # tr: 1, 1, 2, 3 veh·h
    assert tr["mean_ttt_veh_h"] == pytest.approx(1.75)
    assert tr["sd_ttt_veh_h"] == pytest.approx(math.sqrt(2.75 / 3))
    assert tr["se_veh_h"] == pytest.approx(math.sqrt(2.75 / 3) / 2)  # SD / sqrt(4)
    assert tr["units"] == 1
    assert tr["cvar_veh_h"] == pytest.approx(2.5)  # ceil(0.5 * 4) = 2 worst: (2 + 3) / 2
    assert tr["cttrar_veh_h"] == pytest.approx(1.0)  # 3.5 - 2.5
    assert tr["improvement_vs_reference"] == pytest.approx(0.3)  # 1 - 1.75 / 2.5
    # ue: 1, 2, 3, 4 veh·h
    assert ue["mean_ttt_veh_h"] == pytest.approx(2.5)
    assert ue["sd_ttt_veh_h"] == pytest.approx(math.sqrt(5 / 3))
    assert ue["se_veh_h"] == pytest.approx(math.sqrt(5 / 3) / 2)
    assert ue["cvar_veh_h"] == pytest.approx(3.5)
    assert ue["cttrar_veh_h"] == 0.0
    assert ue["improvement_vs_reference"] == 0.0
    # no pre-dso in these episodes: the paired columns are there, empty
    assert summary["diff_vs_pre-dso_veh_h"].isna().all()
    assert summary["n_pairs"].tolist() == [0, 0]
    assert summary.attrs == {"share": 0.5, "reference": "ue", "paired_with": "pre-dso",
                             "confidence": 0.95, "by_family": False, "pool_over": []}


def test_summarise_policies_groups_and_missing_reference() -> None:
    first = _episodes().assign(beta=0.5)
    second = _episodes().query("policy == 'tr'").assign(beta=1.0)
    summary = summarise_policies(pd.concat([first, second]), share=0.25, group_by=["beta"])
    assert list(summary.columns)[:2] == ["beta", "policy"]
    assert summary["beta"].tolist() == [0.5, 0.5, 1.0]
    assert summary["policy"].tolist() == ["tr", "ue", "tr"]
    # share 0.25 -> one worst episode: tr 3, ue 4
    assert summary["cvar_veh_h"].tolist() == pytest.approx([3.0, 4.0, 3.0])
    assert summary["cttrar_veh_h"].iloc[0] == pytest.approx(1.0)
    assert math.isnan(summary["cttrar_veh_h"].iloc[2])
    assert math.isnan(summary["improvement_vs_reference"].iloc[2])
    assert summary["mean_ttt_veh_h"].iloc[2] == pytest.approx(1.75)


def test_single_episode_has_nan_sd() -> None:
    frame = pd.DataFrame({"policy": ["ue"], "seed": [7], "ttt": [7200.0]})
    summary = summarise_policies(frame)
    assert math.isnan(summary["sd_ttt_veh_h"].iloc[0])
    assert summary["cvar_veh_h"].iloc[0] == 2.0


def test_different_seed_sets_raise() -> None:
    frame = _episodes()
    frame.loc[(frame["policy"] == "tr") & (frame["seed"] == 4), "seed"] = 9
    with pytest.raises(ValueError, match=r"different seed sets.*lacks seeds \[4\].*extra "
                                         r"seeds \[9\]"):
        summarise_policies(frame)


def test_seed_check_is_per_group() -> None:
    first = _episodes().assign(beta=0.5)
    second = _episodes().assign(beta=1.0)
    second = second[~((second["policy"] == "ue") & (second["seed"] == 2))]
    with pytest.raises(ValueError, match="beta=1.0"):
        summarise_policies(pd.concat([first, second]), group_by=["beta"])
    # without grouping the union of seeds per policy is equal but seeds repeat
    with pytest.raises(ValueError, match="more than once"):
        summarise_policies(pd.concat([first, second]))


def test_summarise_rejects_missing_columns_and_nan() -> None:
    with pytest.raises(ValueError, match="lack columns"):
        summarise_policies(_episodes().drop(columns="seed"))
    with pytest.raises(ValueError, match="lack columns"):
        summarise_policies(_episodes(), group_by=["beta"])
    frame = _episodes()
    frame.loc[0, "ttt"] = math.nan
    with pytest.raises(ValueError, match="NaN"):
        summarise_policies(frame)


# --- Student t, intervals, paired differences ---------------------------------------------

T3 = 3.182446305  # t_{0.975, 3}, from tables (3.182)


@pytest.mark.parametrize("p,df,expected", [
    (0.975, 1, 12.7062), (0.975, 2, 4.3027), (0.975, 3, 3.1824), (0.975, 10, 2.2281),
    (0.975, 30, 2.0423), (0.975, 100, 1.9840), (0.975, 200, 1.9719), (0.95, 5, 2.0150),
    (0.995, 20, 2.8453), (0.9, 4, 1.5332), (0.975, math.inf, 1.9600),
])
def test_t_quantile_matches_tables(p: float, df: float, expected: float) -> None:
    assert t_quantile(p, df) == pytest.approx(expected, abs=5e-5)
    assert t_quantile(1 - p, df) == pytest.approx(-expected, abs=5e-5)  # symmetric


@pytest.mark.parametrize("p", [0.5, 0.6, 0.9, 0.975, 0.999, 0.9999])
def test_t_quantile_closed_forms(p: float) -> None:
    # df = 1 is the Cauchy distribution; df = 2 has t = (2p - 1) / sqrt(2 p (1 - p))
    assert t_quantile(p, 1) == pytest.approx(math.tan(math.pi * (p - 0.5)), rel=1e-11,
                                             abs=1e-12)
    assert t_quantile(p, 2) == pytest.approx((2 * p - 1) / math.sqrt(2 * p * (1 - p)),
                                             rel=1e-11, abs=1e-12)
    assert t_cdf(t_quantile(p, 7.5), 7.5) == pytest.approx(p, abs=1e-12)  # non-integer df


def test_t_quantile_tends_to_the_normal_and_falls_with_df() -> None:
    quantiles = [t_quantile(0.975, df) for df in (1, 2, 5, 30, 1000, 10**6)]
    assert quantiles == sorted(quantiles, reverse=True)
    assert t_quantile(0.975, 10**6) == pytest.approx(1.959964, abs=1e-5)
    assert t_quantile(0.975, 10**8) == pytest.approx(1.959964, abs=1e-6)  # normal branch


@pytest.mark.parametrize("p,df", [(0.0, 3), (1.0, 3), (0.5, 0), (0.5, -1), (0.5, math.nan)])
def test_t_quantile_rejects_bad_input(p: float, df: float) -> None:
    with pytest.raises(ValueError):
        t_quantile(p, df)


def test_regularized_incomplete_beta_identities() -> None:
    assert regularized_incomplete_beta(1.0, 1.0, 0.3) == pytest.approx(0.3)  # uniform
    assert regularized_incomplete_beta(2.5, 1.0, 0.4) == pytest.approx(0.4 ** 2.5)
    assert regularized_incomplete_beta(1.0, 3.0, 0.2) == pytest.approx(1 - 0.8 ** 3)
    assert regularized_incomplete_beta(4.0, 4.0, 0.5) == pytest.approx(0.5)  # symmetric
    assert regularized_incomplete_beta(2.0, 3.0, 0.0) == 0.0
    assert regularized_incomplete_beta(2.0, 3.0, 1.0) == 1.0


def test_standard_error_and_interval_by_hand() -> None:
    # 1, 1, 2, 3: mean 1.75, squared deviations 0.5625 + 0.5625 + 0.0625 + 1.5625 = 2.75
    assert standard_error([1.0, 1.0, 2.0, 3.0]) == pytest.approx(math.sqrt(2.75 / 3) / 2)
    assert math.isnan(standard_error([5.0]))
    interval = mean_interval([1.0, 1.0, 2.0, 3.0])
    half = T3 * math.sqrt(2.75 / 3) / 2
    assert (interval.mean, interval.n, interval.confidence) == (1.75, 4, 0.95)
    assert interval.low == pytest.approx(1.75 - half)
    assert interval.high == pytest.approx(1.75 + half)
    assert interval.half_width == pytest.approx(half)
    one = mean_interval([5.0])
    assert one.mean == 5.0 and math.isnan(one.se) and math.isnan(one.low)
    with pytest.raises(ValueError, match="confidence"):
        mean_interval([1.0, 2.0], confidence=1.0)


def _three_policies() -> pd.DataFrame:
    """tr, ue and pre-dso on demand seeds 1-4; TTT in veh·h x 3600."""
    rows = []
    for seed, tr_h, ue_h, pre_h in zip([1, 2, 3, 4], [1, 1, 2, 3], [1, 2, 3, 4], [2, 2, 3, 3],
                                       strict=True):
        rows += [{"policy": "tr", "seed": seed, "ttt": tr_h * H},
                 {"policy": "ue", "seed": seed, "ttt": ue_h * H},
                 {"policy": "pre-dso", "seed": seed, "ttt": pre_h * H}]
    return pd.DataFrame(rows)


# The 4-seed example worked by hand: tr - pre-dso per seed = 1-2, 1-2, 2-3, 3-3 = -1, -1, -1, 0
# mean -0.75; deviations -0.25, -0.25, -0.25, 0.75 -> sum of squares 0.75, variance 0.75 / 3 =
# 0.25, SD 0.5, SE 0.5 / sqrt(4) = 0.25; 95 % half-width t_{0.975,3} * 0.25 = 0.7956:
# interval [-1.5456, 0.0456].
def test_paired_difference_four_seeds_by_hand() -> None:
    episodes = _three_policies().sample(frac=1.0, random_state=3)  # order does not matter
    diffs = paired_differences(episodes, "tr", "pre-dso")
    assert diffs.index.tolist() == [1, 2, 3, 4]
    assert diffs.tolist() == [-1.0, -1.0, -1.0, 0.0]
    interval = paired_difference(episodes, "tr", "pre-dso")
    assert interval.mean == pytest.approx(-0.75)
    assert interval.se == pytest.approx(0.25)
    assert interval.low == pytest.approx(-0.75 - T3 * 0.25)
    assert interval.high == pytest.approx(-0.75 + T3 * 0.25)
    assert interval.low == pytest.approx(-1.5456, abs=1e-4)
    assert interval.n == 4
    # the 90 % interval is narrower: t_{0.95,3} = 2.3534
    assert paired_difference(episodes, "tr", "pre-dso", confidence=0.9).high == pytest.approx(
        -0.75 + 2.353363 * 0.25)
    with pytest.raises(ValueError, match="no policy 'dso'"):
        paired_difference(episodes, "dso", "pre-dso")


def test_summary_paired_columns_by_hand() -> None:
    summary = summarise_policies(_three_policies(), share=0.5).set_index("policy")
    tr = summary.loc["tr"]
    assert tr["diff_vs_pre-dso_veh_h"] == pytest.approx(-0.75)
    assert tr["diff_se_veh_h"] == pytest.approx(0.25)
    assert (tr["diff_ci_low_veh_h"], tr["diff_ci_high_veh_h"]) == pytest.approx(
        (-0.75 - T3 * 0.25, -0.75 + T3 * 0.25))
    assert tr["n_pairs"] == 4
    # ue - pre-dso = -1, 0, 0, 1: mean 0, SD sqrt(2/3), SE sqrt(2/3) / 2
    assert summary.loc["ue", "diff_vs_pre-dso_veh_h"] == pytest.approx(0.0)
    assert summary.loc["ue", "diff_se_veh_h"] == pytest.approx(math.sqrt(2 / 3) / 2)
    pre = summary.loc["pre-dso"]  # against itself: exactly zero
    assert (pre["diff_vs_pre-dso_veh_h"], pre["diff_ci_low_veh_h"],
            pre["diff_ci_high_veh_h"]) == (0.0, 0.0, 0.0)
    # another reference names the column; none leaves the columns out
    other = summarise_policies(_three_policies(), paired_with="ue")
    assert other.set_index("policy").loc["tr", "diff_vs_ue_veh_h"] == pytest.approx(-0.75)
    assert "n_pairs" not in summarise_policies(_three_policies(), paired_with=None).columns


def _two_training_seeds() -> pd.DataFrame:
    """_three_policies with tr as family "tr" trained with seeds 0 (1,1,2,3) and 1 (2,2,4,1)."""
    frame = _three_policies()
    frame.loc[frame["policy"] == "tr", "train_seed"] = 0
    second = frame[frame["policy"] == "tr"].copy()
    second["ttt"] = np.array([2.0, 2.0, 4.0, 1.0]) * H
    second["train_seed"] = 1
    frame = pd.concat([frame, second], ignore_index=True)
    frame["family"] = frame["policy"]
    frame["policy"] = [member_name(f, int(s)) if f == "tr" else f
                       for f, s in zip(frame["family"], frame["train_seed"], strict=True)]
    return frame


# Pooling over training seeds, by hand. Differences to pre-dso (2, 2, 3, 3) per demand seed:
# seed 0 of tr: -1, -1, -1, 0 (mean -0.75); seed 1: 0, 0, 1, -2 (mean -0.25).
# Per demand seed averaged over the two training seeds: -0.5, -0.5, 0, -1: mean -0.5 (= the
# mean of -0.75 and -0.25), deviations 0, 0, 0.5, -0.5 -> variance 0.5 / 3, SE
# sqrt(0.5 / 3) / 2 = 0.2041, 95 % interval -0.5 -/+ 3.1824 * 0.2041 = [-1.1496, 0.1496].
def test_pooling_over_training_seeds_by_hand() -> None:
    episodes = _two_training_seeds()
    assert sorted(episodes["policy"].unique()) == ["pre-dso", "tr #0", "tr #1", "ue"]
    diffs = paired_differences(episodes, "tr", "pre-dso", by_family=True)
    assert diffs.tolist() == [-0.5, -0.5, 0.0, -1.0]
    se = math.sqrt(0.5 / 3) / 2
    interval = paired_difference(episodes, "tr", "pre-dso", by_family=True)
    assert (interval.mean, interval.se) == pytest.approx((-0.5, se))
    assert (interval.low, interval.high) == pytest.approx((-0.5 - T3 * se, -0.5 + T3 * se))
    assert interval.low == pytest.approx(-1.1496, abs=1e-4)
    # mean of the per-training-seed mean differences
    per_seed = [paired_difference(episodes, member, "pre-dso").mean
                for member in ("tr #0", "tr #1")]
    assert per_seed == pytest.approx([-0.75, -0.25])
    assert interval.mean == pytest.approx(np.mean(per_seed))

    summary = summarise_policies(episodes, share=0.5, by_family=True).set_index("policy")
    assert summary.index.tolist() == ["tr", "ue", "pre-dso"]
    tr = summary.loc["tr"]
    assert (tr["units"], tr["episodes"], tr["n_pairs"]) == (2, 4, 4)
    assert tr["diff_vs_pre-dso_veh_h"] == pytest.approx(-0.5)
    assert tr["diff_ci_low_veh_h"] == pytest.approx(-0.5 - T3 * se)
    # TTT averaged over training seeds per demand seed: 1.5, 1.5, 3, 2 -> mean 2, squared
    # deviations 0.25 + 0.25 + 1 + 0 = 1.5 -> SD sqrt(0.5), SE sqrt(0.5) / 2
    assert tr["mean_ttt_veh_h"] == pytest.approx(2.0)
    assert tr["sd_ttt_veh_h"] == pytest.approx(math.sqrt(0.5))
    assert tr["se_veh_h"] == pytest.approx(math.sqrt(0.5) / 2)
    # CVaR50% per training seed: (2 + 3) / 2 = 2.5 and (4 + 2) / 2 = 3 -> 2.75; UE's is 3.5
    assert tr["cvar_veh_h"] == pytest.approx(2.75)
    assert tr["cttrar_veh_h"] == pytest.approx(0.75)
    assert tr["improvement_vs_reference"] == pytest.approx(1 - 2.0 / 2.5)
    assert summary.loc["ue", "units"] == 1
    # without by_family each training seed is its own row
    plain = summarise_policies(episodes, share=0.5).set_index("policy")
    assert plain.loc["tr #1", "diff_vs_pre-dso_veh_h"] == pytest.approx(-0.25)


def test_families_default_and_training_seed_tagging() -> None:
    frame = with_families(_three_policies())
    assert frame["family"].tolist() == frame["policy"].tolist()
    assert frame["train_seed"].isna().all()
    runs = _three_policies()
    runs["spec"] = runs["policy"].map({"tr": "runs/a/model.zip", "ue": "ue",
                                       "pre-dso": "pre-dso"})
    second = runs[runs["policy"] == "tr"].assign(spec="runs/b/model.zip")
    tagged = assign_training_seeds(pd.concat([runs, second]),
                                   {"runs/a/model.zip": 0, "runs/b/model.zip": 1})
    triples = zip(tagged["policy"], tagged["family"], tagged["train_seed"].fillna(-1),
                  strict=True)
    assert sorted(set(triples)) == [("pre-dso", "pre-dso", -1), ("tr #0", "tr", 0),
                                    ("tr #1", "tr", 1), ("ue", "ue", -1)]
    assert len(tagged) == 16  # rows are relabelled, none added or dropped


def _mismatch_draws() -> pd.DataFrame:
    """ue once (mismatch_seed NaN); pre-dso and dso in draws 0 and 1; TTT veh·h x 3600."""
    rows = []
    for seed, ue_h in zip([1, 2, 3, 4], [1, 2, 3, 4], strict=True):
        rows.append({"policy": "ue", "seed": seed, "ttt": ue_h * H, "mismatch_seed": math.nan})
    table = {0: {"pre-dso": [2, 2, 3, 3], "dso": [1, 2, 2, 3]},
             1: {"pre-dso": [3, 3, 4, 4], "dso": [2, 2, 3, 3]}}
    for draw, policies in table.items():
        for policy, values in policies.items():
            rows += [{"policy": policy, "seed": seed, "ttt": v * H, "mismatch_seed": draw}
                     for seed, v in zip([1, 2, 3, 4], values, strict=True)]
    return pd.DataFrame(rows).assign(beta=0.1)


# Pooling over mismatch draws, by hand: dso - pre-dso in draw 0: -1, 0, -1, 0 (mean -0.5),
# in draw 1: -1, -1, -1, -1 (mean -1). Per demand seed over the draws: -1, -0.5, -1, -0.5:
# mean -0.75, deviations -/+0.25 -> variance 0.25 / 3, SE sqrt(0.25 / 3) / 2 = 0.1443,
# 95 % interval -0.75 -/+ 3.1824 * 0.1443 = [-1.2093, -0.2907].
def test_pooling_over_mismatch_draws_by_hand() -> None:
    episodes = broadcast_shared_rows(_mismatch_draws(), "mismatch_seed")
    assert len(episodes) == 2 * 4 * 3  # ue copied into both draws
    per_draw = summarise_policies(episodes, share=0.25, group_by=["beta", "mismatch_seed"])
    dso = per_draw[per_draw["policy"] == "dso"]
    assert dso["mismatch_seed"].tolist() == [0, 1]
    assert dso["diff_vs_pre-dso_veh_h"].tolist() == pytest.approx([-0.5, -1.0])
    # draw 1: dso - pre-dso = -1 on every seed: SD 0, the interval collapses
    assert dso["diff_ci_low_veh_h"].iloc[1] == pytest.approx(-1.0)

    se = math.sqrt(0.25 / 3) / 2
    interval = paired_difference(episodes, "dso", "pre-dso", pool_over=["mismatch_seed"])
    assert (interval.mean, interval.se) == pytest.approx((-0.75, se))
    assert (interval.low, interval.high) == pytest.approx((-0.75 - T3 * se, -0.75 + T3 * se))
    assert interval.high == pytest.approx(-0.2907, abs=1e-4)

    pooled = summarise_policies(episodes, share=0.25, group_by=["beta"],
                                pool_over=["mismatch_seed"]).set_index("policy")
    assert list(pooled.columns)[0] == "beta" and "mismatch_seed" not in pooled.columns
    assert pooled.loc["dso", "diff_vs_pre-dso_veh_h"] == pytest.approx(-0.75)
    assert pooled.loc["dso", "diff_ci_high_veh_h"] == pytest.approx(-0.75 + T3 * se)
    assert pooled.loc["dso", "units"] == 2
    # mean of the per-draw means; CVaR25% (1 worst) = mean over draws of 3 and 3
    assert pooled.loc["dso", "mean_ttt_veh_h"] == pytest.approx((2.0 + 2.5) / 2)
    assert pooled.loc["dso", "cvar_veh_h"] == pytest.approx(3.0)
    assert pooled.loc["dso", "cttrar_veh_h"] == pytest.approx(4.0 - 3.0)
    # ue is the same in both draws: its pooled values are its own
    assert pooled.loc["ue", "mean_ttt_veh_h"] == pytest.approx(2.5)
    assert pooled.loc["ue", "se_veh_h"] == pytest.approx(math.sqrt(5 / 3) / 2)


def test_pooling_over_draws_and_training_seeds_is_the_mean_of_cell_means() -> None:
    rng = np.random.default_rng(5)
    rows = []
    for draw in (0, 1, 2):
        for policy, family, train_seed in (("pre-dso", "pre-dso", math.nan),
                                           ("sac #0", "sac", 0), ("sac #1", "sac", 1)):
            rows += [{"policy": policy, "family": family, "train_seed": train_seed,
                      "mismatch_seed": draw, "seed": seed, "ttt": rng.uniform(3000, 9000)}
                     for seed in range(10, 16)]
    episodes = pd.DataFrame(rows)
    interval = paired_difference(episodes, "sac", "pre-dso", by_family=True,
                                 pool_over=["mismatch_seed"])
    cell_means = [
        paired_difference(episodes[episodes["mismatch_seed"] == draw], member, "pre-dso").mean
        for draw in (0, 1, 2) for member in ("sac #0", "sac #1")]
    assert interval.mean == pytest.approx(np.mean(cell_means))
    assert interval.n == 6  # demand seeds, not 36 episodes
    summary = summarise_policies(episodes, by_family=True, pool_over=["mismatch_seed"])
    assert summary.set_index("policy").loc["sac", "units"] == 6
    assert summary.set_index("policy").loc["sac", "diff_vs_pre-dso_veh_h"] == pytest.approx(
        interval.mean)


def test_pooling_rejects_unequal_cells() -> None:
    episodes = broadcast_shared_rows(_mismatch_draws(), "mismatch_seed")
    shifted = episodes.copy()
    shifted.loc[shifted["mismatch_seed"] == 1, "seed"] += 10
    with pytest.raises(ValueError, match="same demand seeds in every cell"):
        summarise_policies(shifted, group_by=["beta"], pool_over=["mismatch_seed"])
    partial = episodes[~((episodes["policy"] == "dso") & (episodes["mismatch_seed"] == 1))]
    with pytest.raises(ValueError, match=r"mismatch_seed=1\.0: policy 'dso' has no episodes"):
        summarise_policies(partial, group_by=["beta"], pool_over=["mismatch_seed"])
    with pytest.raises(ValueError, match="both grouped by and pooled over"):
        summarise_policies(episodes, group_by=["mismatch_seed"], pool_over=["mismatch_seed"])
    with pytest.raises(ValueError, match="lack columns"):
        summarise_policies(_three_policies(), pool_over=["mismatch_seed"])


# Pilot differences 1, 3, 5: SD 2. Half-width t_{0.975,n-1} * 2 / sqrt(n): n = 17 gives
# 2.1199 * 2 / 4.1231 = 1.0283 > 1, n = 18 gives 2.1098 * 2 / 4.2426 = 0.9946 <= 1.
def test_episodes_for_half_width_by_hand() -> None:
    assert episodes_for_half_width([1.0, 3.0, 5.0], 1.0) == 18
    # n = 2: 12.706 * 2 / sqrt(2) = 17.97; n = 3: 4.303 * 2 / sqrt(3) = 4.97
    assert episodes_for_half_width([1.0, 3.0, 5.0], 18.0) == 2
    assert episodes_for_half_width([1.0, 3.0, 5.0], 17.9) == 3
    assert episodes_for_half_width([2.0, 2.0], 0.1) == 2  # no spread
    # the count it returns reaches the target on data with that SD, one fewer does not
    n = episodes_for_half_width([1.0, 3.0, 5.0], 0.25)
    assert 2 * t_quantile(0.975, n - 1) / math.sqrt(n) <= 0.25
    assert 2 * t_quantile(0.975, n - 2) / math.sqrt(n - 1) > 0.25
    with pytest.raises(ValueError, match="at least 2"):
        episodes_for_half_width([1.0], 1.0)
    with pytest.raises(ValueError, match="positive"):
        episodes_for_half_width([1.0, 2.0], 0.0)
