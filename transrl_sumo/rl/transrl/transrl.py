"""TransRL: soft actor-critic regularised towards a physics-model teacher.

Ke, Zou, Liu & Qian, "Real-time system optimal traffic routing under uncertainties — can
physics models boost reinforcement learning?" (section "Training of TransRL"). The objective of
SAC, ``E[sum r + alpha H(pi)]``, becomes ``E[sum r - alpha KL(pi || pi_TC)]`` with the teacher
``pi_TC(.|s) = N(mu(s), Sigma)`` (:class:`~.policies.GaussianTeacher`). With a flat teacher
(log pi_TC = 0) every loss and gradient is SAC's (the paper's Theorem 1).

Temperature alpha: fixed (``alpha=0.1``) or ``alpha="auto"``, tuned by dual descent on the
constraint ``KL(pi || pi_TC) <= target_kl``. The default target, ``d (1 + ln 2)`` for d action
dimensions, is SAC's entropy target ``-d`` rewritten for a uniform teacher on the [-1, 1]^d
squashed box (log pi_TC = -d ln 2): ``-log pi >= -d  <=>  KL <= d + d ln 2``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as F

from transrl_sumo.rl.transrl.policies import FlatTeacher, GaussianTeacher, MlpPolicy

#: The KL temperature unless told otherwise (the one default of alpha in the package).
DEFAULT_ALPHA = 0.1


class TransRL(SAC):
    """SAC with ``-alpha KL(pi || pi_TC)`` in place of the entropy bonus.

    Args:
        policy: policy class or name (``"MlpPolicy"``), as for SAC.
        env: the environment.
        teacher: the Gaussian teacher (frozen during training); None = flat teacher (= SAC).
        alpha: KL temperature, a float or ``"auto"`` (see module docstring).
        target_kl: the KL target of ``alpha="auto"`` (default ``d (1 + ln 2)``).
        **kwargs: every other SAC keyword (learning_rate, buffer_size, batch_size, tau, gamma,
            train_freq, gradient_steps, learning_starts, policy_kwargs, seed, ...).
    """

    policy_aliases = {"MlpPolicy": MlpPolicy}

    def __init__(self, policy: Any, env: Any, teacher: GaussianTeacher | None = None,
                 alpha: float | str = DEFAULT_ALPHA, target_kl: float | None = None,
                 **kwargs: Any) -> None:
        self._teacher_init = teacher
        self.teacher_config = None if teacher is None else {
            "obs_dim": teacher.obs_dim, "action_low": teacher.low.cpu().numpy().tolist(),
            "action_high": teacher.high.cpu().numpy().tolist(),
            "sigma": float(teacher.sigma), "net_arch": list(teacher.net_arch)}
        self.target_kl = target_kl
        kwargs.pop("ent_coef", None)
        super().__init__(policy, env, ent_coef=alpha, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.target_kl is None:
            d = int(np.prod(self.action_space.shape))
            self.target_kl = d * (1.0 + math.log(2.0))
        if self.teacher_config is not None:
            config = dict(self.teacher_config)
            teacher = GaussianTeacher(
                obs_dim=config["obs_dim"], action_low=np.array(config["action_low"]),
                action_high=np.array(config["action_high"]), sigma=config["sigma"],
                net_arch=tuple(config["net_arch"])).to(self.device)
            if getattr(self, "_teacher_init", None) is not None:
                teacher.load_state_dict(self._teacher_init.state_dict())
            self.teacher: GaussianTeacher | FlatTeacher = teacher
        else:
            self.teacher = FlatTeacher().to(self.device)
        self.teacher.requires_grad_(False)
        self._teacher_init = None

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers += [self.ent_coef_optimizer]
        self._update_learning_rate(optimizers)

        alpha_losses, alphas, kls, teacher_logps = [], [], [], []
        actor_losses, critic_losses = [], []
        for gradient_step in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
            if self.use_sde:
                self.actor.reset_noise()

            # a = f_phi(eps; s), reparameterised; log pi(a|s) over the squashed action
            actions_pi, log_prob = self.actor.action_log_prob(replay_data.observations)
            log_prob = log_prob.reshape(-1, 1)
            # log pi_TC(a|s) over the same squashed variable (policies.py)
            teacher_logp = self.teacher.log_prob_squashed(
                replay_data.observations, actions_pi).reshape(-1, 1)
            # single-sample estimate of KL(pi || pi_TC) at s
            kl = log_prob - teacher_logp

            alpha_loss = None
            if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                alpha = th.exp(self.log_ent_coef.detach())
                # dual descent on KL <= target_kl: alpha grows while the KL is above target
                alpha_loss = -(self.log_ent_coef * (kl - self.target_kl).detach()).mean()
                alpha_losses.append(alpha_loss.item())
            else:
                alpha = self.ent_coef_tensor
            alphas.append(alpha.item())
            kls.append(kl.mean().item())
            teacher_logps.append(teacher_logp.mean().item())
            if alpha_loss is not None and self.ent_coef_optimizer is not None:
                self.ent_coef_optimizer.zero_grad()
                alpha_loss.backward()
                self.ent_coef_optimizer.step()

            with th.no_grad():
                # a' ~ pi(.|s')
                next_actions, next_log_prob = self.actor.action_log_prob(
                    replay_data.next_observations)
                next_log_prob = next_log_prob.reshape(-1, 1)
                next_teacher_logp = self.teacher.log_prob_squashed(
                    replay_data.next_observations, next_actions).reshape(-1, 1)
                # clipped double Q on the target networks: min_i Qbar_i(s', a')
                next_q_values = th.cat(self.critic_target(replay_data.next_observations,
                                                          next_actions), dim=1)
                next_q_values, _ = th.min(next_q_values, dim=1, keepdim=True)
                # y = r + gamma (min_i Qbar_i(s', a') + alpha (log pi_TC(a'|s') - log pi(a'|s')))
                next_q_values = next_q_values + alpha * (next_teacher_logp - next_log_prob)
                target_q_values = (replay_data.rewards
                                   + (1 - replay_data.dones) * discounts * next_q_values)

            current_q_values = self.critic(replay_data.observations, replay_data.actions)
            critic_loss = 0.5 * sum(F.mse_loss(q, target_q_values) for q in current_q_values)
            assert isinstance(critic_loss, th.Tensor)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            # actor: E[alpha log pi(a|s) - alpha log pi_TC(a|s) - min_i Q_i(s, a)]
            q_values_pi = th.cat(self.critic(replay_data.observations, actions_pi), dim=1)
            min_qf_pi, _ = th.min(q_values_pi, dim=1, keepdim=True)
            actor_loss = (alpha * (log_prob - teacher_logp) - min_qf_pi).mean()
            actor_losses.append(actor_loss.item())
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()

            # target networks by Polyak averaging
            if gradient_step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/alpha", np.mean(alphas))
        self.logger.record("train/ent_coef", np.mean(alphas))
        self.logger.record("train/kl", np.mean(kls))
        self.logger.record("train/teacher_logp", np.mean(teacher_logps))
        self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        if alpha_losses:
            self.logger.record("train/alpha_loss", np.mean(alpha_losses))

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "teacher", "_teacher_init"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return [*state_dicts, "teacher"], variables
