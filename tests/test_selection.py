"""Model selection on validation seeds (evaluation/selection.py; an option beyond the paper)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest

from tests.conftest import TINY
from transrl_sumo.errors import UsageError
from transrl_sumo.evaluation.selection import (
    SELECTION_FILE,
    VALIDATION_DIR,
    decide,
    select_model,
    validation_seeds,
)

#: On tiny, everyone on the one-lane short path beats everyone on the slow detour by far
#: (4766 / 4879 / 4278 veh·s against 7660 / 7891 / 6812 on seeds 997-999).
BETTER, WORSE = "constant:1,0", "constant:0,1"


def test_select_model_keeps_the_lower_validation_ttt_and_reuses_its_record(
        tmp_path: Path) -> None:
    """The 'trained' policy is the worse one: the one before RL is kept; the record holds the
    validation TTTs of both on the seeds right below the evaluation seeds (the same seeds for
    both), and a second call reuses it without simulating anything."""
    selection = select_model(str(TINY), WORSE, BETTER, tmp_path, episodes=2, workers=1,
                             training_seeds=range(0, 60), evaluation_seeds=range(1000, 1300))
    assert selection.seeds == (998, 999)
    assert selection.kept == BETTER and not selection.kept_trained
    rows = pd.read_csv(tmp_path / VALIDATION_DIR / "episodes.csv")
    ttt = rows.pivot(index="seed", columns="spec", values="ttt")
    assert list(ttt.index) == [998, 999]  # common random numbers: both on both seeds
    assert selection.trained_ttt == tuple(ttt[WORSE])
    assert selection.before_rl_ttt == tuple(ttt[BETTER])
    assert ttt[WORSE].mean() > ttt[BETTER].mean() + 1800  # the constructed case
    diff = (ttt[WORSE] - ttt[BETTER]) / 3600
    assert selection.difference_veh_h == pytest.approx(diff.mean())
    half = 12.706204736174696 * diff.std(ddof=1) / 2 ** 0.5  # t(0.975, 1)
    assert selection.ci_low_veh_h == pytest.approx(diff.mean() - half)
    record = json.loads((tmp_path / SELECTION_FILE).read_text())
    assert record["kept"] == BETTER and record["kept_trained"] is False
    assert record["seeds"] == [998, 999]
    stamp = (tmp_path / SELECTION_FILE).stat().st_mtime_ns
    log = (tmp_path / VALIDATION_DIR / "episode_log.jsonl").read_text()
    again = select_model(str(TINY), WORSE, BETTER, tmp_path, episodes=2, workers=1)
    assert again == selection
    assert (tmp_path / SELECTION_FILE).stat().st_mtime_ns == stamp  # reused, not rewritten
    assert (tmp_path / VALIDATION_DIR / "episode_log.jsonl").read_text() == log


def test_rule_keeps_the_trained_model_only_when_strictly_lower() -> None:
    lower = decide("t", "b", (1, 2), (100.0, 200.0), (150.0, 160.0))  # means 150 < 155
    assert lower.kept == "t" and lower.kept_trained
    assert lower.difference_veh_h == pytest.approx(-5 / 3600)
    higher = decide("t", "b", (1, 2), (150.0, 160.0), (100.0, 200.0))
    assert higher.kept == "b"
    tie = decide("t", "b", (1,), (100.0,), (100.0,))
    assert tie.kept == "b" and math.isnan(tie.ci_low_veh_h)  # one seed: no interval


def test_validation_seeds_are_disjoint_from_evaluation_and_training_seeds(tmp_path: Path,
                                                                           monkeypatch) -> None:
    from transrl_sumo import reproduce as study
    from transrl_sumo.evaluation.evaluate import EvaluationConfig

    assert validation_seeds(20) == range(980, 1000)
    for name, budget in study.BUDGETS.items():
        for network, count in budget.validation_episodes.items():
            seeds = set(validation_seeds(count))
            for beta in budget.betas[network]:
                first = EvaluationConfig.seed
                evaluation = range(first, first + budget.evaluation_episodes(network, beta))
                runs = study.plan_runs(budget, network, beta, Path("."))
                training = {s for run in runs for s in study.training_seeds(run)}
                assert training and not seeds & training, name
                assert not seeds & set(evaluation), name
            study.check_selection_seeds(budget, network)  # does not raise
    # refused in one line before anything is simulated or created
    with pytest.raises(UsageError, match="overlap 10 training demand seed") as error:
        select_model(str(TINY), WORSE, BETTER, tmp_path / "a", episodes=20,
                     training_seeds=range(990, 1000))
    assert "\n" not in str(error.value)
    with pytest.raises(UsageError, match="overlap 1 evaluation demand seed"):
        select_model(str(TINY), WORSE, BETTER, tmp_path / "b", episodes=2,
                     evaluation_seeds=range(999, 1100))
    with pytest.raises(UsageError, match="two different policies"):
        select_model(str(TINY), WORSE, WORSE, tmp_path / "c", episodes=2)
    assert not any(tmp_path.iterdir())
    # a budget whose training demand reaches the validation block: refused before any work
    network = str(TINY)
    monkeypatch.setitem(study.MISMATCH, network, None)
    monkeypatch.setitem(study.BUDGETS, "overlap", study.Budget(
        "overlap", {network: 4}, {network: 2}, (study.DEFAULT_SIGMA,), {network: (0.1,)}, 10,
        2, train_seeds=(996,), validation_episodes={network: 2}))
    with pytest.raises(UsageError, match="budget 'overlap'.*overlap 2 training"):
        study.reproduce(network, "overlap", tmp_path / "study", workers=1)
    assert not (tmp_path / "study").exists()


def test_train_flag_refuses_overlapping_or_cold_runs_before_training(tmp_path: Path,
                                                                     capsys) -> None:
    from transrl_sumo.cli import main

    out = tmp_path / "run"
    # training seeds 996-999 (4 episodes) meet the validation seeds 997-999
    code = main(["train", str(TINY), "--algo", "transrl", "--episodes", "4", "--seed", "996",
                 "--select-on-validation", "3", "--out", str(out)])
    error = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in error
    assert "--select-on-validation: validation seeds 997-999 overlap 3 training" in error
    code = main(["train", str(TINY), "--algo", "sac", "--episodes", "2",
                 "--select-on-validation", "2", "--out", str(out)])
    assert code == 2 and "only a warm-started run" in capsys.readouterr().err
    code = main(["train", str(TINY), "--algo", "transrl", "--episodes", "2",
                 "--select-on-validation", "0", "--out", str(out)])
    assert code == 2 and "validation episodes must be in [1, 1000]" in capsys.readouterr().err
    assert not out.exists()
