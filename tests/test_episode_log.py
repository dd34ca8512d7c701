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
