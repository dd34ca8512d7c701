"""The teacher of a run and the warm start (rl/warm_start.py): SUMO episode counts, the
comparison's mismatch draw, behaviour cloning on visited states (copy and L-BFGS; TransRL, SAC,
PPO), teacher rollouts in the replay buffer, critic pre-training, warm-up actions, and a freshly
warm-started TransRL acting pre-DSO on two-route (real SUMO)."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from tests.conftest import TINY
from transrl_sumo.policies import AssignmentContext, make_policy
from transrl_sumo.rl.baselines import AlgorithmChoice, OffPolicyHyperparameters, make_model
from transrl_sumo.rl.teacher import TeacherConfig
from transrl_sumo.rl.training import TrainConfig
from transrl_sumo.rl.transrl import TransRL
from transrl_sumo.rl.warm_start import (
    INITIAL_MODEL,
    TEACHER_REPORT,
    PreparedTeacher,
    WarmStartConfig,
    prepare_teacher,
    start_from_teacher,
    sumo_episode_counts,
    teacher_model_policies,
    warm_start,
)
from transrl_sumo.scenario.registry import resolve_scenario
from transrl_sumo.sumo import EnvConfig, RoutingEnv

QUICK = TeacherConfig(rollouts=1, perturbed_rollouts=1)
WARM = WarmStartConfig(teacher_rollouts=2, critic_steps=30)
TINY_STEPS = 4  # intervals of the tiny scenario


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread():
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


@pytest.fixture(scope="module")
def tiny_teacher() -> PreparedTeacher:
    """Imitation (1 + 1 episodes) and 2 teacher rollouts on tiny, for 2 workers."""
    config = TrainConfig(algo="transrl", n_envs=2, teacher=QUICK, warm_start_settings=WARM)
    return prepare_teacher(TINY, config, EnvConfig(beta=0.1))


def _visited(prepared: PreparedTeacher) -> np.ndarray:
    rollouts = prepared.rollouts.observations
    return np.concatenate([prepared.imitation.observations,
                           rollouts.reshape(-1, rollouts.shape[-1])])


def test_sumo_episode_counts_by_hand() -> None:
    hp = OffPolicyHyperparameters(learning_starts_episodes=2)
    transrl = TrainConfig(algo="transrl", n_envs=3, episodes=9)
    # imitation 2 + 4; teacher rollouts 4 -> 6 (whole rounds of 3 workers); warm-up: 2 x 4
    # steps = 3 vector steps of 3 workers, all in the first round: its 3 episodes
    assert sumo_episode_counts(transrl, AlgorithmChoice("transrl", off_policy=hp), 4, 9) == {
        "training": 9, "warmup": 3, "warmup_actions": "teacher", "teacher_check": 0, "imitation": 6,
        "teacher_rollouts": 6, "total": 21}
    assert sumo_episode_counts(TrainConfig(algo="sac", n_envs=2),
                               AlgorithmChoice("sac", off_policy=hp), 12, 50) == {
        "training": 50, "warmup": 2, "warmup_actions": "uniform", "teacher_check": 0,
        "imitation": 0,
        "teacher_rollouts": 0, "total": 50}
    assert sumo_episode_counts(TrainConfig(algo="ppo", n_envs=1, warm_start="on"),
                               AlgorithmChoice("ppo"), 12, 8) == {
        "training": 8, "warmup": 0, "warmup_actions": "none", "teacher_check": 0, "imitation": 6,
        "teacher_rollouts": 0, "total": 14}

    # a checked teacher: 6 check episodes per candidate before the imitation
    checked = replace(transrl, teacher_policy="best-of:pre-dso,ue,so-sumo")
    counts = sumo_episode_counts(checked, AlgorithmChoice("transrl", off_policy=hp), 4, 9)
    assert (counts["teacher_check"], counts["total"]) == (18, 39)
    assert sumo_episode_counts(replace(checked, algo="sac"), AlgorithmChoice("sac"), 4, 9
                               )["teacher_check"] == 0  # no teacher, no check


def test_the_prepared_teacher_ran_the_counted_episodes(tiny_teacher: PreparedTeacher) -> None:
    config = TrainConfig(algo="transrl", n_envs=2, teacher=QUICK, warm_start_settings=WARM)
    counts = sumo_episode_counts(config, AlgorithmChoice("transrl"), TINY_STEPS, 0)
    assert len(tiny_teacher.imitation.observations) == counts["imitation"] * TINY_STEPS
    rollouts = tiny_teacher.rollouts
    assert rollouts.observations.shape[:2] == (counts["teacher_rollouts"], TINY_STEPS)
    assert rollouts.dones[:, -1].all() and not rollouts.dones[:, :-1].any()
    assert tiny_teacher.fit.max_error <= 0.0021  # the clip at 0.002 / 0.998 at most


def _ratios(policy) -> np.ndarray:
    obs = np.zeros(7, dtype=np.float32)
    return np.array([np.concatenate(policy.ratios(k, obs)) for k in range(12)])


def test_the_teacher_imitates_the_comparisons_pre_dso_whatever_the_training_seed() -> None:
    """The teacher's model policy is pre-DSO on the comparison's mismatch draw
    (``mismatch_seed``, 0 by default), not on one following the training seed."""
    scenario = resolve_scenario("two-route")  # interior SO ratios, moved by the mismatch
    mismatch = (0.1, 0.3)
    draw0 = _ratios(make_policy("pre-dso", scenario, AssignmentContext(mismatch=mismatch)))
    draw3 = _ratios(make_policy("pre-dso", scenario,
                                AssignmentContext(mismatch=mismatch, mismatch_seed=3)))
    assert np.abs(draw0 - draw3).max() > 0.01  # the draws differ: the test can tell them apart
    for seed in (0, 7):
        config = TrainConfig(mismatch=mismatch, seed=seed)
        teacher = teacher_model_policies(scenario, config)["pre-dso"]
        np.testing.assert_array_equal(_ratios(teacher), draw0)
    config = TrainConfig(mismatch=mismatch, seed=7, mismatch_seed=3)
    teacher = teacher_model_policies(scenario, config)["pre-dso"]
    np.testing.assert_array_equal(_ratios(teacher), draw3)


def _tiny_model(algo: str, net_arch: tuple[int, ...] | None, teacher) -> object:
    choice = (AlgorithmChoice(algo) if net_arch is None else
              AlgorithmChoice(algo, off_policy=OffPolicyHyperparameters(net_arch=net_arch)))
    vec = DummyVecEnv([lambda: RoutingEnv(TINY)] * 2)  # 2 workers, never stepped here
    return make_model(choice, vec, TINY_STEPS, 0, teacher)


@pytest.mark.parametrize(("algo", "net_arch", "method"), [
    ("transrl", None, "copy"), ("transrl", (32,), "l-bfgs"), ("sac", None, "copy"),
    ("ppo", None, "l-bfgs")])
def test_the_warm_started_actor_reproduces_the_teachers_actions(
        tiny_teacher: PreparedTeacher, algo: str, net_arch: tuple[int, ...] | None,
        method: str) -> None:
    model = _tiny_model(algo, net_arch, tiny_teacher.teacher)
    report = warm_start(model, tiny_teacher, WARM)
    assert report["behaviour_cloning"] == method
    states = _visited(tiny_teacher)
    actions, _ = model.predict(states, deterministic=True)
    with th.no_grad():
        wanted = tiny_teacher.teacher.action(th.as_tensor(states)).numpy()
    assert np.abs(actions - wanted).max() < 0.01
    assert report["cloning_max_error"] == pytest.approx(np.abs(actions - wanted).max())
    obs = th.as_tensor(states)
    with th.no_grad():
        log_std = (model.policy.log_std.expand(len(states), -1) if algo == "ppo"
                   else model.actor.get_action_dist_params(obs)[1])
    np.testing.assert_allclose(log_std.detach(), math.log(WARM.noise), rtol=1e-6)


def _critic_error(model: TransRL, rollouts) -> float:
    """Mean squared error of both critics against the rollouts' rewards-to-go (gamma = 1;
    the soft terms, alpha x a KL of about 1 per step, are small beside returns of ~80)."""
    obs = th.as_tensor(rollouts.observations.reshape(-1, rollouts.observations.shape[-1]))
    actions = th.as_tensor(rollouts.actions.reshape(-1, rollouts.actions.shape[-1]))
    to_go = np.flip(np.cumsum(np.flip(rollouts.rewards, 1), 1), 1).reshape(-1, 1)
    with th.no_grad():
        return float(sum(((q - th.as_tensor(to_go.copy())) ** 2).mean()
                         for q in model.critic(obs, actions)) / 2)


def test_teacher_rollouts_fill_the_buffer_and_train_the_critic(
        tiny_teacher: PreparedTeacher) -> None:
    model = _tiny_model("transrl", None, tiny_teacher.teacher)
    actor = {k: v.clone() for k, v in model.actor.state_dict().items()}
    error_before = _critic_error(model, tiny_teacher.rollouts)
    settings = WarmStartConfig(teacher_rollouts=2, critic_steps=300, critic_lr=1e-2)
    report = warm_start(model, tiny_teacher, settings)
    buffer, rollouts = model.replay_buffer, tiny_teacher.rollouts
    # 2 rollouts for 2 workers: one round, episode i in column i, its 4 steps in rows 0..3
    assert buffer.pos == TINY_STEPS and model.num_timesteps == 0
    np.testing.assert_array_equal(buffer.actions[:TINY_STEPS], rollouts.actions.swapaxes(0, 1))
    np.testing.assert_array_equal(buffer.rewards[:TINY_STEPS], rollouts.rewards.T)
    assert buffer.dones[TINY_STEPS - 1].all() and not buffer.dones[:TINY_STEPS - 1].any()
    assert report["critic_steps"] == settings.critic_steps
    assert _critic_error(model, rollouts) < 0.5 * error_before
    target = model.critic_target.state_dict()
    assert all(th.equal(v, target[k]) for k, v in model.critic.state_dict().items())
    # the actor was cloned before the critic's pre-training and not moved by it
    cloned = _tiny_model("transrl", None, tiny_teacher.teacher)
    warm_start(cloned, tiny_teacher, WarmStartConfig(teacher_rollouts=2, critic_steps=0))
    assert all(th.equal(v, cloned.actor.state_dict()[k])
               for k, v in model.actor.state_dict().items())
    assert any(not th.equal(v, actor[k]) for k, v in model.actor.state_dict().items())


def test_warm_up_actions_come_from_the_teacher(tiny_teacher: PreparedTeacher) -> None:
    """Before learning_starts a warm-started learner samples its actor (the teacher's mean,
    ratio SD at most noise / 2 = 0.05), not the uniform box (SD 0.29)."""
    model = _tiny_model("transrl", None, tiny_teacher.teacher)
    warm_start(model, tiny_teacher, WARM)
    model._last_obs = np.repeat(_visited(tiny_teacher)[:1], 2, axis=0)

    def warm_up_sd() -> float:
        draws = [model._sample_action(learning_starts=10**6, n_envs=2)[0] for _ in range(300)]
        return float(np.std(draws))

    assert model.warmup_actions == "actor" and warm_up_sd() < 0.06
    model.warmup_actions = "uniform"
    assert warm_up_sd() > 0.25


def test_a_fresh_warm_started_transrl_acts_pre_dso_on_two_route(tmp_path: Path) -> None:
    """At every interval of a mean-demand episode (real SUMO), the warm-started TransRL's
    deterministic action is the comparison's pre-DSO's within 0.01; the run's report and its
    initial model are written."""
    config = TrainConfig(algo="transrl", n_envs=1,
                         teacher=TeacherConfig(rollouts=1, perturbed_rollouts=0),
                         warm_start_settings=WarmStartConfig(teacher_rollouts=1,
                                                             critic_steps=20))
    env_config = EnvConfig(beta=0.1)
    prepared = prepare_teacher("two-route", config, env_config)
    vec = DummyVecEnv([lambda: RoutingEnv("two-route", env_config)])
    model = make_model(AlgorithmChoice("transrl"), vec, 12, 0, prepared.teacher)
    start_from_teacher(model, prepared, config, tmp_path)
    report = json.loads((tmp_path / TEACHER_REPORT).read_text())
    assert report["mismatch_seed"] == 0 and report["warm_start"]["teacher_rollouts"] == 1
    initial = TransRL.load(tmp_path / INITIAL_MODEL, device="cpu")
    scenario = resolve_scenario("two-route")
    pre_dso = make_policy("pre-dso", scenario, AssignmentContext())
    env = RoutingEnv(scenario, env_config)
    try:
        obs, info = env.reset(seed=1000, options={"demand": "mean"})
        pre_dso.reset(scenario, info)
        done, k, gaps = False, 0, []
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            np.testing.assert_array_equal(initial.predict(obs, deterministic=True)[0], action)
            gaps.append(np.abs(action - env.action_map.to_action(pre_dso.ratios(k, obs))).max())
            obs, _, done, _, _ = env.step(action)
            k += 1
    finally:
        env.close()
    assert k == 12 and max(gaps) <= 0.01
