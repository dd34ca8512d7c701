"""The training-curve statistic: excess over same-seed UE, first vs last third, Welch, verdict.

Pure functions of data frames: synthetic episodes tables, values computed by hand.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from transrl_sumo.evaluation.curves import (
    TREND_COLUMNS,
    curve_table,
    curve_trend,
    excess,
    pooled_excess,
    run_trend_columns,
    verdict,
    welch_interval,
)

H = 3600.0
#: Student-t quantiles t_{0.975, df} (closed form for df = 2: 0.95 sqrt(2 / 0.0975))
T_2 = 4.302652729749464
T_4 = 2.7764451051977987


def run_table(excess_h: list[float], ue_h: float = 50.0, shuffle: bool = False) -> pd.DataFrame:
    """A training episodes.csv: episode k has UE's TTT ``ue_h + k`` and TTT that plus
    ``excess_h[k]`` veh·h (in veh·s, as the runs write them)."""
    k = np.arange(len(excess_h))
    frame = pd.DataFrame({"episode": k, "seed": k, "return": 0.0,
                          "ttt": (ue_h + k + np.asarray(excess_h)) * H, "ue_ttt": (ue_h + k) * H})
    return frame.iloc[::-1].reset_index(drop=True) if shuffle else frame


def test_welch_interval_equal_variances_by_hand() -> None:
    # means 11 and 2, variances 1 and 1 (n 3 each): se = sqrt(1/3 + 1/3), df = 4
    interval = welch_interval([10, 11, 12], [1, 2, 3])
    se = math.sqrt(2 / 3)
    assert interval.diff == pytest.approx(-9.0)
    assert interval.se == pytest.approx(se)
    assert interval.df == pytest.approx(4.0)
    assert interval.low == pytest.approx(-9.0 - T_4 * se)  # -11.267
    assert interval.high == pytest.approx(-9.0 + T_4 * se)  # -6.733
    assert (interval.n_a, interval.n_b) == (3, 3)


def test_welch_interval_unequal_variances_by_hand() -> None:
    # variances 4 and 0: df = (4/3)^2 / ((4/3)^2 / 2) = 2, not the pooled test's 4
    interval = welch_interval([4, 6, 8], [2, 2, 2])
    se = math.sqrt(4 / 3)
    assert interval.diff == pytest.approx(-4.0)
    assert interval.df == pytest.approx(2.0)
    assert interval.low == pytest.approx(-4.0 - T_2 * se)  # -8.968
    assert interval.high == pytest.approx(-4.0 + T_2 * se)  # +0.968
    # variances 4 and 1: df = (5/3)^2 / ((16/9 + 1/9) / 2) = 50/17
    other = welch_interval([4, 6, 8], [1, 2, 3])
    assert other.se == pytest.approx(math.sqrt(5 / 3))
    assert other.df == pytest.approx(50 / 17)
    half = other.high - other.diff
    assert 3.182 * other.se < half < T_2 * other.se  # t between df 3 and df 2
    assert other.diff - other.low == pytest.approx(half)


def test_welch_interval_degenerate_cases() -> None:
    one = welch_interval([1.0], [2.0, 3.0])
    assert one.diff == pytest.approx(1.5) and math.isnan(one.low) and math.isnan(one.high)
    flat = welch_interval([2.0, 2.0], [1.0, 1.0])
    assert (flat.diff, flat.low, flat.high, flat.se) == (-1.0, -1.0, -1.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        welch_interval([1.0, math.nan], [1.0, 2.0])
    with pytest.raises(ValueError, match="confidence"):
        welch_interval([1.0, 2.0], [1.0, 2.0], confidence=1.0)


def test_verdict_falls_only_below_zero() -> None:
    assert verdict(-3.0, -0.1) == "falls"
    assert verdict(-3.0, 0.0) == "inconclusive"
    assert verdict(-3.0, 1.0) == "inconclusive"
    assert verdict(0.5, 2.0) == "rises"
    assert verdict(math.nan, 1.0) == "no interval"


def test_run_trend_by_hand() -> None:
    # 9 episodes: thirds of 3; the middle one does not count; rows in any order
    table = run_table([10, 11, 12, 99, -99, 7, 1, 2, 3], shuffle=True)
    assert list(excess(table)) == pytest.approx([10, 11, 12, 99, -99, 7, 1, 2, 3])
    columns = run_trend_columns(table)
    assert list(columns) == list(TREND_COLUMNS)
    se = math.sqrt(2 / 3)
    assert columns["excess_first_third_veh_h"] == pytest.approx(11.0)
    assert columns["excess_last_third_veh_h"] == pytest.approx(2.0)
    assert columns["excess_change_veh_h"] == pytest.approx(-9.0)
    assert columns["excess_change_ci_low_veh_h"] == pytest.approx(-9.0 - T_4 * se)
    assert columns["excess_change_ci_high_veh_h"] == pytest.approx(-9.0 + T_4 * se)
    assert columns["curve"] == "falls"
    # the means fall by 4 veh·h but the interval [-8.97, +0.97] holds 0: not "falls"
    wide = run_trend_columns(run_table([4, 6, 8, 0, 0, 0, 2, 2, 2]))
    assert wide["excess_change_veh_h"] == pytest.approx(-4.0)
    assert wide["excess_change_ci_high_veh_h"] == pytest.approx(-4.0 + T_2 * math.sqrt(4 / 3))
    assert wide["curve"] == "inconclusive"


def test_thirds_round_down_and_short_runs_have_no_verdict() -> None:
    trend = curve_trend([1.0, 3.0, 100.0, 100.0, 100.0, 6.0, 8.0])  # 7 episodes: 2 per third
    assert trend.per_third == 2 and trend.episodes == 7
    assert (trend.first_mean, trend.last_mean) == (2.0, 7.0)
    assert trend.change.diff == pytest.approx(5.0)
    assert trend.verdict in ("rises", "inconclusive")
    short = run_trend_columns(run_table([1.0, 2.0, 3.0, 4.0, 5.0]))  # 1 per third
    assert short["curve"] == "no interval" and math.isnan(short["excess_change_ci_low_veh_h"])
    assert short["excess_change_veh_h"] == pytest.approx(4.0)
    none = run_trend_columns(run_table([1.0, 2.0]))  # 0 per third (the smoke budget)
    assert none["curve"] == "no interval" and math.isnan(none["excess_first_third_veh_h"])
    untested = run_trend_columns(run_table([1.0] * 6).drop(columns="ue_ttt"))
    assert untested["curve"] == "no interval"


def test_pooled_over_training_seeds_by_hand() -> None:
    # seed A: first third (2, 4), last (0, 0); seed B: first (6, 8), last (2, 6)
    a = run_table([2, 4, 50, 50, 0, 0])
    b = run_table([6, 8, -50, -50, 2, 6], ue_h=70.0)
    pooled = pooled_excess([a, b])
    assert list(pooled) == pytest.approx([4, 6, 0, 0, 1, 3])
    trend = curve_trend(pooled)
    per_seed = [curve_trend(excess(t)) for t in (a, b)]
    assert trend.first_mean == pytest.approx(5.0)
    assert trend.first_mean == pytest.approx(np.mean([t.first_mean for t in per_seed]))
    assert trend.last_mean == pytest.approx(2.0)
    assert trend.change.diff == pytest.approx(np.mean([t.change.diff for t in per_seed]))
    # Welch over the pooled values (4, 6) vs (1, 3): variances 2 and 2, se = sqrt(2), df = 2
    assert trend.change.df == pytest.approx(2.0)
    assert trend.change.high == pytest.approx(-3.0 + T_2 * math.sqrt(2.0))
    with pytest.raises(ValueError, match="same episodes"):
        pooled_excess([a, run_table([1.0] * 5)])


def test_curve_table_rows_per_seed_pooled_and_over_draws() -> None:
    def tag(table: pd.DataFrame, beta: float, draw: object, run: str, seed: int) -> pd.DataFrame:
        return table.assign(beta=beta, mismatch_seed=draw, run=run, train_seed=seed)

    falling = [10, 11, 12, 5, 5, 5, 1, 2, 3]
    frames = [tag(run_table(falling), 0.1, 0, "transrl", 0),
              tag(run_table([x + 2 for x in falling]), 0.1, 0, "transrl", 1),
              tag(run_table([x - 2 for x in falling]), 0.1, 1, "transrl", 0),
              tag(run_table([4, 6, 8, 0, 0, 0, 2, 2, 2]), 0.1, "shared", "sac", 0)]
    table = curve_table(pd.concat(frames, ignore_index=True),
                        group_by=["beta", "mismatch_seed"], pool_over="mismatch_seed")
    keys = list(zip(table["mismatch_seed"], table["run"], table["train_seed"], strict=True))
    assert keys == [(0, "transrl", 0), (0, "transrl", 1), (0, "transrl", "pooled"),
                    (1, "transrl", 0), ("shared", "sac", 0), ("pooled", "transrl", "pooled")]
    rows = table.set_index(["mismatch_seed", "run", "train_seed"])
    assert rows.loc[(0, "transrl", 1), "excess_first_third_veh_h"] == pytest.approx(13.0)
    assert rows.loc[(0, "transrl", "pooled"), "excess_first_third_veh_h"] == pytest.approx(12.0)
    # over the draws: the three runs' mean, 11 + (0 + 2 - 2) / 3; a shift keeps the change
    over = rows.loc[("pooled", "transrl", "pooled")]
    assert over["excess_first_third_veh_h"] == pytest.approx(11.0)
    assert over["excess_change_veh_h"] == pytest.approx(-9.0)
    assert over["curve"] == "falls" and over["episodes"] == 9
    assert rows.loc[("shared", "sac", 0), "curve"] == "inconclusive"
    with pytest.raises(ValueError, match="lack columns"):
        curve_table(frames[0].drop(columns="ue_ttt"), group_by=["beta"])


def test_study_training_curves_tag_runs(tmp_path: Path) -> None:
    """reproduce's training table columns and curve table from a run's episodes."""
    from transrl_sumo.reproduce import (
        StudyRun,
        curve_markdown,
        tag_training_episodes,
        training_curves,
        training_row,
    )
    from transrl_sumo.rl.training import TrainConfig

    runs = [StudyRun("sac", TrainConfig(algo="sac", seed=seed), tmp_path / f"seed-{seed}", None)
            for seed in (0, 500)]
    tables = [run_table([10, 11, 12, 5, 5, 5, 1, 2, 3]), run_table([12, 13, 14, 0, 0, 0, 3, 4, 5])]
    row = training_row(runs[1], 0.1, tables[1], math.nan, 12)
    assert row["excess_change_veh_h"] == pytest.approx(-9.0) and row["curve"] == "falls"
    assert row["excess_first_third_veh_h"] == pytest.approx(13.0)
    curves = training_curves(pd.concat([tag_training_episodes(r, 0.1, t)
                                        for r, t in zip(runs, tables, strict=True)]))
    assert list(curves["train_seed"]) == [0, 500, "pooled"]
    assert curves["excess_first_third_veh_h"].tolist() == pytest.approx([11.0, 13.0, 12.0])
    text = curve_markdown(curves)
    assert "| 0.1 | sac | pooled | 9 | +12.00 | +3.00 | -9.00 [" in text
