"""Safety fallback (rl/fallback.py) on the tiny SUMO network: distance 0 executes (and stores)
the teacher's action at every step, distance 1 never overrides; overridden steps per episode
in episodes.csv."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper

from tests.conftest import TINY
from transrl_sumo.rl import fallback
from transrl_sumo.rl.baselines import AlgorithmChoice, OffPolicyHyperparameters, make_model
from transrl_sumo.rl.teacher import TeacherConfig
from transrl_sumo.rl.training import TrainConfig, train
from transrl_sumo.rl.transrl import GaussianTeacher
from transrl_sumo.settings import SettingError
from transrl_sumo.sumo import EnvConfig, RoutingEnv

STEPS = 4  # tiny: four control intervals
QUICK = OffPolicyHyperparameters(batch_size=8, learning_starts_episodes=1, net_arch=(8,),
                                 updates_per_transition=1.0)


class ActionRecorder(VecEnvWrapper):
    """Records every (observation, action) pair handed to the wrapped env."""

    def __init__(self, venv) -> None:
        super().__init__(venv)
        self.pairs: list[tuple[np.ndarray, np.ndarray]] = []
        self._obs = None

    def reset(self):
        self._obs = self.venv.reset()
        return self._obs

    def step_async(self, actions) -> None:
        self.pairs.append((self._obs.copy(), np.array(actions, copy=True)))
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self._obs = obs
        return obs, rewards, dones, infos


def _run(distance: float | None, episodes: int = 3):
    env = RoutingEnv(str(TINY), EnvConfig(beta=0.1))
    vec = ActionRecorder(DummyVecEnv([lambda: env]))
    try:
        th.manual_seed(0)  # the teacher's weights: any mu(s) will do
        teacher = GaussianTeacher(env.observation_space.shape[0], env.action_space.low,
                                  env.action_space.high, sigma=0.1, net_arch=(8,))
        model = make_model(AlgorithmChoice("transrl", off_policy=QUICK), vec, STEPS, seed=3,
                           teacher=teacher)
        fallback.enable(model, distance)
        model.learn(episodes * STEPS)
    finally:
        vec.close()
    obs = np.concatenate([o for o, _ in vec.pairs])
    executed = np.concatenate([a for _, a in vec.pairs])
    return model, obs, executed


def _stored_actions(model) -> np.ndarray:
    buffer = model.replay_buffer
    return model.policy.unscale_action(buffer.actions[:buffer.pos, 0])


def test_distance_zero_executes_and_stores_the_teachers_action_at_every_step() -> None:
    model, obs, executed = _run(0.0)
    teacher = fallback.teacher_actions(model, obs)
    assert len(executed) == 3 * STEPS  # warm-up episode and two learning episodes
    np.testing.assert_allclose(executed, teacher, atol=1e-6)
    np.testing.assert_allclose(_stored_actions(model), teacher, atol=1e-5)
    assert list(model.fallback_counts) == [3 * STEPS]
    assert fallback.take_episode_overrides(model, 0) == 3 * STEPS
    assert list(model.fallback_counts) == [0]


def test_distance_one_never_overrides() -> None:
    model, obs, executed = _run(1.0)
    teacher = fallback.teacher_actions(model, obs)
    assert list(model.fallback_counts) == [0]
    assert np.abs(executed - teacher).max() > 0.05  # the learner's own (random) actions
    np.testing.assert_allclose(_stored_actions(model), executed, atol=1e-5)


def test_episode_log_counts_overridden_steps(tmp_path) -> None:
    config = TrainConfig(algo="transrl", episodes=2, n_envs=2, ue_check=False,
                         fallback_distance=0.0,
                         teacher=TeacherConfig(rollouts=1, perturbed_rollouts=1, epochs=50))
    assert config.label == "transrl(sigma=0.01,fallback=0)"
    episodes = train(str(TINY), config, tmp_path)
    assert list(episodes["overridden_steps"]) == [STEPS, STEPS]


def test_fallback_needs_transrl_and_a_distance_in_the_box() -> None:
    with pytest.raises(SettingError, match="fallback_distance needs algo transrl"):
        TrainConfig(algo="sac", fallback_distance=0.1)
    with pytest.raises(SettingError, match=r"fallback_distance must be .* in \[0, 1\]"):
        TrainConfig(fallback_distance=1.5)
    sac = make_model(AlgorithmChoice("sac", off_policy=QUICK),
                     DummyVecEnv([lambda: RoutingEnv(str(TINY))]), STEPS, seed=0)
    with pytest.raises(ValueError, match="needs a model with a teacher"):
        fallback.enable(sac, 0.1)


def test_resume_with_the_fallback_is_exact(tmp_path) -> None:
    """Without the warm start (the actor starts at SAC's initial policy, far from the teacher
    on some states only), distance 0.2 overrides some steps but not all (13 of 16 when this was
    written); a run stopped after 2 episodes and resumed to 4 has the rows (overridden_steps
    included) of the uninterrupted run."""
    config = TrainConfig(algo="transrl", episodes=4, n_envs=2, ue_check=False,
                         fallback_distance=0.2, checkpoint_episodes=2, warm_start="off",
                         teacher=TeacherConfig(rollouts=1, perturbed_rollouts=1, epochs=50))
    straight = train(str(TINY), config, tmp_path / "straight")
    train(str(TINY), replace(config, episodes=2), tmp_path / "resumed")
    resumed = train(str(TINY), config, tmp_path / "resumed", resume=True)
    pd.testing.assert_frame_equal(resumed.drop(columns="wall_seconds"),
                                  straight.drop(columns="wall_seconds"), check_exact=True)
    assert 0 < straight["overridden_steps"].sum() < 4 * STEPS
