"""The engines of SUMO episodes: local subprocesses and Ray actors, on the real SUMO.

Both backends must give the same episodes for the same seeds, and a worker killed in the middle
of an episode (SIGKILL of its real process) must cost nothing but the replay of that episode:
the learner sees exactly the observations, rewards and infos of an uninterrupted run.
"""

from __future__ import annotations

import json
import logging
import os
import signal
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tests.conftest import TINY
from transrl_sumo.backends.config import Backend
from transrl_sumo.cli import main
from transrl_sumo.errors import UsageError
from transrl_sumo.rl.training import TrainConfig, train
from transrl_sumo.rl.vec_env import make_vec_env
from transrl_sumo.settings import SettingError
from transrl_sumo.sumo.env import EnvConfig

ray = pytest.importorskip("ray")

RAY = Backend(kind="ray")
LOCAL = Backend()


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    """One local Ray instance of 2 CPUs for the whole file (started in ~3 s)."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             configure_logging=False)
    yield
    ray.shutdown()


def _rollout(backend: Backend, steps: int, kill_at: int | None = None) -> list[tuple]:
    """``steps`` lockstep steps of 2 workers with seeded random actions; worker 0's process
    SIGKILLed just before step ``kill_at``. Everything the learner sees, per step (infos
    without the wall-clock time)."""
    vec = make_vec_env(str(TINY), 2, EnvConfig(), seed=5, backend=backend)
    try:
        rng = np.random.default_rng(0)
        seen = [(vec.reset().copy(),)]
        for step in range(steps):
            if step == kill_at:
                os.kill(vec.worker_pids()[0], signal.SIGKILL)
            actions = rng.random((2, *vec.action_space.shape)).astype(np.float32)
            observation, reward, done, infos = vec.step(actions)
            kept = [{k: v for k, v in info.items() if k != "wall_seconds"} for info in infos]
            seen.append((observation.copy(), reward.copy(), done.copy(), repr(kept)))
        return seen
    finally:
        vec.close()


def _assert_same(ours: list[tuple], theirs: list[tuple]) -> None:
    assert len(ours) == len(theirs)
    for mine, other in zip(ours, theirs, strict=True):
        for a, b in zip(mine, other, strict=True):
            if isinstance(a, np.ndarray):
                np.testing.assert_array_equal(a, b)
            else:
                assert a == b


@pytest.fixture(scope="module")
def uninterrupted() -> list[tuple]:
    """30 steps: the tiny scenario's episodes have 4 intervals, so 7 episodes per worker."""
    return _rollout(LOCAL, 30)


def test_ray_actors_see_the_same_episodes_as_subprocesses(uninterrupted: list[tuple]) -> None:
    dones = [step[2] for step in uninterrupted[1:]]
    assert sum(bool(d[0]) for d in dones) == 7  # several episodes, auto-reset included
    _assert_same(_rollout(RAY, 30), uninterrupted)


@pytest.mark.parametrize("backend", [LOCAL, RAY], ids=["local", "ray"])
def test_a_worker_killed_mid_episode_is_replaced_and_its_episode_replayed(
        backend: Backend, uninterrupted: list[tuple], caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING, logger="transrl_sumo"):
        _assert_same(_rollout(backend, 30, kill_at=10), uninterrupted)  # episode 3, step 3
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warnings == ["SUMO worker 0 died: replaced, its episode replayed (2 actions; "
                        "restart 1 of at most 3)"]


def test_an_env_that_cannot_be_built_raises_its_own_error_on_ray(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="unknown network") as failure:
        make_vec_env(str(tmp_path / "missing"), 2, EnvConfig(), seed=0, backend=RAY)
    assert "\n" not in str(failure.value)


def _sac(**kwargs) -> TrainConfig:
    return TrainConfig(**{"algo": "sac", "episodes": 6, "n_envs": 2, "ue_check": False,
                          "checkpoint_episodes": 4, **kwargs})


def test_training_on_ray_gives_the_episodes_of_the_local_backend(tmp_path: Path) -> None:
    local = train(str(TINY), _sac(), tmp_path / "local")
    on_ray = train(str(TINY), _sac(), tmp_path / "ray", backend=RAY)
    assert list(on_ray["seed"]) == list(range(6))
    pd.testing.assert_frame_equal(on_ray.drop(columns="wall_seconds"),
                                  local.drop(columns="wall_seconds"), check_exact=True)
    written = pd.read_csv(tmp_path / "ray" / "episodes.csv")
    assert len(written) == 6


def test_train_cli_takes_the_backend(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    code = main(["train", str(TINY), "--algo", "sac", "--episodes", "2", "--no-ue-check",
                 "--backend", "ray", "--out", str(tmp_path / "run")])
    assert code == 0
    assert (tmp_path / "run" / "finished.json").exists()


@pytest.mark.parametrize("argv, message", [
    (["--ray-address", "auto"], "--ray-address needs the ray backend (--backend ray)"),
    (["--backend", "ray", "--ray-address", "nowhere"], "--ray-address must be 'auto'"),
    (["--backend", "spark"], "--backend: invalid choice: 'spark'"),
])
def test_backend_flags_are_checked_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture,
                                               argv: list[str], message: str) -> None:
    code = main(["train", str(TINY), "--algo", "sac", "--episodes", "2",
                 "--out", str(tmp_path / "run"), *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_an_unreachable_cluster_is_one_line_before_any_folder(tmp_path: Path) -> None:
    """In a process of its own (this one is already connected): refused in seconds, where
    ``ray.init`` would retry for minutes."""
    import subprocess
    import sys

    out = tmp_path / "evaluation"
    done = subprocess.run([sys.executable, "-m", "transrl_sumo.cli", "evaluate", str(TINY),
                           "--policies", "shortest", "--episodes", "1", "--backend", "ray",
                           "--ray-address", "127.0.0.1:9", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "transrl-sumo: error: cannot connect to Ray at 127.0.0.1:9 (Connection refused): "
        "start the cluster there with `ray start --head` first"]
    assert not out.exists()


def test_an_address_without_the_ray_backend_is_refused() -> None:
    with pytest.raises(SettingError, match="needs the ray backend"):
        Backend(address="auto")


def _sweep_budget(network: str):
    from transrl_sumo import reproduce as study
    from transrl_sumo.rl.teacher import TeacherConfig
    from transrl_sumo.rl.warm_start import WarmStartConfig

    return study.Budget(
        "sweep", {network: 2}, {network: 2}, (study.DEFAULT_SIGMA,), {network: (0.1,)}, 10, 2,
        TeacherConfig(rollouts=1, perturbed_rollouts=1, epochs=100),
        WarmStartConfig(teacher_rollouts=1, bc_iterations=20, critic_steps=10), n_envs=2,
        train_seeds=(0,), fallback_distance=None)


WALL_CLOCK = ("wall_seconds", "wall_s_per_episode", "seconds")


def _table(root: Path, name: str) -> pd.DataFrame:
    """A study's table without wall-clock times, its model paths relative to the study."""
    table = pd.read_csv(root / name)
    table = table.drop(columns=[c for c in table.columns if c in WALL_CLOCK])
    for column in [c for c in table.columns if pd.api.types.is_string_dtype(table[c])]:
        table[column] = table[column].str.replace(str(root), "STUDY", regex=False)
    return table


def test_a_study_swept_on_ray_gives_the_tables_of_the_local_backend(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Three training runs (TransRL, SAC, PPO) as Ray tasks with their env actors, the
    evaluation on Ray actors: every column of episodes.csv and summary.csv but wall-clock
    times equal to the local study's; a re-run trains nothing."""
    from transrl_sumo import reproduce as study

    network = str(TINY)
    monkeypatch.setitem(study.MISMATCH, network, None)
    monkeypatch.setitem(study.BUDGETS, "sweep", _sweep_budget(network))
    local: list[tuple[int, int]] = []
    study.reproduce(network, "sweep", tmp_path / "local", workers=2,
                    progress=lambda done, total: local.append((done, total)))
    seen: list[tuple[int, int]] = []
    study.reproduce(network, "sweep", tmp_path / "ray", workers=2, backend=RAY,
                    progress=lambda done, total: seen.append((done, total)))
    for name in ("episodes.csv", "summary.csv", "summary_seeds.csv", "training.csv"):
        pd.testing.assert_frame_equal(_table(tmp_path / "ray", name),
                                      _table(tmp_path / "local", name), check_exact=True)
    runs = sorted((tmp_path / "ray").glob("beta-0.1/*/seed-0/finished.json"))
    assert len(runs) == 3
    # training: transrl, sac 2 episodes, ppo a rollout of 4; evaluation: ue, pre-dso, dso and
    # the 3 models x 2 episodes
    assert seen and {total for _, total in seen} == {2 + 2 + 4 + 6 * 2}
    assert seen[-1][0] == seen[-1][1] and [d for d, _ in seen] == sorted(d for d, _ in seen)
    assert local[-1] == seen[-1] and [d for d, _ in local] == sorted(d for d, _ in local)
    stamps = [path.stat().st_mtime_ns for path in runs]
    study.reproduce(network, "sweep", tmp_path / "ray", workers=2, backend=RAY)
    assert [path.stat().st_mtime_ns for path in runs] == stamps  # nothing trained again


def _ray_processes(title: str) -> list[int]:
    """Pids of this machine's Ray worker processes named ``ray::TITLE...``."""
    found = []
    for pid in (p for p in os.listdir("/proc") if p.isdigit()):
        try:
            command = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0]
        except OSError:
            continue
        if command.startswith(f"ray::{title}".encode()):
            found.append(int(pid))
    return found


def test_an_evaluation_on_ray_actors_survives_a_killed_actor(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """The same table as the local pool's; an actor SIGKILLed mid-evaluation is replaced and
    only its episode runs again (one warning line)."""
    from transrl_sumo.evaluation.evaluate import EvaluationConfig, evaluate

    config = EvaluationConfig(policies=("shortest", "constant:0.3,0.7"), episodes=3, seed=3,
                              workers=2)
    local = evaluate(str(TINY), config, tmp_path / "local")
    killed: list[int] = []

    def kill_once(done: int) -> None:
        if done == 1 and not killed:
            victim = _ray_processes("Actor")[0]
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

    with caplog.at_level(logging.WARNING, logger="transrl_sumo"):
        on_ray = evaluate(str(TINY), config, tmp_path / "ray", progress=kill_once, backend=RAY)
    assert killed
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warnings == ["a Ray worker died: replaced, its episode runs again (restart 1 of 3)"]
    pd.testing.assert_frame_equal(on_ray.drop(columns="wall_seconds"),
                                  local.drop(columns="wall_seconds"), check_exact=True)
    assert len((tmp_path / "ray" / "episode_log.jsonl").read_text().splitlines()) == 6
    for name in ("summary.csv", "episodes.csv"):
        pd.testing.assert_frame_equal(_table(tmp_path / "ray", name),
                                      _table(tmp_path / "local", name), check_exact=True)


def test_a_sweep_task_killed_mid_run_runs_again_from_its_checkpoint(tmp_path: Path) -> None:
    """A training task whose process dies mid-run (SIGKILL of itself after 6 episodes, as if
    its node died; its first attempt only): Ray runs the task again, it resumes from the
    checkpoint after 6 episodes, and the run equals an uninterrupted one."""
    from transrl_sumo.backends.ray_pool import run_tasks
    from transrl_sumo.reproduce import RUN_TASK_CPUS, run_cpus

    config = _sac(episodes=12, checkpoint_episodes=2)
    reference = train(str(TINY), config, tmp_path / "reference")
    marker = tmp_path / "killed-once"

    def train_and_die_once(network: str, config: TrainConfig, directory: Path,
                           progress) -> int:
        def report(done: int) -> None:
            progress(done)
            if done == 6 and not marker.exists():
                marker.write_text(str(os.getpid()))
                os.kill(os.getpid(), signal.SIGKILL)

        return len(train(network, config, directory, resume=True, progress=report,
                         backend=RAY))

    [rows] = run_tasks(RAY, train_and_die_once, [(str(TINY), config, tmp_path / "ray")],
                       RUN_TASK_CPUS, [run_cpus(config)])
    assert marker.exists() and rows == 12
    checkpoints = json.loads((tmp_path / "ray" / "finished.json").read_text())
    assert checkpoints["episodes"] == 12
    episodes = pd.read_csv(tmp_path / "ray" / "episodes.csv")
    assert list(episodes["seed"]) == list(range(12))
    pd.testing.assert_frame_equal(episodes.drop(columns="wall_seconds"),
                                  reference.drop(columns="wall_seconds"), check_exact=True)


def test_the_ray_backend_without_ray_installed_is_one_line(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from transrl_sumo.backends.config import connect

    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(UsageError, match=r'needs Ray 2\.61\.0: pip install -e "\.\[ray\]"$'):
        connect(RAY)
