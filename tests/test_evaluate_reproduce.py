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


def test_evaluate_rerun_simulates_only_missing_episodes(tmp_path: Path) -> None:
    from transrl_sumo.evaluation.evaluate import EvaluationConfig, evaluate

    config = EvaluationConfig(policies=("shortest", "constant:0.3,0.7"), episodes=2, seed=3,
                              workers=1)
    evaluate(str(TINY), config, tmp_path)
    log = tmp_path / "episode_log.jsonl"
    lines = log.read_text().splitlines()
    assert len(lines) == 4  # one durable line per (policy, episode)
    first = pd.read_csv(tmp_path / "episodes.csv")
    evaluate(str(TINY), config, tmp_path)  # finished: nothing simulated, the very same table
    assert log.read_text().splitlines() == lines
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "episodes.csv"), first,
                                  check_exact=True)
    # interrupted while writing the third row: two complete lines and a torn one
    log.write_text("\n".join(lines[:2]) + "\n" + lines[2][:25])
    evaluate(str(TINY), config, tmp_path)
    again = log.read_text().splitlines()
    assert again[:2] == lines[:2] and len(again) == 4  # exactly the two missing ones re-run
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "episodes.csv").drop(
        columns="wall_seconds"), first.drop(columns="wall_seconds"), check_exact=True)
    # another beta is another evaluation: nothing reused
    evaluate(str(TINY), EvaluationConfig(policies=config.policies, episodes=2, seed=3,
                                         beta=0.2, workers=1), tmp_path)
    assert len(log.read_text().splitlines()) == 8


def test_reproduce_rerun_skips_finished_runs_and_episodes(tmp_path: Path, monkeypatch) -> None:
    from transrl_sumo import reproduce as study
    from transrl_sumo.rl.teacher import TeacherConfig

    network = str(TINY)
    monkeypatch.setitem(study.MISMATCH, network, None)
    monkeypatch.setitem(study.BUDGETS, "tiny", study.Budget(
        "tiny", {network: 2}, 2, (0.1,), {network: (0.1,)}, 10, 2,
        TeacherConfig(rollouts=1, perturbed_rollouts=1, epochs=100), n_envs=1))
    reproduce(network, "tiny", tmp_path, workers=1)
    beta_dir = tmp_path / "beta-0.1"
    runs = ["transrl(sigma=0.1)", "sac", "ppo"]
    models = {run: (beta_dir / run / "model.zip").stat().st_mtime_ns for run in runs}
    log = beta_dir / "evaluation" / "episode_log.jsonl"
    lines = log.read_text().splitlines()
    assert len(lines) == 6 * 2  # ue, pre-dso, dso and three models x 2 episodes
    summary = pd.read_csv(tmp_path / "summary.csv")
    # interrupted: ppo's run had not written its finished marker, the evaluation 3 rows
    (beta_dir / "ppo" / "finished.json").unlink()
    log.write_text("\n".join(lines[:3]) + "\n")
    reproduce(network, "tiny", tmp_path, workers=1)
    for run in runs[:2]:  # finished runs untouched
        assert (beta_dir / run / "model.zip").stat().st_mtime_ns == models[run]
    assert (beta_dir / "ppo" / "finished.json").exists()
    again = log.read_text().splitlines()
    assert again[:3] == lines[:3] and len(again) == 12  # only the 9 missing episodes re-run
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "summary.csv"), summary,
                                  check_exact=True)
