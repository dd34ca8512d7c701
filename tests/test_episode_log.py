"""The evaluation's episode log keeps the rows of a study moved to another directory."""

from __future__ import annotations

import shutil
from pathlib import Path

from tests.conftest import TINY
from transrl_sumo.evaluation.episode_log import episode_keys, relocated_rows
from transrl_sumo.evaluation.evaluate import EvaluationConfig


def _model(directory: Path, content: bytes) -> str:
    directory.mkdir(parents=True)
    (directory / "model.zip").write_bytes(content)
    (directory / "config.json").write_text('{"train": {"seed": 0}}')
    return str(directory / "model.zip")


def test_moved_models_keep_their_rows_and_changed_ones_do_not(tmp_path: Path) -> None:
    config = EvaluationConfig(policies=("ue",), episodes=2)
    old = [_model(tmp_path / "study" / name, name.encode()) for name in ("a", "b")]
    tasks = [(spec, i, 1000 + i) for i in range(2) for spec in ("ue", *old)]
    keys = episode_keys(TINY, config, tasks)
    logged = {key: {"spec": spec, "episode": i, "seed": seed, "ttt": 100.0 * n}
              for n, (key, (spec, i, seed)) in enumerate(zip(keys, tasks, strict=True))}
    shutil.move(tmp_path / "study", tmp_path / "copy")
    Path(tmp_path / "copy" / "b" / "model.zip").write_bytes(b"retrained")
    new = [spec.replace("/study/", "/copy/") for spec in old]
    moved = [(spec, i, 1000 + i) for i in range(2) for spec in ("ue", *new)]
    keys = episode_keys(TINY, config, moved)
    missing = [i for i, key in enumerate(keys) if key not in logged]
    assert missing == [1, 2, 4, 5]  # the models' rows; ue's key holds no path
    found = relocated_rows(TINY, config, moved, missing, logged)
    assert sorted(found) == [1, 4]  # model a; b's file changed: simulated again
    for i in found:
        assert found[i]["spec"] == new[0] and found[i]["seed"] == moved[i][2]
        assert found[i]["ttt"] == 100.0 * i  # its own row, not another episode's
    # another beta is another evaluation: nothing reused
    other = EvaluationConfig(policies=("ue",), episodes=2, beta=0.2)
    assert relocated_rows(TINY, other, moved, missing, logged) == {}


def test_a_recalibration_keeps_the_rows_of_policies_without_the_ctm(tmp_path: Path) -> None:
    """A calibration.toml added to the scenario: the rows of UE, SO in SUMO, fixed splits and
    trained models stay valid (they use no CTM), those of pre-DSO, DSO and the CTM's UE are
    simulated again; the UE reference's cache key stays too."""
    from transrl_sumo.policies.ue_reference import ue_cache_key
    from transrl_sumo.scenario import load_scenario

    copy = tmp_path / "tiny"
    shutil.copytree(TINY, copy)
    model = _model(tmp_path / "study" / "a", b"model")
    specs = ("ue", "so-sumo", "shortest", "constant:1,0", model, "pre-dso", "dso", "ue-ctm")
    config = EvaluationConfig(policies=("ue",), episodes=1)
    tasks = [(spec, 0, 1000) for spec in specs]
    before = episode_keys(copy, config, tasks)
    ue_before = ue_cache_key(load_scenario(copy), 0.1, 20)
    (copy / "calibration.toml").write_text('[links.b1]\nfree_flow_speed = 10.0\n')
    after = episode_keys(copy, config, tasks)
    kept = [spec for spec, a, b in zip(specs, before, after, strict=True) if a == b]
    assert kept == ["ue", "so-sumo", "shortest", "constant:1,0", model]
    assert ue_cache_key(load_scenario(copy), 0.1, 20) == ue_before
