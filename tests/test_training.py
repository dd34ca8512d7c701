"""Training runs: outputs, exact resume from checkpoints, signals, crashes, a killed SUMO worker.

The exactness tests compare a run with an uninterrupted reference (SAC, 2 workers, 6 episodes
on the tiny scenario) on every column of episodes.csv except wall_seconds, and on the final
policy parameters.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch as th

from tests.conftest import TINY, tiny_toml, worker_pids
from transrl_sumo.cli import main
from transrl_sumo.errors import SimulationError, TransRLError
from transrl_sumo.policies.reward_reference import reward_reference
from transrl_sumo.policies.ue_reference import ue_ttt_per_seed
from transrl_sumo.rl import checkpoint as checkpoint_module
from transrl_sumo.rl.baselines import ALGORITHMS, AlgorithmChoice
from transrl_sumo.rl.checkpoint import CheckpointStore
from transrl_sumo.rl.teacher import TeacherConfig
from transrl_sumo.rl.training import (
    BOOKKEEPING,
    RUN_FILES,
    TrainConfig,
    TrainingInterrupted,
    checkpoint_due,
    is_finished,
    planned_episodes,
    record_differences,
    run_record,
    train,
)
from transrl_sumo.rl.transrl import TransRL
from transrl_sumo.rl.vec_env import SeedSchedule
from transrl_sumo.rl.warm_start import WarmStartConfig
from transrl_sumo.scenario import load_scenario
from transrl_sumo.sumo import RoutingEnv

QUICK_TEACHER = TeacherConfig(rollouts=1, perturbed_rollouts=1, epochs=100)
QUICK_WARM = WarmStartConfig(critic_steps=50)


def _config(**kwargs) -> TrainConfig:
    values = {"algo": "transrl", "episodes": 4, "n_envs": 2, "sumo_iterations": 2,
              "checkpoint_episodes": 2, "teacher": QUICK_TEACHER,
              "warm_start_settings": QUICK_WARM}
    return TrainConfig(**{**values, **kwargs})


def _sac(**kwargs) -> TrainConfig:
    """The reference configuration (checkpoint period aside: it must not change results)."""
    return _config(**{"algo": "sac", "episodes": 6, "ue_check": False, **kwargs})


def _ppo(**kwargs) -> TrainConfig:
    """PPO with one worker: rollouts of 2 episodes (episodes_per_update)."""
    return _config(**{"algo": "ppo", "episodes": 6, "n_envs": 1, "ue_check": False, **kwargs})


def _latest(run: Path) -> str:
    return (run / "checkpoints" / "latest").read_text().strip()


def _assert_same_run(run: Path, reference: Path, algo: str = "sac") -> None:
    """Identical episodes.csv but for wall-clock times, identical final policy parameters."""
    ours = pd.read_csv(run / "episodes.csv").drop(columns="wall_seconds")
    theirs = pd.read_csv(reference / "episodes.csv").drop(columns="wall_seconds")
    pd.testing.assert_frame_equal(ours, theirs, check_exact=True)
    mine = ALGORITHMS[algo].load(run / "model.zip", device="cpu").policy.state_dict()
    other = ALGORITHMS[algo].load(reference / "model.zip", device="cpu").policy.state_dict()
    assert mine.keys() == other.keys()
    assert all(th.equal(mine[k], other[k]) for k in mine)


@pytest.fixture(scope="module")
def sac_reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted SAC run: 2 workers, 6 episodes, only the final checkpoint."""
    run = tmp_path_factory.mktemp("sac_reference")
    train(str(TINY), _sac(checkpoint_episodes=6), run)
    return run


@pytest.fixture(scope="module")
def ppo_reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("ppo_reference")
    train(str(TINY), _ppo(checkpoint_episodes=6), run)
    return run


@pytest.fixture(scope="module")
def transrl_reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted, warm-started TransRL run: 2 workers, 4 episodes, UE check."""
    run = tmp_path_factory.mktemp("transrl_reference")
    train(str(TINY), _config(), run)
    return run


def test_train_writes_model_teacher_episodes_and_ue_check(transrl_reference: Path) -> None:
    tmp_path = transrl_reference
    episodes = pd.read_csv(tmp_path / "episodes.csv")
    assert list(episodes["episode"]) == [0, 1, 2, 3]
    assert list(episodes["seed"]) == [0, 1, 2, 3]  # row k has seed seed + k
    assert {"seed", "return", "ttt", "ue_ttt", "worse_than_ue"} <= set(episodes.columns)
    assert (episodes["worse_than_ue"] == (episodes["ttt"] > episodes["ue_ttt"])).all()
    for name in ("model.zip", "initial_model.zip", "teacher.json", "config.json",
                 "finished.json", "reward_baseline.json", "episodes.csv", "checkpoints/latest"):
        assert (tmp_path / name).exists(), name
    assert not (tmp_path / "teacher.pt").exists()  # the teacher lives in the model
    meta = json.loads((tmp_path / "teacher.json").read_text())
    assert meta["source_policy"] == "pre-dso" and meta["imitation_max_error"] <= 0.0021
    assert meta["mismatch_seed"] == 0 and meta["warm_start"]["behaviour_cloning"] == "copy"
    model = TransRL.load(tmp_path / "model.zip", device="cpu")
    initial = TransRL.load(tmp_path / "initial_model.zip", device="cpu")
    assert model.teacher.sigma == pytest.approx(0.01) and model.teacher.inputs == (0,)
    obs = th.rand((8, 5), generator=th.Generator().manual_seed(0))
    assert th.equal(model.teacher.mean(obs), initial.teacher.mean(obs))  # frozen in training
    counts = json.loads((tmp_path / "finished.json").read_text())["sumo_episodes"]
    assert {k: counts[k] for k in ("training", "imitation", "teacher_rollouts", "total")} == {
        "training": 4, "imitation": 2, "teacher_rollouts": 4, "total": 10}
    assert counts["warmup_actions"] == "teacher"
    reward = json.loads((tmp_path / "reward_baseline.json").read_text())
    assert reward == json.loads((tmp_path / "config.json").read_text())["reward"]
    assert reward["scale"] == 10.0 and len(reward["baseline"]) == 4 + 10  # + clearance ends
    state = json.loads((tmp_path / "checkpoints" / _latest(tmp_path) / "state.json").read_text())
    assert (state["episodes"], state["timesteps"]) == (4, 16)  # 4 steps per tiny episode


def test_select_run_keeps_the_model_with_the_lower_validation_ttt(
        tmp_path: Path, transrl_reference: Path) -> None:
    """``train --select-on-validation``'s step on a finished warm-started run (a copy): its
    model.zip and initial_model.zip on the validation seeds below the evaluation seeds."""
    from transrl_sumo.evaluation.selection import SELECTION_FILE, select_run

    for name in ("model.zip", "initial_model.zip", "config.json"):
        shutil.copy(transrl_reference / name, tmp_path / name)
    selection = select_run(str(TINY), _config(), tmp_path, 2, workers=1)
    assert selection.seeds == (998, 999)
    assert (selection.trained, selection.before_rl) == (
        str(tmp_path / "model.zip"), str(tmp_path / "initial_model.zip"))
    lower = sum(selection.trained_ttt) < sum(selection.before_rl_ttt)
    assert selection.kept == (selection.trained if lower else selection.before_rl)
    assert json.loads((tmp_path / SELECTION_FILE).read_text())["kept"] == selection.kept


def test_checkpoints_fall_on_round_boundaries() -> None:
    def written(boundaries: range, every: int) -> list[int]:
        saved, out = 0, []
        for episodes in boundaries:
            if checkpoint_due(saved, episodes, every):
                saved = episodes
                out.append(episodes)
        return out

    assert written(range(2, 9, 2), 3) == [4, 6]  # n_envs=2, every 3 (+ the final one at 8)
    assert written(range(1, 7), 2) == [2, 4, 6]
    assert written(range(4, 41, 4), 10) == [12, 20, 32, 40]  # PPO rollouts of 4 episodes
    assert planned_episodes(_sac(episodes=5), AlgorithmChoice("sac")) == 6
    assert planned_episodes(_ppo(episodes=5, n_envs=2), AlgorithmChoice("ppo")) == 8


def test_seed_schedule_ignores_seeds_given_to_reset() -> None:
    env = SeedSchedule(RoutingEnv(str(TINY)), seed=10, index=1, n_envs=2, first_round=3)
    try:
        _, first = env.reset(seed=999)  # SB3 passes the model's seed after load: ignored
        _, second = env.reset()
    finally:
        env.close()
    assert (first["episode_seed"], second["episode_seed"]) == (10 + 3 * 2 + 1, 10 + 4 * 2 + 1)


def test_extending_a_finished_run_equals_the_longer_run(tmp_path: Path,
                                                        sac_reference: Path) -> None:
    train(str(TINY), _sac(episodes=4), tmp_path)
    assert _latest(tmp_path) == "episodes-000004"
    episodes = train(str(TINY), _sac(episodes=6), tmp_path, resume=True)
    assert list(episodes["seed"]) == list(range(6))
    _assert_same_run(tmp_path, sac_reference)


def test_sigterm_writes_a_checkpoint_and_resume_is_exact(tmp_path: Path,
                                                         sac_reference: Path) -> None:
    def terminate(done: int) -> None:
        if done == 3:
            os.kill(os.getpid(), signal.SIGTERM)

    with pytest.raises(TrainingInterrupted, match="SIGTERM after 4 episodes"):
        train(str(TINY), _sac(checkpoint_episodes=5), tmp_path, progress=terminate)
    # not due by the period (5), written because of the signal at the next round boundary;
    # past SAC's warm-up (2 episodes), so the continuation depends on every restored RNG
    assert _latest(tmp_path) == "episodes-000004"
    assert (tmp_path / "config.json").exists() and not (tmp_path / "finished.json").exists()
    (tmp_path / "episodes.csv").unlink()  # documented fallback: rebuilt from the checkpoint
    train(str(TINY), _sac(checkpoint_episodes=5), tmp_path, resume=True)
    _assert_same_run(tmp_path, sac_reference)


def test_a_killed_sumo_worker_is_replaced_and_the_run_is_unchanged(
        tmp_path: Path, sac_reference: Path, caplog: pytest.LogCaptureFixture) -> None:
    """Killed between checkpoints (nothing to roll back to; mid-episode kills: the vector env
    tests of tests/test_backends.py)."""
    killed: list[int] = []

    def kill_once(done: int) -> None:
        if done == 3 and not killed:
            victim = worker_pids()[0]
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

    with caplog.at_level(logging.WARNING, logger="transrl_sumo"):
        episodes = train(str(TINY), _sac(), tmp_path, progress=kill_once)
    assert killed
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "\n" not in warnings[0]
    assert "replaced, its episode replayed" in warnings[0]
    assert list(episodes["seed"]) == list(range(6))
    _assert_same_run(tmp_path, sac_reference)


def test_a_worker_killed_more_often_than_max_restarts_stops_the_run_in_one_line(
        tmp_path: Path) -> None:
    def kill_always(done: int) -> None:
        if done in (4, 6):  # both workers alive then (the first kill replaced at 4's save)
            os.kill(worker_pids()[0], signal.SIGKILL)

    with pytest.raises(SimulationError, match="died 2 times") as failure:
        train(str(TINY), _sac(max_restarts=1, checkpoint_episodes=2), tmp_path,
              progress=kill_always)
    assert "\n" not in str(failure.value)
    assert _latest(tmp_path) == "episodes-000004"  # kept for --resume


@pytest.mark.parametrize("part", ["replay_buffer.pkl", "latest"])
def test_a_crash_inside_a_checkpoint_keeps_the_previous_one(
        tmp_path: Path, sac_reference: Path, monkeypatch: pytest.MonkeyPatch, part: str) -> None:
    write_part = checkpoint_module._write_part
    calls = []

    def crash_on_third(path: Path, data: bytes) -> None:
        calls.append(path.name)
        if path.name == part and calls.count(part) == 3:  # checkpoints at 2, 4, 6 (final)
            raise OSError("disk full (simulated)")
        write_part(path, data)

    monkeypatch.setattr(checkpoint_module, "_write_part", crash_on_third)
    with pytest.raises(OSError, match="simulated"):
        train(str(TINY), _sac(), tmp_path)
    monkeypatch.undo()
    assert _latest(tmp_path) == "episodes-000004"
    assert CheckpointStore(tmp_path / "checkpoints").latest().episodes == 4  # verified whole
    assert not (tmp_path / "finished.json").exists()
    assert (tmp_path / "config.json").exists()
    train(str(TINY), _sac(), tmp_path, resume=True)
    _assert_same_run(tmp_path, sac_reference)


def test_warm_started_transrl_resume_is_exact(tmp_path: Path, transrl_reference: Path) -> None:
    """The warm start (teacher rollouts in the replay buffer, cloned actor, pre-trained critic,
    teacher warm-up) happens once, before the first checkpoint, and a resume continues it."""
    def interrupt(done: int) -> None:
        if done == 3:  # like a second Ctrl-C: stop at once, keep the checkpoint after 2
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(str(TINY), _config(), tmp_path, progress=interrupt)
    assert _latest(tmp_path) == "episodes-000002"
    train(str(TINY), _config(), tmp_path, resume=True)
    _assert_same_run(tmp_path, transrl_reference, algo="transrl")


def test_ppo_resume_after_an_interrupt_is_exact(tmp_path: Path, ppo_reference: Path) -> None:
    def interrupt(done: int) -> None:
        if done == 3:  # mid-rollout, like a second Ctrl-C: stop at once, keep the last one
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(str(TINY), _ppo(), tmp_path, progress=interrupt)
    assert _latest(tmp_path) == "episodes-000002"  # rollout boundaries: 2, 4, 6
    train(str(TINY), _ppo(), tmp_path, resume=True)
    _assert_same_run(tmp_path, ppo_reference, algo="ppo")


def _snapshot(directory: Path) -> dict[str, tuple[bytes, int]]:
    return {str(p.relative_to(directory)): (p.read_bytes(), p.stat().st_mtime_ns)
            for p in sorted(directory.rglob("*")) if p.is_file()}


@pytest.fixture
def finished_run(tmp_path: Path, sac_reference: Path) -> Path:
    run = tmp_path / "run"
    shutil.copytree(sac_reference, run)
    return run


@pytest.mark.parametrize("change", [{"algo": "ppo"}, {"seed": 1}, {"n_envs": 1},
                                    {"beta": 0.2}, {"incidents": ("crash",)},
                                    {"sumo_mode": "meso"}, {"guidance": "en-route"}])
def test_resume_with_another_configuration_is_refused_before_writing(
        finished_run: Path, change: dict) -> None:
    before = _snapshot(finished_run)
    with pytest.raises(TransRLError) as error:
        train(str(TINY), _sac(**change), finished_run, resume=True)
    message = str(error.value)
    assert "\n" not in message and "--resume" in message and next(iter(change)) in message
    assert _snapshot(finished_run) == before


def test_resume_below_the_episodes_done_is_refused(finished_run: Path) -> None:
    before = _snapshot(finished_run)
    with pytest.raises(TransRLError, match=r"TrainConfig.episodes must be at least 6 to resume"):
        train(str(TINY), _sac(episodes=4), finished_run, resume=True)
    assert _snapshot(finished_run) == before


def test_resume_cli_with_another_algo_is_one_line(finished_run: Path, capsys) -> None:
    before = _snapshot(finished_run)
    code = main(["train", str(TINY), "--algo", "ppo", "--episodes", "6", "--n-envs", "2",
                 "--no-ue-check", "--resume", "--out", str(finished_run)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "train.algo: 'sac' there, 'ppo' here" in err
    assert _snapshot(finished_run) == before


def test_resuming_a_finished_run_returns_its_table_without_training(finished_run: Path) -> None:
    before = _snapshot(finished_run)
    episodes = train(str(TINY), _sac(checkpoint_episodes=3), finished_run, resume=True)
    assert len(episodes) == 6
    assert _snapshot(finished_run) == before


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


@pytest.mark.parametrize("damage", ["state.json truncated", "model.zip truncated",
                                    "episodes.csv deleted", "latest garbled",
                                    "config.json truncated"])
def test_a_damaged_checkpoint_is_a_one_line_error(finished_run: Path, damage: str) -> None:
    name, how = damage.split()
    checkpoint = finished_run / "checkpoints" / _latest(finished_run)
    path = {"latest": finished_run / "checkpoints" / "latest",
            "config.json": finished_run / "config.json"}.get(name, checkpoint / name)
    if how == "truncated":
        _truncate(path)
    elif how == "deleted":
        path.unlink()
    else:
        path.write_text("../../etc\n")
    before = _snapshot(finished_run)
    with pytest.raises(TransRLError) as error:  # 8 episodes: not finished, must load it
        train(str(TINY), _sac(episodes=8), finished_run, resume=True)
    message = str(error.value)
    assert "\n" not in message and str(path) in message
    assert _snapshot(finished_run) == before


@pytest.mark.parametrize("how", ["exception", "two signals"])
def test_a_failed_train_leaves_no_stray_files(tmp_path: Path, how: str) -> None:
    def fail(done: int) -> None:
        if how == "exception":
            raise RuntimeError("boom")
        os.kill(os.getpid(), signal.SIGINT)  # the first is deferred, the second stops at once
        os.kill(os.getpid(), signal.SIGINT)

    out = tmp_path if how == "two signals" else tmp_path / "run"  # existing / new
    # A known handler to start from: a process started in the background (nohup, `&`)
    # inherits SIGINT ignored, and train() must restore whatever was there.
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises((RuntimeError, KeyboardInterrupt)):
            train(str(TINY), _ppo(), out, progress=fail)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    finally:
        signal.signal(signal.SIGINT, inherited)
    assert not [name for name in RUN_FILES if (out / name).exists()]
    assert not (out / "checkpoints").exists() and not (out / "tensorboard").exists()
    # an --out this call created is removed again (it is empty); one that existed stays
    assert out.exists() == (how == "two signals")


def test_train_cli_prints_summary(tmp_path: Path, capsys) -> None:
    code = main(["train", str(TINY), "--algo", "ppo", "--episodes", "2", "--n-envs", "1",
                 "--ue-iterations", "2", "--out", str(tmp_path)])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["label"] == "ppo" and summary["episodes"] >= 2
    rows = pd.read_csv(tmp_path / "episodes.csv")
    assert len(rows) == summary["episodes"]
    # the share printed is the share of rows whose TTT exceeds UE's on the same seed
    assert summary["share_worse_than_ue"] == pytest.approx((rows["ttt"] > rows["ue_ttt"]).mean())
    assert summary["mean_ttt_last_10"] == pytest.approx(rows["ttt"].tail(10).mean())


def test_another_learners_hyperparameters_leave_a_run_record_unchanged() -> None:
    """A finished SAC run stays valid when PPO's defaults change, and PPO's when SAC's do;
    a change of the learner's own hyperparameters is a difference."""
    config = TrainConfig(algo="sac", episodes=2, ue_check=False)
    base = AlgorithmChoice(algo="sac")
    other_ppo = replace(base, ppo=replace(base.ppo, learning_rate=5e-4))
    own = replace(base, off_policy=replace(base.off_policy, tau=0.02))
    tiny = load_scenario(TINY)
    record = run_record(TINY, tiny, config, base)
    assert record_differences(record, run_record(TINY, tiny, config, other_ppo),
                              BOOKKEEPING) == []
    assert record_differences(record, run_record(TINY, tiny, config, own), BOOKKEEPING) == [
        "algorithm.off_policy.tau: 0.005 there, 0.02 here"]
    ppo = replace(config, algo="ppo")
    assert record_differences(run_record(TINY, tiny, ppo, replace(own, algo="ppo")),
                              run_record(TINY, tiny, ppo, replace(other_ppo, algo="ppo")),
                              BOOKKEEPING) == [
        "algorithm.ppo.learning_rate: 0.001 there, 0.0005 here"]


def test_a_run_record_names_its_scenario_by_content_not_by_path(tmp_path: Path) -> None:
    """A copy of the scenario in another directory (another checkout, another machine) is the
    same run; an edited copy is not; a record from before the fingerprint compares paths."""
    copy = tmp_path / "tiny"
    shutil.copytree(TINY, copy)
    config = TrainConfig(algo="sac", episodes=2, ue_check=False)
    choice = AlgorithmChoice(algo="sac")
    here = run_record(TINY, load_scenario(TINY), config, choice)
    there = run_record(copy, load_scenario(copy), config, choice)
    assert here["network"] != there["network"]
    assert here["scenario_fingerprint"] == there["scenario_fingerprint"]
    assert record_differences(here, there, BOOKKEEPING) == []
    scenario_file = copy / "scenario.toml"
    scenario_file.write_text(scenario_file.read_text() + "\n# edited\n")
    edited = run_record(copy, load_scenario(copy), config, choice)
    # SAC uses no CTM: it is compared by what SUMO simulates
    assert [line.split(":")[0] for line in record_differences(here, edited, BOOKKEEPING)] == [
        "truth_fingerprint"]
    old = {key: value for key, value in here.items() if key != "scenario_fingerprint"}
    assert record_differences(old, here, BOOKKEEPING) == []  # same path: still the same run
    assert [line.split(":")[0] for line in record_differences(old, there, BOOKKEEPING)] == [
        "network"]


def test_a_recalibration_keeps_sac_and_ppo_runs_but_not_transrls(tmp_path: Path) -> None:
    """A calibration.toml added beside scenario.toml changes the CTM only: a SAC or PPO run
    (no CTM) stays the same run, a TransRL run (its teacher is solved on the CTM) does not; a
    record from before the truth fingerprint compares the whole scenario, as it did."""
    copy = tmp_path / "tiny"
    shutil.copytree(TINY, copy)
    (copy / "calibration.toml").write_text('[links.b1]\nfree_flow_speed = 10.0\n')
    assert load_scenario(copy).link_params["b1"].free_flow_speed == 10.0
    for algo, differs in (("sac", []), ("ppo", []), ("transrl", ["scenario_fingerprint"])):
        config = TrainConfig(algo=algo, episodes=2, ue_check=False)
        choice = AlgorithmChoice(algo=algo)
        before = run_record(TINY, load_scenario(TINY), config, choice)
        after = run_record(copy, load_scenario(copy), config, choice)
        assert before["truth_fingerprint"] == after["truth_fingerprint"]
        assert before["scenario_fingerprint"] != after["scenario_fingerprint"]
        assert [line.split(":")[0] for line in
                record_differences(before, after, BOOKKEEPING)] == differs, algo
        older = {key: value for key, value in before.items() if key != "truth_fingerprint"}
        assert [line.split(":")[0] for line in
                record_differences(older, after, BOOKKEEPING)] == ["scenario_fingerprint"]


# -- the simulated system: --incident, --sumo-mode, --guidance ---------------------------------
# A 2-episode SAC run with 2 workers acts at random (SB3's warm-up before learning_starts, from
# the seeded action space), so its two episodes take the very actions of the reference's first
# two: only the simulated system differs.


def test_train_in_meso_records_the_mode_and_learns_from_meso_loops(
        tmp_path: Path, sac_reference: Path, capsys) -> None:
    argv = ["train", str(TINY), "--algo", "sac", "--episodes", "2", "--n-envs", "2",
            "--no-ue-check", "--out", str(tmp_path)]
    assert main([*argv, "--sumo-mode", "meso"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 2
    for record in (json.loads((tmp_path / "config.json").read_text()),
                   json.loads((tmp_path / "finished.json").read_text())["config"]):
        assert {k: record["train"][k] for k in ("incidents", "sumo_mode", "guidance")} == {
            "incidents": [], "sumo_mode": "meso", "guidance": None}
    rows = pd.read_csv(tmp_path / "episodes.csv")
    micro = pd.read_csv(sac_reference / "episodes.csv").head(2)
    assert list(rows["seed"]) == [0, 1] and (rows["arrived"] == rows["vehicles"]).all()
    assert (rows["vehicles"] == micro["vehicles"]).all()  # the same demand
    assert (rows["ttt"] != micro["ttt"]).all()  # the same actions in another model
    # what the learner saw: SUMO's meso loop counts and space-mean speeds, not E1 zeros
    checkpoint = CheckpointStore(tmp_path / "checkpoints").latest()
    model = ALGORITHMS["sac"].load(checkpoint.model_path, device="cpu")
    model.load_replay_buffer(checkpoint.replay_buffer_path)
    stored = model.replay_buffer.next_observations[:model.replay_buffer.pos].reshape(-1, 5)
    assert stored.shape == (8, 5)  # 4 steps x 2 workers: [t, flow a, flow b1, speed a, b1]
    flows, speeds = stored[:, 1:3], stored[:, 3:5]
    vehicles = flows * np.array([1800, 3600]) * 60 / 3600  # per 60-s interval, lanes 1 and 2
    np.testing.assert_allclose(vehicles, np.round(vehicles), atol=1e-3)  # loop counts
    assert (vehicles.sum(axis=0) > 10).all()  # random splits: both routes carry traffic
    assert np.all((speeds > 0) & (speeds <= 2))
    # another mode is another run: refused in one line, nothing written
    before = _snapshot(tmp_path)
    assert main([*argv, "--sumo-mode", "micro", "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "train.sumo_mode: 'meso' there, None here" in err
    assert _snapshot(tmp_path) == before


#: An incident UE feels (UE sends nobody over b1 while tiny's "crash" blocks it): 'a' at 3 m/s.
SLOW_A = ('\n[[incident]]\nid = "slow-a"\nlink = "a"\nstart = 30\nend = 200\nlanes_closed = 0\n'
          'speed = 3.0\n')


def test_train_with_an_incident_applies_it_in_every_sumo_episode(
        tmp_path: Path, sac_reference: Path, make_scenario) -> None:
    scenario_dir = make_scenario(tiny_toml() + SLOW_A)
    config = _sac(episodes=2, incidents=("slow-a",), ue_check=True)
    episodes = train(str(scenario_dir), config, tmp_path / "run")
    record = json.loads((tmp_path / "run" / "config.json").read_text())
    assert record["train"]["incidents"] == ["slow-a"] and record["train"]["sumo_mode"] is None
    plain = pd.read_csv(sac_reference / "episodes.csv").head(2)  # tiny without the incident
    # the same actions with 'a' at 3 m/s for 170 s: every episode slower
    assert (episodes["vehicles"] == plain["vehicles"]).all()
    assert (episodes["ttt"] > plain["ttt"] + 100).all()
    # the UE comparison and the reward's reference rollouts ran with the incident too
    scenario = load_scenario(scenario_dir)
    ue = ue_ttt_per_seed(scenario, [0, 1], config.beta, config.sumo_iterations)
    assert (episodes["ue_ttt"] > pd.Series([ue[0], ue[1]]) + 100).all()
    # Fbar: fewer vehicles finished by the interval ends
    assert sum(record["reward"]["baseline"]) < sum(reward_reference(scenario,
                                                                    config.beta).baseline)
    # another incident set is another run
    with pytest.raises(TransRLError, match=r"train\.incidents: \['slow-a'\] there, \[\] here"):
        train(str(scenario_dir), _sac(episodes=2, ue_check=True), tmp_path / "run",
              resume=True)


def test_a_run_recorded_before_the_simulation_settings_still_resumes(finished_run: Path) -> None:
    """A config.json without incidents, sumo_mode, guidance (written before they existed)
    means their defaults: the run is still finished for the default configuration, and for
    the scenario's own modes given explicitly."""
    for name in ("config.json", "finished.json"):
        data = json.loads((finished_run / name).read_text())
        record = data if name == "config.json" else data["config"]
        for key in ("incidents", "sumo_mode", "guidance"):
            del record["train"][key]
        (finished_run / name).write_text(json.dumps(data, indent=2))
    before = _snapshot(finished_run)
    for config in (_sac(), _sac(sumo_mode="micro", guidance="departure")):
        assert is_finished(finished_run, str(TINY), config)
        assert len(train(str(TINY), config, finished_run, resume=True)) == 6
    assert not is_finished(finished_run, str(TINY), _sac(sumo_mode="meso"))
    assert _snapshot(finished_run) == before
