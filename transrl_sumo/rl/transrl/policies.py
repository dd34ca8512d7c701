"""Policies of TransRL: the SAC actor-critic (reused from SB3) and the Gaussian teacher.

The teacher is ``pi_TC(.|s) = N(mu(s), Sigma)``, ``Sigma = diag(sigma)``: sigma is the
*unreliability parameter*, written on the covariance diagonal as in the paper (so the standard
deviation is sqrt(sigma); sigma = 0.20 is nearly flat on a [0, 1] ratio and behaves like SAC).
``mu`` is a small MLP imitating the model-based policy (pre-DSO), in the environment's action
units (path-ratio sticks in [0, 1]).

SB3's SAC actor samples ``u = tanh(x)`` in [-1, 1] and reports ``log pi(u|s)`` (tanh correction
included); the environment receives ``a = low + (u + 1) (high - low) / 2``. For the KL term both
densities must be over the same variable, so the teacher is evaluated in u-space:
``log pi_TC(u|s) = log N(a(u); mu(s), Sigma) + sum_i log((high_i - low_i) / 2)``.
"""

from __future__ import annotations

import math

import numpy as np
import torch as th
from stable_baselines3.sac.policies import MlpPolicy
from torch import nn

__all__ = ["GaussianTeacher", "MlpPolicy"]


class GaussianTeacher(nn.Module):
    """``N(mu(s), sigma I)`` over the action box, with ``mu`` an MLP ending in a sigmoid.

    Args:
        obs_dim: observation size.
        action_low, action_high: bounds of the environment's action Box.
        sigma: variance on the covariance diagonal (the unreliability parameter).
        net_arch: hidden layer sizes of ``mu``.
    """

    def __init__(self, obs_dim: int, action_low: np.ndarray, action_high: np.ndarray,
                 sigma: float, net_arch: tuple[int, ...] = (64, 64)) -> None:
        super().__init__()
        if not sigma > 0:
            raise ValueError(f"sigma must be positive, got {sigma}")
        layers: list[nn.Module] = []
        size = obs_dim
        for width in net_arch:
            layers += [nn.Linear(size, width), nn.ReLU()]
            size = width
        layers.append(nn.Linear(size, len(action_low)))
        self.mu_net = nn.Sequential(*layers)
        self.register_buffer("low", th.as_tensor(np.asarray(action_low), dtype=th.float32))
        self.register_buffer("high", th.as_tensor(np.asarray(action_high), dtype=th.float32))
        self.register_buffer("sigma", th.tensor(float(sigma)))
        self.obs_dim = obs_dim
        self.net_arch = tuple(net_arch)

    def mean(self, obs: th.Tensor) -> th.Tensor:
        """mu(s) in environment action units."""
        return self.low + (self.high - self.low) * th.sigmoid(self.mu_net(obs))

    def log_prob(self, obs: th.Tensor, action: th.Tensor) -> th.Tensor:
        """log N(action; mu(s), sigma I), action in environment units; shape (batch,)."""
        d = action.shape[-1]
        diff = action - self.mean(obs)
        return (-0.5 * (diff**2).sum(-1) / self.sigma
                - 0.5 * d * th.log(2 * math.pi * self.sigma))

    def log_prob_squashed(self, obs: th.Tensor, squashed: th.Tensor) -> th.Tensor:
        """log pi_TC(u|s) for SB3's squashed action u in [-1, 1] (change of variables)."""
        half = (self.high - self.low) / 2
        action = self.low + (squashed + 1.0) * half
        return self.log_prob(obs, action) + th.log(half).sum()


class FlatTeacher(nn.Module):
    """An improper flat teacher (log density 0 everywhere): TransRL with it *is* SAC."""

    def log_prob_squashed(self, obs: th.Tensor, squashed: th.Tensor) -> th.Tensor:
        return th.zeros(squashed.shape[0], device=squashed.device)
