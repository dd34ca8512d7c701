"""TransRL: Theorem 1 (flat teacher = SAC), densities over the same variable, pull towards the
teacher, save/load, determinism, smoke training on SUMO."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC

from tests.conftest import TINY
from transrl_sumo.rl.transrl import GaussianTeacher, TransRL
from transrl_sumo.sumo import EnvConfig, RoutingEnv

SMALL = {"learning_starts": 0, "batch_size": 32, "buffer_size": 1000,
         "policy_kwargs": {"net_arch": [32, 32]}, "device": "cpu"}


class ZeroRewardEnv(gym.Env):
    """A one-step task with reward 0: the only learning signal left is the teacher term."""

    observation_space = gym.spaces.Box(0.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Box(0.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.np_random.uniform(0, 1, 2).astype(np.float32), {}

    def step(self, action):
        return self.np_random.uniform(0, 1, 2).astype(np.float32), 0.0, True, False, {}


def _teacher(sigma: float, mean: float = 0.8) -> GaussianTeacher:
    teacher = GaussianTeacher(2, np.zeros(2), np.ones(2), sigma=sigma, net_arch=(8,))
    with th.no_grad():  # mu(s) = constant `mean` in both dimensions
        for p in teacher.mu_net.parameters():
            p.zero_()
        teacher.mu_net[-1].bias.fill_(float(np.log(mean / (1 - mean))))
    return teacher


def _fill(model, steps: int = 64) -> None:
    model.learn(steps)  # learning_starts=0 and gradient_steps=1: fills the buffer and trains


def test_flat_teacher_gives_exactly_sac() -> None:
    """Theorem 1: with log pi_TC = 0 every loss (hence every gradient) is SAC's."""
    sac = SAC("MlpPolicy", ZeroRewardEnv(), seed=3, ent_coef=0.1, **SMALL)
    sac.learn(40)
    trl = TransRL("MlpPolicy", ZeroRewardEnv(), teacher=None, alpha=0.1, seed=3, **SMALL)
    trl.learn(40)
    for (name, a), (_, b) in zip(sac.policy.state_dict().items(),
                                 trl.policy.state_dict().items(), strict=True):
        assert th.equal(a, b), name


def test_densities_are_over_the_same_squashed_variable() -> None:
    """Both exp(log pi(u|s)) (SB3 actor) and exp(log pi_TC(u|s)) integrate to ~1 over
    u in [-1, 1]; and pi_TC(u) = pi_TC(a(u)) * (high - low) / 2 per dimension."""
    env = gym.make("Pendulum-v1")  # 1-D action box [-2, 2]
    model = SAC("MlpPolicy", env, seed=0, device="cpu")
    obs = th.zeros((1, 3))
    u = th.linspace(-0.999999, 0.999999, 20001).reshape(-1, 1)
    mean_actions, log_std, _ = model.actor.get_action_dist_params(obs)
    dist = model.actor.action_dist.proba_distribution(mean_actions, log_std)
    actor_mass = th.trapezoid(th.exp(dist.log_prob(u)), u[:, 0])
    assert float(actor_mass) == pytest.approx(1.0, abs=2e-3)
    teacher = GaussianTeacher(3, np.array([-2.0]), np.array([2.0]), sigma=0.05, net_arch=(4,))
    logp = teacher.log_prob_squashed(obs.expand(len(u), 3), u)
    assert float(th.trapezoid(th.exp(logp), u[:, 0])) == pytest.approx(1.0, abs=1e-3)
    a = -2.0 + (u + 1.0) * 2.0
    direct = teacher.log_prob(obs.expand(len(u), 3), a) + np.log(2.0)
    th.testing.assert_close(logp, direct)


def test_small_sigma_pulls_the_policy_mean_to_the_teacher() -> None:
    env = ZeroRewardEnv()
    model = TransRL("MlpPolicy", env, teacher=_teacher(sigma=0.002, mean=0.8), alpha=1.0,
                    seed=0, learning_rate=3e-3, **SMALL)
    model.learn(1500)
    obs = np.random.default_rng(0).uniform(0, 1, (50, 2)).astype(np.float32)
    actions, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(actions.mean(axis=0), [0.8, 0.8], atol=0.05)
    # a wide teacher leaves the policy free: no pull to 0.8 after the same training
    loose = TransRL("MlpPolicy", env, teacher=_teacher(sigma=5.0, mean=0.8), alpha=1.0,
                    seed=0, learning_rate=3e-3, **SMALL)
    loose.learn(1500)
    far, _ = loose.predict(obs, deterministic=True)
    assert np.abs(far.mean(axis=0) - 0.8).max() > np.abs(actions.mean(axis=0) - 0.8).max()


def test_auto_alpha_and_logged_values() -> None:
    env = ZeroRewardEnv()
    model = TransRL("MlpPolicy", env, teacher=_teacher(0.05), alpha="auto", seed=1, **SMALL)
    assert model.target_kl == pytest.approx(2 * (1 + np.log(2)))
    model.learn(50)
    values = model.logger.name_to_value
    assert {"train/kl", "train/alpha", "train/teacher_logp", "train/alpha_loss"} <= set(values)


def test_save_load_round_trip_keeps_teacher_and_policy(tmp_path) -> None:
    env = ZeroRewardEnv()
    model = TransRL("MlpPolicy", env, teacher=_teacher(0.05, mean=0.3), alpha=0.2, seed=2,
                    **SMALL)
    model.learn(50)
    model.save(tmp_path / "model.zip")
    loaded = TransRL.load(tmp_path / "model.zip", env=env, device="cpu")
    obs = np.random.default_rng(1).uniform(0, 1, (10, 2)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0],
                                  loaded.predict(obs, deterministic=True)[0])
    t_obs = th.as_tensor(obs)
    th.testing.assert_close(loaded.teacher.mean(t_obs), model.teacher.mean(t_obs))
    assert float(loaded.teacher.sigma) == pytest.approx(0.05)


def test_smoke_training_on_sumo_is_deterministic() -> None:
    def run() -> np.ndarray:
        env = RoutingEnv(str(TINY), EnvConfig(beta=0.1))
        th.manual_seed(0)  # the teacher's initial weights
        teacher = GaussianTeacher(env.observation_space.shape[0], env.action_space.low,
                                  env.action_space.high, sigma=0.1, net_arch=(8,))
        model = TransRL("MlpPolicy", env, teacher=teacher, alpha=0.1, seed=5, **SMALL)
        model.learn(3 * 4)  # three episodes of four intervals
        env.close()
        obs = np.linspace(0, 1, 5 * 5, dtype=np.float32).reshape(5, 5)
        return model.predict(obs, deterministic=True)[0]

    np.testing.assert_array_equal(run(), run())
