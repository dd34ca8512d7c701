"""Training runs: outputs, resume from a checkpoint, recovery from a killed SUMO worker."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pandas as pd
import pytest

from tests.conftest import TINY
from transrl_sumo.cli import main
from transrl_sumo.rl.teacher import TeacherConfig, load_teacher
from transrl_sumo.rl.training import TrainConfig, train

QUICK_TEACHER = TeacherConfig(rollouts=1, perturbed_rollouts=1, epochs=100)


def _config(**kwargs) -> TrainConfig:
    values = {"algo": "transrl", "episodes": 4, "n_envs": 2, "sumo_iterations": 2,
              "checkpoint_episodes": 2, "teacher": QUICK_TEACHER}
    return TrainConfig(**{**values, **kwargs})


def test_train_writes_model_teacher_episodes_and_ue_check(tmp_path: Path) -> None:
    episodes = train(str(TINY), _config(), tmp_path)
    assert list(episodes["episode"]) == [0, 1, 2, 3]
    assert {"seed", "return", "ttt", "ue_ttt", "worse_than_ue"} <= set(episodes.columns)
    assert (episodes["worse_than_ue"] == (episodes["ttt"] > episodes["ue_ttt"])).all()
    for name in ("model.zip", "teacher.pt", "teacher.json", "config.json",
                 "reward_baseline.json", "episodes.csv", "checkpoints/state.json"):
        assert (tmp_path / name).exists(), name
    meta = json.loads((tmp_path / "teacher.json").read_text())
    assert meta["source_policy"] == "pre-dso" and meta["imitation_mse"] < 0.05
    assert float(load_teacher(tmp_path / "teacher.pt").sigma) == pytest.approx(0.1)
    baselines = json.loads((tmp_path / "reward_baseline.json").read_text())
    assert len(baselines) == 2 and sum(b["episodes"] for b in baselines) >= 4


def test_resume_continues_from_the_last_checkpoint(tmp_path: Path) -> None:
    train(str(TINY), _config(episodes=4, algo="sac", ue_check=False), tmp_path)
    state = json.loads((tmp_path / "checkpoints" / "state.json").read_text())
    assert state == {"episodes": 4, "timesteps": 16}
    episodes = train(str(TINY), _config(episodes=8, algo="sac", ue_check=False), tmp_path,
                     resume=True)
    assert list(episodes["episode"]) == list(range(8))
    assert json.loads((tmp_path / "checkpoints" / "state.json").read_text())["episodes"] == 8


def _worker_pids() -> list[int]:
    """Pids of processes forked by our forkserver (the SUMO workers)."""
    def parent(pid: str) -> int:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])

    pids = [p for p in os.listdir("/proc") if p.isdigit()]
    servers = {int(p) for p in pids if parent(p) == os.getpid()}
    return [int(p) for p in pids if parent(p) in servers]


def test_a_killed_sumo_worker_does_not_lose_the_run(tmp_path: Path) -> None:
    killed = []

    def kill_once(done: int) -> None:
        if done == 2 and not killed:
            victim = _worker_pids()[0]
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

    episodes = train(str(TINY), _config(episodes=6, algo="sac", ue_check=False), tmp_path,
                     progress=kill_once)
    assert killed
    assert len(episodes) >= 6 and (tmp_path / "model.zip").exists()


def test_train_cli_prints_summary(tmp_path: Path, capsys) -> None:
    code = main(["train", str(TINY), "--algo", "ppo", "--episodes", "2", "--n-envs", "1",
                 "--ue-iterations", "2", "--out", str(tmp_path)])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["label"] == "ppo" and summary["episodes"] >= 2
    assert 0 <= summary["share_worse_than_ue"] <= 1
    assert len(pd.read_csv(tmp_path / "episodes.csv")) == summary["episodes"]
