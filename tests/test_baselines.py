"""Fair baselines (rl/baselines.py): one gamma, PPO starting at the box centre, SAC's stated
initial temperature, SAC = TransRL with a flat teacher, gradient steps scaled with workers."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import DummyVecEnv

from tests.conftest import TINY
from transrl_sumo.rl.baselines import (
    ALGORITHMS,
    SAC_INITIAL_ALPHA,
    AlgorithmChoice,
    OffPolicyHyperparameters,
    gradient_steps,
    make_model,
    off_policy_kwargs,
)
from transrl_sumo.rl.nstep import SoftNStepReplayBuffer
from transrl_sumo.rl.transrl import DEFAULT_ALPHA, GaussianTeacher
from transrl_sumo.sumo import EnvConfig, RoutingEnv

STEPS = 3  # episode length of the toy task


class ThreeStepEnv(gym.Env):
    """Episodes of exactly three steps, reward = -|a - 0.7| summed over two dimensions."""

    observation_space = gym.spaces.Box(0.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Box(0.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.np_random.uniform(0, 1, 2).astype(np.float32), {}

    def step(self, action):
        self.t += 1
        reward = -float(np.abs(np.asarray(action) - 0.7).sum())
        obs = self.np_random.uniform(0, 1, 2).astype(np.float32)
        return obs, reward, self.t == STEPS, False, {}


def _vec(n: int = 1) -> DummyVecEnv:
    return DummyVecEnv([ThreeStepEnv for _ in range(n)])


def _teacher(obs_dim: int, d: int) -> GaussianTeacher:
    return GaussianTeacher(obs_dim, np.zeros(d), np.ones(d), sigma=0.1, net_arch=(8,))


@pytest.mark.parametrize("algo", ["sac", "transrl", "ppo"])
def test_every_learner_is_undiscounted(algo: str) -> None:
    model = make_model(AlgorithmChoice(algo), _vec(), STEPS, seed=0, teacher=_teacher(2, 2))
    assert model.gamma == 1.0
    if algo != "ppo":  # Monte-Carlo by default: the window is the episode
        assert isinstance(model.replay_buffer, SoftNStepReplayBuffer)
        assert (model.replay_buffer.n_steps, model.replay_buffer.gamma) == (STEPS, 1.0)


def test_ppo_initial_action_is_the_box_centre() -> None:
    env = RoutingEnv(str(TINY), EnvConfig(beta=0.1))
    vec = DummyVecEnv([lambda: env])
    try:
        model = make_model(AlgorithmChoice("ppo"), vec, 4, seed=0)
        first = vec.reset()
        others = np.random.default_rng(0).uniform(0, 1, (20, *first.shape[1:]))
        obs = np.concatenate([first, others.astype(np.float32)])
        action, _ = model.predict(obs, deterministic=True)
        assert action.shape == (21, env.action_space.shape[0])
        np.testing.assert_allclose(action, 0.5, atol=1e-6)
        # sampled actions are the Gaussian sample mapped into the box (not clipped onto its
        # edges): inside (0, 1), centred on 0.5
        sampled, _ = model.predict(np.repeat(first, 2000, axis=0), deterministic=False)
        assert ((sampled > 0) & (sampled < 1)).all()
        assert abs(float(sampled.mean()) - 0.5) < 0.02
        # one rollout on SUMO: the buffer keeps z (outside the box too), the env gets tanh(z)
        model.learn(8)
        z = model.rollout_buffer.actions
        assert (np.abs(z) > 1).any()
        np.testing.assert_allclose(model.policy.unscale_action(z), (np.tanh(z) + 1) / 2,
                                   rtol=1e-6)
    finally:
        vec.close()


def test_ppo_box_mapping_survives_save_and_load(tmp_path) -> None:
    model = make_model(AlgorithmChoice("ppo"), _vec(), STEPS, seed=1)
    model.learn(2 * STEPS * 2)
    model.save(tmp_path / "ppo.zip")
    loaded = ALGORITHMS["ppo"].load(tmp_path / "ppo.zip", device="cpu")
    obs = np.random.default_rng(2).uniform(0, 1, (10, 2)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0],
                                  loaded.predict(obs, deterministic=True)[0])
    assert loaded.policy.squash_output


def test_sac_starts_at_transrl_alpha_and_transrl_auto_too() -> None:
    sac = make_model(AlgorithmChoice("sac"), _vec(), STEPS, seed=0)
    assert float(th.exp(sac.log_ent_coef.detach())) == pytest.approx(SAC_INITIAL_ALPHA) == \
        pytest.approx(DEFAULT_ALPHA) == pytest.approx(0.3)
    assert sac.target_kl == 2.0  # flat teacher: KL <= d is SAC's entropy target -d
    trl = make_model(AlgorithmChoice("transrl", alpha="auto"), _vec(), STEPS, seed=0,
                     teacher=_teacher(2, 2))
    assert float(th.exp(trl.log_ent_coef.detach())) == pytest.approx(DEFAULT_ALPHA)


def test_sac_baseline_is_sb3_sac_for_one_step_targets() -> None:
    """Theorem 1 with the tuned temperature: the SAC baseline (TransRL, flat teacher, target
    KL d) trains exactly as SB3's SAC(ent_coef="auto_<DEFAULT_ALPHA>") with 1-step targets."""
    hp = OffPolicyHyperparameters(n_steps=1, updates_per_transition=1.0, batch_size=16,
                                  learning_starts_episodes=1, net_arch=(16, 16))
    ours = make_model(AlgorithmChoice("sac", off_policy=hp), _vec(), STEPS, seed=4)
    ours.learn(30)
    kwargs = off_policy_kwargs(hp, 1, STEPS)
    kwargs.pop("replay_buffer_class")
    kwargs.pop("replay_buffer_kwargs")
    sb3 = SAC("MlpPolicy", _vec(), ent_coef=f"auto_{DEFAULT_ALPHA}", seed=4, device="cpu", **kwargs)
    sb3.learn(30)
    assert ours._n_updates == sb3._n_updates == 27
    theirs = sb3.policy.state_dict()
    for name, value in ours.policy.state_dict().items():
        assert th.equal(value, theirs[name]), name
    assert th.equal(ours.log_ent_coef, sb3.log_ent_coef)


@pytest.mark.parametrize("n_envs", [1, 2, 4])
def test_gradient_steps_per_transition_are_fixed_whatever_the_workers(n_envs: int) -> None:
    hp = OffPolicyHyperparameters(updates_per_transition=1.5 if n_envs != 1 else 2.0,
                                  learning_starts_episodes=1, batch_size=8, net_arch=(8,))
    model = make_model(AlgorithmChoice("sac", off_policy=hp), _vec(n_envs), STEPS, seed=0)
    assert model.gradient_steps == hp.updates_per_transition * n_envs
    vec_steps = 4 * STEPS
    model.learn(vec_steps * n_envs)
    # SB3 trains after the k-th vector step once k * n_envs transitions exceed learning_starts
    # (one episode: STEPS); each time updates_per_transition x n_envs gradient steps
    trained = [k for k in range(1, vec_steps + 1) if k * n_envs > STEPS]
    assert model._n_updates == len(trained) * hp.updates_per_transition * n_envs


def test_update_ratio_must_give_whole_gradient_steps() -> None:
    with pytest.raises(ValueError, match="whole number"):
        gradient_steps(OffPolicyHyperparameters(updates_per_transition=0.75), 2)
    assert gradient_steps(OffPolicyHyperparameters(updates_per_transition=0.5), 2) == 1
