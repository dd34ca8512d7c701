"""n-step soft critic targets, up to Monte-Carlo over the episode.

SAC's soft Q-function (and TransRL's, with the KL to the teacher in place of the entropy) is

    Q(s_t, a_t) = r_t + gamma E[V(s_t+1)],
    V(s) = E_a~pi[Q(s, a)] - alpha KL(pi(.|s) || pi_TC(.|s)),

so unrolling it over the n stored steps t .. t+n-1 of one episode gives the target

    y = sum_{k<n} gamma^k r_t+k                                  (stored rewards)
        - alpha sum_{1<=k<n} gamma^k KL(pi(.|s_t+k) || pi_TC(.|s_t+k))   (intermediate soft terms)
        + gamma^n (1 - done) [min_i Qbar_i(s_t+n, a') - alpha KL_est(s_t+n)],   a' ~ pi(.|s_t+n).

The window stops at the first episode end inside it (then no bootstrap term: the episode's
return up to its end is all there is) or at the newest stored transition (then it bootstraps
from there). With ``n_steps`` >= the episode length the target is Monte-Carlo: the soft return
of the rest of the episode.

**The intermediate soft terms are kept** (SB3's own ``NStepReplayBuffer`` drops them): without
them the critic would value the rest of the episode by its reward alone, and the KL
regularisation (TransRL's whole point) would act on the current state only. Each is a
one-sample estimate ``log pi(a|s) - log pi_TC(a|s)`` with a *fresh* action ``a ~ pi(.|s)`` of
the current policy: the KL is a property of the state and the current policy, not of the
action once taken there. (The stored rewards are those of the behaviour policy's actions, as in
every uncorrected n-step return: the price of the faster propagation of rewards.)

:class:`SoftNStepReplayBuffer` returns, besides SB3's n-step fields (``rewards`` = the
discounted sum, ``discounts`` = gamma^(steps in the window), ``next_observations`` and
``dones`` at the window's end), the observations s_t+1 .. s_t+n-1 and their weights gamma^k
(0 outside the window); :func:`intermediate_soft_values` turns them into the soft terms.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from stable_baselines3.common.buffers import NStepReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize


class SoftNStepSamples(NamedTuple):
    """A batch of n-step transitions (the fields of SB3's ``ReplayBufferSamples`` first)."""

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor  # s_t+m, m = steps in the window
    dones: th.Tensor  # 1: the window ends with the episode (no bootstrap)
    rewards: th.Tensor  # sum_{k<m} gamma^k r_t+k, shape (batch, 1)
    discounts: th.Tensor  # gamma^m, shape (batch, 1)
    intermediate_observations: th.Tensor  # s_t+1 .. s_t+n-1, shape (batch, n-1, *obs)
    intermediate_discounts: th.Tensor  # gamma^k for k < m, else 0; shape (batch, n-1)


class SoftNStepReplayBuffer(NStepReplayBuffer):
    """SB3's n-step replay buffer, also returning the intermediate states of each window.

    Sampling draws the same random numbers as SB3's ``NStepReplayBuffer`` (batch indices, then
    worker indices from numpy's global generator), so a checkpointed run resumes exactly.
    """

    def _get_samples(self, batch_inds: np.ndarray,
                     env: VecNormalize | None = None) -> SoftNStepSamples:  # type: ignore[override]
        env_indices = np.random.randint(0, self.n_envs, size=batch_inds.shape)
        # the newest transition ends every window through it (the slot after it is stale or
        # empty): mark it truncated while sampling, as SB3 does
        newest = self.pos - 1
        saved = self.timeouts[newest].copy()
        self.timeouts[newest] = np.logical_or(saved, np.logical_not(self.dones[newest]))
        try:
            window = nstep_window(self.dones, self.timeouts, batch_inds, env_indices,
                                  self.n_steps, self.gamma)
        finally:
            self.timeouts[newest] = saved
        steps = (batch_inds[:, None] + np.arange(self.n_steps)[None, :]) % self.buffer_size
        rewards = self._normalize_reward(self.rewards[steps, env_indices[:, None]], env)
        returns = (rewards * window.weights).sum(axis=1, keepdims=True)
        last = steps[np.arange(len(batch_inds)), window.last]
        next_obs = self._normalize_obs(self.next_observations[last, env_indices], env)
        intermediate = self._normalize_obs(self.observations[steps[:, 1:], env_indices[:, None]],
                                           env)
        obs = self._normalize_obs(self.observations[batch_inds, env_indices], env)
        return SoftNStepSamples(
            observations=self.to_torch(obs),  # type: ignore[arg-type]
            actions=self.to_torch(self.actions[batch_inds, env_indices]),
            next_observations=self.to_torch(next_obs),  # type: ignore[arg-type]
            dones=self.to_torch(window.terminal[:, None]),
            rewards=self.to_torch(returns.astype(np.float32)),
            discounts=self.to_torch(window.bootstrap_discount[:, None]),
            intermediate_observations=self.to_torch(intermediate),  # type: ignore[arg-type]
            intermediate_discounts=self.to_torch(window.weights[:, 1:]),
        )


class Window(NamedTuple):
    """Where each sampled n-step window ends and how its terms are weighted."""

    last: np.ndarray  # (batch,) offset of the window's last step, in 0 .. n-1
    weights: np.ndarray  # (batch, n) gamma^k inside the window, 0 after it (float32)
    bootstrap_discount: np.ndarray  # (batch,) gamma^(last + 1) (float32)
    terminal: np.ndarray  # (batch,) 1.0 if the window ends with a termination (float32)


def nstep_window(dones: np.ndarray, timeouts: np.ndarray, batch_inds: np.ndarray,
                 env_indices: np.ndarray, n_steps: int, gamma: float) -> Window:
    """The n-step windows starting at ``(batch_inds, env_indices)`` of a circular buffer.

    ``dones[i, e]`` marks the end of an episode (terminated or truncated) at slot i of worker
    e, ``timeouts[i, e]`` a truncation (the episode would have gone on: bootstrap there). A
    window runs from its first slot up to and including the first end within n slots.
    """
    size = dones.shape[0]
    steps = (batch_inds[:, None] + np.arange(n_steps)[None, :]) % size
    ends = np.logical_or(dones[steps, env_indices[:, None]],
                         timeouts[steps, env_indices[:, None]])
    last = np.where(ends.any(axis=1), ends.argmax(axis=1), n_steps - 1)
    inside = np.arange(n_steps)[None, :] <= last[:, None]
    powers = np.asarray(gamma, dtype=np.float32) ** np.arange(n_steps, dtype=np.float32)
    end_slots = steps[np.arange(len(batch_inds)), last]
    terminal = (dones[end_slots, env_indices].astype(bool)
                & ~timeouts[end_slots, env_indices].astype(bool))
    return Window(last=last, weights=(powers[None, :] * inside).astype(np.float32),
                  bootstrap_discount=(np.float32(gamma) ** (last + 1)).astype(np.float32),
                  terminal=terminal.astype(np.float32))


def intermediate_soft_values(actor: Any, teacher: Any, samples: Any) -> th.Tensor:
    """``sum_{1<=k<m} gamma^k (log pi_TC(a_k|s_t+k) - log pi(a_k|s_t+k))``, a_k ~ pi(.|s_t+k):
    minus the discounted KL of the intermediate steps (one fresh sample each), shape (batch, 1).

    Zero (and no random numbers drawn) for 1-step samples or samples without intermediate
    states (SB3's own buffers), so TransRL with a flat teacher and n = 1 stays exactly SAC.
    """
    weights = getattr(samples, "intermediate_discounts", None)
    rewards = samples.rewards
    if weights is None or weights.shape[1] == 0:
        return th.zeros_like(rewards)
    batch, inner = weights.shape
    states = samples.intermediate_observations.reshape(batch * inner,
                                                       *samples.observations.shape[1:])
    actions, log_prob = actor.action_log_prob(states)
    teacher_logp = teacher.log_prob_squashed(states, actions)
    soft = teacher_logp.reshape(batch, inner) - log_prob.reshape(batch, inner)
    # slots after the window may hold another episode's (or no) state: weight exactly 0
    soft = th.where(weights > 0, weights * soft, th.zeros_like(soft))
    return soft.sum(dim=1, keepdim=True)
