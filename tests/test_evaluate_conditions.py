"""evaluate warns, one line per model, when a model was trained in other conditions (incidents,
SUMO model, guidance) than the evaluation's (evaluation/evaluate.py); no simulation."""

from __future__ import annotations

import json
from pathlib import Path

from tests.conftest import TINY
from transrl_sumo.evaluation.evaluate import EvaluationConfig, training_condition_warnings


def _model(tmp_path: Path, name: str, train: dict) -> str:
    run = tmp_path / name
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"train": {"algo": "sac", **train}}))
    return str(run / "model.zip")


def test_a_model_trained_in_other_conditions_gets_one_warning_line(tmp_path: Path) -> None:
    plain = _model(tmp_path, "plain", {"incidents": [], "sumo_mode": None, "guidance": None})
    old = _model(tmp_path, "old", {})  # a record from before these settings existed
    crash = _model(tmp_path, "crash", {"incidents": ["crash"], "sumo_mode": None})
    meso = _model(tmp_path, "meso", {"incidents": [], "sumo_mode": "meso"})

    same = EvaluationConfig(policies=("ue", plain, old))
    assert training_condition_warnings(TINY, same) == []
    assert training_condition_warnings(TINY, EvaluationConfig(policies=(crash,),
                                                              incidents=("crash",))) == []
    assert training_condition_warnings(TINY, EvaluationConfig(policies=(meso,),
                                                              sumo_mode="meso")) == []

    lines = training_condition_warnings(
        TINY, EvaluationConfig(policies=("ue", plain, crash, meso), incidents=("crash",)))
    assert lines == [
        f"{plain}: trained in other conditions (incidents [] in training, ['crash'] here)",
        f"{meso}: trained in other conditions (incidents [] in training, ['crash'] here; "
        "mode 'meso' in training, 'micro' here)"]
    assert training_condition_warnings(TINY, EvaluationConfig(policies=(old,),
                                                              sumo_mode="meso")) == [
        f"{old}: trained in other conditions (mode 'micro' in training, 'meso' here)"]
