"""TransRL: soft actor-critic regularised towards a physics-model teacher.

Ke, Zou, Liu & Qian, "Real-time system optimal traffic routing under uncertainties — can
physics models boost reinforcement learning?" (section "Training of TransRL"). The objective of
SAC, ``E[sum r + alpha H(pi)]``, becomes ``E[sum r - alpha KL(pi || pi_TC)]`` with the teacher
``pi_TC(.|s) = N(mu(s), Sigma)``, here a Gaussian in the actor's pre-squash space so that the
KL-optimal squashed actor acts mu(s) (:class:`~.policies.GaussianTeacher`). The teacher is a
submodule of the policy (:class:`~.policies.TransRLPolicy`), saved and loaded with it. With a
flat teacher (log pi_TC = 0) every loss and gradient is SAC's (the paper's Theorem 1).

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

from transrl_sumo.rl import fallback
from transrl_sumo.rl.nstep import intermediate_soft_values
from transrl_sumo.rl.transrl.policies import (
    FlatTeacher,
    GaussianTeacher,
    MlpPolicy,
    TransRLPolicy,
)

#: The KL temperature unless told otherwise (the one default of alpha in the package). Chosen on
#: training seeds (0, 100, 200; 60 episodes, two-route, beta 0.1) scored on validation demand
#: seeds 500-519, never evaluation seeds (``benchmarks/sweep_off_policy.py --alphas``, README
#: "Hyperparameters"): 0.1 let the critic's noise pull the actor far from its teacher.
DEFAULT_ALPHA = 0.3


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
    policy: TransRLPolicy

    def __init__(self, policy: Any, env: Any, teacher: GaussianTeacher | None = None,
                 alpha: float | str = DEFAULT_ALPHA, target_kl: float | None = None,
                 **kwargs: Any) -> None:
        # the teacher becomes part of the policy: its sigma, sigma_kind and net_arch are policy
        # keywords, its weights are copied into policy.teacher once (_setup_model) and then
        # live only there (saved and loaded with the policy)
        self._teacher_init = teacher
        if teacher is not None:
            kwargs["policy_kwargs"] = {**(kwargs.get("policy_kwargs") or {}),
                                       **teacher.policy_kwargs()}
        self.target_kl = target_kl
        #: warm-up actions (steps before ``learning_starts``): SB3's uniform draws, or
        #: "actor": the current actor's samples (set by a warm start, rl/warm_start.py)
        self.warmup_actions = "uniform"
        kwargs.pop("ent_coef", None)
        super().__init__(policy, env, ent_coef=alpha, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        if not isinstance(self.policy, TransRLPolicy):
            raise TypeError(f"TransRL needs a TransRLPolicy, got {type(self.policy).__name__}")
        if self.target_kl is None:
            d = int(np.prod(self.action_space.shape))
            self.target_kl = d * (1.0 + math.log(2.0))
        if getattr(self, "_teacher_init", None) is not None:
            self.policy.teacher.load_state_dict(self._teacher_init.state_dict())
        self._teacher_init = None

    @property
    def teacher(self) -> GaussianTeacher | FlatTeacher:
        """pi_TC: the policy's submodule (frozen)."""
        return self.policy.teacher

    def _sample_action(self, learning_starts: int, action_noise: Any = None,
                       n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        if self.warmup_actions == "actor":
            # warm-started: the warm-up (steps before learning_starts, no gradient step yet)
            # samples the actor, i.e. the teacher's mean with the stated initial spread, instead
            # of the uniform box; learning_starts only decides that choice here
            learning_starts = 0
        actions, buffer_actions = super()._sample_action(learning_starts, action_noise, n_envs)
        # the safety fallback, when on: the teacher's action outside its trust region
        return fallback.override(self, actions, buffer_actions)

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
                # n-step (nstep.py): r = sum_k gamma^k r_t+k, s' = s_t+m, discounts = gamma^m,
                # plus -alpha sum_{0<k<m} gamma^k KL(pi || pi_TC)(s_t+k) (zero when n = 1)
                target_q_values = (replay_data.rewards
                                   + (1 - replay_data.dones) * discounts * next_q_values
                                   + alpha * intermediate_soft_values(
                                       self.actor, self.teacher, replay_data))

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
        # the teacher is saved inside the policy's state_dict and keywords
        return [*super()._excluded_save_params(), "_teacher_init"]
