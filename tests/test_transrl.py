"""TransRL: Theorem 1 (flat teacher = SAC), densities over the same variable, the KL-optimal
squashed actor acts the teacher's mean (edges included), what sigma means for the ratio, pull
towards the teacher, the teacher inside the policy (save/load), determinism, smoke training on
SUMO."""

from __future__ import annotations

import io
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution

from tests.conftest import TINY
from transrl_sumo.rl.transrl import GaussianTeacher, TransRL, TransRLPolicy
from transrl_sumo.sumo import EnvConfig, RoutingEnv


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread():
    """Small networks: more intra-op threads only contend with other processes (measured here:
    the KL-optimality test took 94 s with 2 threads on 2 busy cores, 14 s with one)."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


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


def _constant_teacher(means: list[float], sigma: float, sigma_kind: str = "variance",
                      obs_dim: int = 2) -> GaussianTeacher:
    """mu(s) = ``means`` (one per action dimension of the box [0, 1]^d) at every state."""
    d = len(means)
    teacher = GaussianTeacher(obs_dim, np.zeros(d), np.ones(d), sigma=sigma,
                              sigma_kind=sigma_kind, net_arch=(8,))
    logits = [30.0 if m == 1 else -30.0 if m == 0 else float(np.log(m / (1 - m)))
              for m in means]  # sigmoid(+-30) is 1 / 0 in float32
    with th.no_grad():
        for p in teacher.mu_net.parameters():
            p.zero_()
        teacher.mu_net[-1].bias.copy_(th.tensor(logits))
    return teacher.requires_grad_(False)


def _teacher(sigma: float, mean: float = 0.8) -> GaussianTeacher:
    return _constant_teacher([mean, mean], sigma)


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
    inner = u[:, 0].abs() < 0.999  # atanh amplifies the round-off of a(u) at the very edges
    th.testing.assert_close(logp[inner], direct[inner], rtol=1e-4, atol=1e-4)  # float32


#: Teacher means (ratios) of the KL-optimality test: edges, near-edges, interior.
MUS = [0.0, 0.005, 0.01, 0.5, 0.73, 0.99, 1.0]


@pytest.mark.parametrize(("sigma", "kind"), [(0.1, "variance"), (0.2, "variance"), (0.1, "sd")])
def test_the_kl_optimal_squashed_actor_acts_the_teacher_mean(sigma: float, kind: str) -> None:
    """min over SB3's squashed diagonal Gaussians (mean, log_std in pre-squash space) of
    KL(pi || pi_TC), by Adam on a sample average (1024 antithetic normals scaled to variance 1,
    so that its optimum is the true one; SB3's actor density):
    the deterministic action tanh(mean) is within 0.01 of mu for mu in [0.01, 0.99], >= 0.98
    for mu = 1 and <= 0.02 for mu = 0; the optimal spread is the teacher's own."""
    d = len(MUS)
    teacher = _constant_teacher(MUS, sigma, kind)
    half = th.randn(512, d, generator=th.Generator().manual_seed(0))
    eps = th.cat([half, -half])
    eps = eps / eps.pow(2).mean(0).sqrt()  # mean 0 and variance 1 exactly
    obs = th.zeros((len(eps), 2))
    dist = SquashedDiagGaussianDistribution(d)
    mean = th.zeros(d, requires_grad=True)
    log_std = th.zeros(d, requires_grad=True)
    optimizer = th.optim.Adam([mean, log_std], lr=0.05)
    scheduler = th.optim.lr_scheduler.CosineAnnealingLR(optimizer, 600)
    for _ in range(600):
        x = mean + log_std.exp() * eps
        u = th.tanh(x)
        log_pi = dist.proba_distribution(mean.expand_as(x), log_std.expand_as(x)).log_prob(u, x)
        kl = (log_pi - teacher.log_prob_squashed(obs, u)).mean()
        optimizer.zero_grad()
        kl.backward()
        optimizer.step()
        scheduler.step()
    action = ((th.tanh(mean) + 1) / 2).detach().numpy()
    mus = np.array(MUS)
    inside = (mus >= 0.01) & (mus <= 0.99)
    np.testing.assert_allclose(action[inside], mus[inside], atol=0.01)
    assert action[mus == 1.0][0] >= 0.98 and action[mus == 0.0][0] <= 0.02
    np.testing.assert_allclose(log_std.exp().detach(), teacher.x_std, rtol=0.02)


@pytest.mark.parametrize(("kind", "sigma"), [("variance", 1e-4), ("sd", 0.01)])
def test_sigma_is_the_ratio_spread_at_the_box_centre(kind: str, sigma: float) -> None:
    """The stated meaning: sigma is the ratio's variance (``sd``: its SD) at mu = 0.5 to first
    order; at mu = 0.73 the SD is 4 mu (1 - mu) times the centre's (same pre-squash spread)."""
    teacher = _constant_teacher([0.5, 0.73], sigma, kind)
    th.manual_seed(0)
    ratios = (teacher.sample_squashed(th.zeros((200_000, 2))) + 1) / 2
    np.testing.assert_allclose(ratios.std(0), [0.01, 4 * 0.73 * 0.27 * 0.01], rtol=0.02)
    np.testing.assert_allclose(ratios.mean(0), [0.5, 0.73], atol=1e-3)


def test_sigma_0_2_is_nearly_flat_and_0_02_is_not() -> None:
    """At mu = 0.5 the teacher's ratio density (integrating to 1) is within a total-variation
    distance of 0.06 of the uniform one for sigma = 0.2 (the paper's "nearly flat"), not for a
    tight sigma = 0.02."""
    a = th.linspace(1e-6, 1 - 1e-6, 200_001).reshape(-1, 1)
    obs = th.zeros((len(a), 2))

    def distance_from_uniform(sigma: float) -> float:
        density = th.exp(_constant_teacher([0.5], sigma).log_prob(obs, a))
        assert float(th.trapezoid(density, a[:, 0])) == pytest.approx(1.0, abs=1e-3)
        return float(0.5 * th.trapezoid((density - 1).abs(), a[:, 0]))

    assert distance_from_uniform(0.2) < 0.06
    assert distance_from_uniform(0.02) > 0.4


def test_the_teacher_lives_in_the_policy_and_travels_with_the_model(tmp_path) -> None:
    """One teacher, the policy's submodule: not in any optimiser, frozen by learning, saved in
    the policy's state_dict (no second copy in model.zip) with sigma in its keywords."""
    given = _teacher(0.05, mean=0.3)
    model = TransRL("MlpPolicy", ZeroRewardEnv(), teacher=given, alpha=0.2, seed=2, **SMALL)
    assert isinstance(model.policy, TransRLPolicy)
    assert model.teacher is model.policy.teacher and model.teacher is not given
    mine = {id(p) for p in model.teacher.parameters()}
    optimised = {id(p) for optimizer in (model.actor.optimizer, model.critic.optimizer)
                 for group in optimizer.param_groups for p in group["params"]}
    assert mine and not mine & optimised
    obs = th.rand((10, 2), generator=th.Generator().manual_seed(0))
    before = model.teacher.mean(obs)
    th.testing.assert_close(before, given.mean(obs))
    model.learn(50)
    th.testing.assert_close(model.teacher.mean(obs), before)
    model.save(tmp_path / "model.zip")
    with zipfile.ZipFile(tmp_path / "model.zip") as archive:
        names = archive.namelist()
        policy = th.load(io.BytesIO(archive.read("policy.pth")), weights_only=True)
    assert not [name for name in names if "teacher" in name]
    assert {k for k in policy if k.startswith("teacher.")} == {f"teacher.{k}"
                                                              for k in given.state_dict()}
    loaded = TransRL.load(tmp_path / "model.zip", device="cpu")
    assert (loaded.teacher.sigma, loaded.teacher.sigma_kind) == (0.05, "variance")
    th.testing.assert_close(loaded.teacher.mean(obs), before)


def test_transrl_starts_from_the_actor_and_critics_of_sac() -> None:
    """Building the teacher draws no random numbers: same seed, same initial networks."""
    sac = SAC("MlpPolicy", ZeroRewardEnv(), seed=4, **SMALL)
    trl = TransRL("MlpPolicy", ZeroRewardEnv(), teacher=_teacher(0.1), seed=4, **SMALL)
    ours = trl.policy.state_dict()
    for name, value in sac.policy.state_dict().items():
        assert th.equal(value, ours[name]), name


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
    assert loaded.teacher.sigma == pytest.approx(0.05)
    th.testing.assert_close(loaded.teacher.x_std, model.teacher.x_std)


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
