"""Evaluation on common random demand and the `reproduce` smoke budget (files and numbers)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from tests.conftest import TINY
from transrl_sumo.cli import main
from transrl_sumo.reproduce import reproduce


def test_evaluate_cli_tables_match_episodes(tmp_path: Path, capsys) -> None:
    code = main(["evaluate", str(TINY), "--policies", "ue,pre-dso,shortest", "--episodes", "3",
                 "--seed", "7", "--beta", "0.2", "--workers", "2", "--out", str(tmp_path)])
    assert code == 0
    assert "| pre-dso |" in capsys.readouterr().out
    episodes = pd.read_csv(tmp_path / "episodes.csv")
    assert sorted(episodes["policy"].unique()) == ["pre-dso", "shortest", "ue"]
    for _, group in episodes.groupby("policy"):  # common random numbers
        assert sorted(group["seed"]) == [7, 8, 9]
    summary = pd.read_csv(tmp_path / "summary.csv").set_index("policy")
    for policy, group in episodes.groupby("policy"):
        assert summary.loc[policy, "mean_ttt_veh_h"] == pytest.approx(group["ttt"].mean() / 3600)
        worst = group["ttt"].max() / 3600  # CVaR10% of 3 episodes = the worst one
        assert summary.loc[policy, "cvar_veh_h"] == pytest.approx(worst)
    ue_worst = summary.loc["ue", "cvar_veh_h"]
    assert summary.loc["shortest", "cttrar_veh_h"] == pytest.approx(
        ue_worst - summary.loc["shortest", "cvar_veh_h"])
    for name in ("summary.md", "ttt.png", "policy_evolution.png"):
        assert (tmp_path / name).stat().st_size > 0


def test_evaluate_rejects_unknown_policy(tmp_path: Path, capsys) -> None:
    code = main(["evaluate", str(TINY), "--policies", "ue,nonsense", "--episodes", "1",
                 "--out", str(tmp_path)])
    assert code == 2 and "unknown policy 'nonsense'" in capsys.readouterr().err
    assert not (tmp_path / "episodes.csv").exists()


def test_reproduce_smoke_budget(tmp_path: Path) -> None:
    report = reproduce("two-route", "smoke", tmp_path)
    text = report.read_text()
    for policy in ("ue", "pre-dso", "dso", "transrl(sigma=0.1)", "sac", "ppo"):
        assert f"| {policy} |" in text
    for name in ("summary.csv", "summary.md", "episodes.csv", "training.csv", "ttt.png",
                 "training.png", "policy_evolution.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    episodes = pd.read_csv(tmp_path / "episodes.csv")
    assert episodes.groupby("policy")["seed"].apply(sorted).map(tuple).nunique() == 1
    summary = pd.read_csv(tmp_path / "summary.csv").set_index("policy")
    # 2 evaluation episodes: CVaR10% = mean of the ceil(0.1 * 2) = 1 worst = the maximum
    worst = episodes.groupby("policy")["ttt"].max() / 3600
    for policy in summary.index:
        assert summary.loc[policy, "cvar_veh_h"] == pytest.approx(worst[policy])
        assert summary.loc[policy, "cttrar_veh_h"] == pytest.approx(worst["ue"] - worst[policy])
    training = pd.read_csv(tmp_path / "training.csv").set_index("run")
    assert set(training.index) == {"transrl(sigma=0.1)", "sac", "ppo"}
    for run in training.index:  # share of training episodes with TTT above UE's on that seed
        rows = pd.read_csv(tmp_path / "beta-0.1" / run / "episodes.csv")
        share = (rows["ttt"] > rows["ue_ttt"]).mean()
        assert training.loc[run, "share_worse_than_ue"] == pytest.approx(share)
