"""The `reproduce` smoke budget of two-route end to end: files, tables and numbers.

Its own file so that pytest-xdist (``--dist loadfile``) runs it beside the other long study
test (tests/test_evaluate_reproduce.py) rather than after it; tests/conftest.py schedules both
first.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from transrl_sumo.reproduce import reproduce

#: t_{0.975, 1}: the paired 95 % interval of 2 episodes is mean +- 12.706 SD / sqrt(2)
T_975_1 = 12.706204736174698


def test_reproduce_smoke_budget(tmp_path: Path) -> None:
    from transrl_sumo.reproduce import BEFORE_RL, DP_LABEL

    report = reproduce("two-route", "smoke", tmp_path)
    text = report.read_text()
    learners = ["transrl(sigma=0.01)", "sac", "ppo"]  # the fallback run: in the tiny study
    references = ["ue", "pre-dso", "dso", DP_LABEL, "transrl(sigma=0.01)" + BEFORE_RL]
    for policy in references + learners:  # one training seed: no pooled units
        assert f"| {policy} |" in text, policy
    for policy in learners:
        assert f"| {policy} #0 |" in text, policy  # the table per training seed
    assert "paired Student-t interval" in text  # the method line
    for name in ("summary.csv", "summary.md", "summary_seeds.csv", "episodes.csv",
                 "training.csv", "training_curve.csv", "ttt.png", "paired_differences.png",
                 "training.png", "policy_evolution.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    episodes = pd.read_csv(tmp_path / "episodes.csv")
    assert episodes.groupby("policy")["seed"].apply(sorted).map(tuple).nunique() == 1
    assert sorted(episodes["seed"].unique()) == [1000, 1001]  # the evaluation seeds
    ttt = episodes.pivot(index="seed", columns="family", values="ttt") / 3600
    summary = pd.read_csv(tmp_path / "summary.csv").set_index("policy")
    for policy in summary.index:
        # 2 evaluation episodes: CVaR10% = mean of the ceil(0.1 * 2) = 1 worst = the maximum
        assert summary.loc[policy, "mean_ttt_veh_h"] == pytest.approx(ttt[policy].mean())
        assert summary.loc[policy, "cvar_veh_h"] == pytest.approx(ttt[policy].max())
        assert summary.loc[policy, "cttrar_veh_h"] == pytest.approx(
            ttt["ue"].max() - ttt[policy].max())
        diff = ttt[policy] - ttt["pre-dso"]  # paired by demand seed
        half = T_975_1 * diff.std(ddof=1) / 2 ** 0.5
        assert summary.loc[policy, "diff_vs_pre-dso_veh_h"] == pytest.approx(diff.mean())
        assert summary.loc[policy, "diff_ci_low_veh_h"] == pytest.approx(diff.mean() - half)
        assert summary.loc[policy, "diff_ci_high_veh_h"] == pytest.approx(diff.mean() + half)
    training = pd.read_csv(tmp_path / "training.csv").set_index("run")
    assert sorted(training.index) == sorted(learners)
    for run in learners:
        rows = pd.read_csv(tmp_path / "beta-0.1" / run / "seed-0" / "episodes.csv")
        # share of training episodes with TTT above UE's on that seed; of steps overridden
        assert training.loc[run, "share_worse_than_ue"] == pytest.approx(
            (rows["ttt"] > rows["ue_ttt"]).mean())
        assert training.loc[run, "share_overridden_steps"] == pytest.approx(
            rows["overridden_steps"].sum() / (len(rows) * 12))
        assert training.loc[run, "episodes"] == len(rows)
        assert training.loc[run, "curve"] == "no interval"  # 2 episodes: no third of 2 or more
    # SUMO episodes beside the training ones: the smoke teacher imitates in 1 + 1 episodes
    # and the warm start adds 2 noisy teacher rollouts (TransRL only)
    run = "transrl(sigma=0.01)"
    assert training.loc[run, "imitation_episodes"] == 2
    assert training.loc[run, "teacher_rollouts"] == 2
    assert training.loc[run, "sumo_episodes"] == training.loc[run, "episodes"] + 4
    for run in ("sac", "ppo"):
        assert training.loc[run, "imitation_episodes"] == 0
        assert training.loc[run, "sumo_episodes"] == training.loc[run, "episodes"]
