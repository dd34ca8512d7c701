"""Policies of TransRL: SB3's SAC actor-critic with the teacher inside it (sb3-contrib style).

**The teacher is a Gaussian in the actor's pre-squash space.** SB3's SAC actor draws
``x ~ N(m(s), diag(s(s)^2))``, squashes ``u = tanh(x)`` in [-1, 1] and the environment receives
``a = low + (u + 1) (high - low) / 2``; its deterministic action is ``tanh(m(s))``. The teacher
is the same kind of object::

    pi_TC(.|s):  x ~ N(m_TC(s), diag(s_TC^2)),   m_TC(s) = atanh(2 clip(mu01(s), e, 1 - e) - 1)

with ``mu01`` the imitated model action ``mu(s)`` rescaled to [0, 1] per dimension and
``e`` = :data:`MEAN_EDGE` (0.002: a model ratio of exactly 0 or 1 has no finite preimage).
Both are diagonal Gaussians in x, so ``KL(pi || pi_TC)`` over the squashed action equals the
KL between the two Gaussians in x and is 0 exactly when the actor *is* the teacher: the
KL-optimal actor's deterministic action is ``clip(mu(s), e, 1 - e)``, i.e. ``mu(s)`` itself for
``mu01`` in [e, 1 - e], 0.998 for a ratio of 1 and 0.002 for a ratio of 0. (A Gaussian in
action units cut off at the box, the earlier teacher, pulled the best-fitting squashed actor
inwards: 0.80 for mu = 1.)

**Sigma.** The paper writes ``pi_TC = N(mu(s), Sigma)``, ``Sigma = diag(sigma)``, sigma on the
covariance diagonal in ratio units. Here ``sigma`` keeps that meaning *at the box centre*: the
x-space standard deviation is the same at every mean and chosen so that, to first order (delta
method at ``mu01 = 0.5``, where ``da/dx = (high - low) / 2``), the ratio has variance sigma::

    s_TC = 2 sqrt(sigma) / (high - low)          (sigma_kind="variance", the default)
    s_TC = 2 sigma / (high - low)                (sigma_kind="sd": sigma is the ratio's SD)

Away from the centre the ratio's spread shrinks like the actor's does: its SD is about
``4 mu01 (1 - mu01) sqrt(sigma)`` (high - low = 1), e.g. sigma = 0.1 gives 0.24 at 0.5, 0.22
at 0.73, 0.15 at 0.9 and 0.03 at 0.99 (exact values, sampled). sigma = 0.2 gives
``s_TC = 0.894``, about the SD (pi / (2 sqrt 3) = 0.907) of ``atanh(2U - 1)`` for a uniform
ratio U: at mu = 0.5 the teacher's ratio density is within a total-variation distance of 0.05
of the uniform one (SD 0.298 against 0.289), "nearly flat" as in the paper. The delta method
*at the mean* instead (``s_TC = sqrt(sigma) / (2 mu01 (1 - mu01))``) was rejected: it makes the
teacher very wide exactly where the model is surest (``s_TC = 79`` at ``mu01 = 0.998``, half of
its mass on the wrong side of the box).

**Where the teacher lives.** :class:`TransRLPolicy` (a SAC policy) builds the teacher as its
submodule ``teacher`` from its constructor keywords ``teacher_sigma``, ``sigma_kind``,
``teacher_net_arch`` and ``teacher_inputs`` (saved in ``model.zip`` with the other policy
keywords), and the teacher's weights and input standardisation are part of the policy's
``state_dict``: ``model.save`` / ``load`` carry both, and nothing else stores the teacher.
``teacher_sigma=None`` gives the flat teacher (TransRL = SAC).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.sac.policies import SACPolicy
from torch import nn

__all__ = ["MEAN_EDGE", "SIGMA_KINDS", "FlatTeacher", "GaussianTeacher", "MlpPolicy",
           "TransRLPolicy", "teacher_x_std"]

#: Teacher means are clipped to [MEAN_EDGE, 1 - MEAN_EDGE] of the box before ``atanh``.
MEAN_EDGE = 0.002
#: Readings of sigma: a variance (the paper's Sigma = diag(sigma)) or a standard deviation.
SIGMA_KINDS = ("variance", "sd")
#: SB3's squashing constants (``TanhBijector``, ``SquashedDiagGaussianDistribution``): the same
#: numbers here keep log pi - log pi_TC free of any Jacobian mismatch.
_JACOBIAN_EPS = 1e-6


def teacher_x_std(sigma: float, sigma_kind: str, action_low: np.ndarray,
                  action_high: np.ndarray) -> np.ndarray:
    """The teacher's pre-squash standard deviation per action dimension (module docstring).

    Raises:
        ValueError: for sigma <= 0 or an unknown ``sigma_kind``.
    """
    if not sigma > 0:
        raise ValueError(f"sigma must be positive, got {sigma}")
    if sigma_kind not in SIGMA_KINDS:
        raise ValueError(f"sigma_kind must be one of {', '.join(SIGMA_KINDS)}, got {sigma_kind!r}")
    ratio_sd = math.sqrt(sigma) if sigma_kind == "variance" else float(sigma)
    width = np.asarray(action_high, dtype=float) - np.asarray(action_low, dtype=float)
    return 2.0 * ratio_sd / width


def _atanh(u: th.Tensor) -> th.Tensor:
    """SB3's ``TanhBijector.inverse``: atanh of u clamped one float eps inside (-1, 1)."""
    eps = th.finfo(u.dtype).eps
    return th.atanh(u.clamp(min=-1.0 + eps, max=1.0 - eps))


class GaussianTeacher(nn.Module):
    """``pi_TC(.|s)``: a diagonal Gaussian in the actor's pre-squash space (module docstring).

    ``mu(s) = low + (high - low) sigmoid(z(s))`` with ``z`` a ReLU MLP of the observation
    features ``inputs`` (all by default), standardised by ``input_shift`` / ``input_scale``
    (set when fitting: :func:`transrl_sumo.rl.teacher.fit_teacher`). Since
    ``atanh(2 sigmoid(z) - 1) = z / 2``, the pre-squash mean is ``m_TC = z / 2`` clipped to
    ``+-atanh(1 - 2 e)``.

    Args:
        obs_dim: observation size.
        action_low, action_high: bounds of the environment's action Box.
        sigma: the unreliability parameter; sigma_kind: ``"variance"`` or ``"sd"``.
        net_arch: hidden layer sizes of ``z``.
        inputs: indices of the observation features ``z`` reads; None = all.

    State (``state_dict``): ``z``'s weights and the input standardisation; the box, the spread
    and the inputs follow from the constructor arguments.
    """

    def __init__(self, obs_dim: int, action_low: np.ndarray, action_high: np.ndarray,
                 sigma: float, sigma_kind: str = "variance",
                 net_arch: tuple[int, ...] = (64, 64),
                 inputs: tuple[int, ...] | None = None) -> None:
        super().__init__()
        x_std = teacher_x_std(sigma, sigma_kind, action_low, action_high)
        index = tuple(range(obs_dim)) if inputs is None else tuple(int(i) for i in inputs)
        if not index or not all(0 <= i < obs_dim for i in index):
            raise ValueError(f"inputs must be indices in [0, {obs_dim}), got {inputs!r}")
        layers: list[nn.Module] = []
        size = len(index)
        for width in net_arch:
            layers += [nn.Linear(size, width), nn.ReLU()]
            size = width
        layers.append(nn.Linear(size, len(action_low)))
        self.mu_net = nn.Sequential(*layers)
        as_tensor = lambda v: th.as_tensor(np.asarray(v, dtype=np.float32))  # noqa: E731
        self.register_buffer("low", as_tensor(action_low), persistent=False)
        self.register_buffer("high", as_tensor(action_high), persistent=False)
        self.register_buffer("x_std", as_tensor(x_std), persistent=False)
        self.register_buffer("input_index", th.as_tensor(index, dtype=th.long), persistent=False)
        self.register_buffer("input_shift", th.zeros(len(index)))
        self.register_buffer("input_scale", th.ones(len(index)))
        self.obs_dim = obs_dim
        self.sigma = float(sigma)
        self.sigma_kind = sigma_kind
        self.net_arch = tuple(net_arch)
        self.inputs = None if inputs is None else index
        self.x_limit = math.atanh(1.0 - 2.0 * MEAN_EDGE)

    def policy_kwargs(self) -> dict[str, Any]:
        """The :class:`TransRLPolicy` keywords that build a teacher like this one."""
        return {"teacher_sigma": self.sigma, "sigma_kind": self.sigma_kind,
                "teacher_net_arch": list(self.net_arch),
                "teacher_inputs": None if self.inputs is None else list(self.inputs)}

    def logit(self, obs: th.Tensor) -> th.Tensor:
        """z(s): the logit of mu01(s) (= 2 x the unclipped pre-squash mean)."""
        features = obs.index_select(-1, self.input_index)
        return self.mu_net((features - self.input_shift) / self.input_scale)

    def mean(self, obs: th.Tensor) -> th.Tensor:
        """mu(s) in environment action units."""
        return self.low + (self.high - self.low) * th.sigmoid(self.logit(obs))

    def x_mean(self, obs: th.Tensor) -> th.Tensor:
        """m_TC(s) = atanh(2 clip(mu01(s), e, 1 - e) - 1), pre-squash units."""
        return (self.logit(obs) / 2).clamp(-self.x_limit, self.x_limit)

    def action(self, obs: th.Tensor) -> th.Tensor:
        """The teacher's deterministic action ``low + (tanh(m_TC) + 1)(high - low) / 2``, i.e.
        mu(s) clipped to [e, 1 - e] of the box (action units)."""
        return self.low + (th.tanh(self.x_mean(obs)) + 1.0) * (self.high - self.low) / 2

    def log_prob_squashed(self, obs: th.Tensor, squashed: th.Tensor) -> th.Tensor:
        """log pi_TC(u|s) over SB3's squashed action u in [-1, 1] (Jacobian of tanh included,
        with SB3's constants); shape (batch,)."""
        x = _atanh(squashed)
        z = (x - self.x_mean(obs)) / self.x_std
        gaussian = (-0.5 * z**2 - th.log(self.x_std) - 0.5 * math.log(2 * math.pi)).sum(-1)
        return gaussian - th.log(1.0 - squashed**2 + _JACOBIAN_EPS).sum(-1)

    def log_prob(self, obs: th.Tensor, action: th.Tensor) -> th.Tensor:
        """log pi_TC(a|s) for an action in environment units (density over a)."""
        half = (self.high - self.low) / 2
        squashed = (action - self.low) / half - 1.0
        return self.log_prob_squashed(obs, squashed) - th.log(half).sum()

    def sample_squashed(self, obs: th.Tensor, x_noise: float | None = None) -> th.Tensor:
        """u = tanh(m_TC(s) + std * eps) with std = ``x_noise`` (pre-squash units) or, if None,
        the teacher's own spread; draws from torch's global generator."""
        x_mean = self.x_mean(obs)
        std = self.x_std if x_noise is None else th.full_like(x_mean, float(x_noise))
        return th.tanh(x_mean + std * th.randn_like(x_mean))


class FlatTeacher(nn.Module):
    """An improper flat teacher (log density 0 everywhere): TransRL with it *is* SAC."""

    def log_prob_squashed(self, obs: th.Tensor, squashed: th.Tensor) -> th.Tensor:
        return th.zeros(squashed.shape[0], device=squashed.device)


class TransRLPolicy(SACPolicy):
    """SB3's SAC policy plus the teacher as the submodule ``teacher``.

    Args:
        teacher_sigma: the teacher's sigma; None = the flat teacher (no parameters: every
            gradient is SAC's).
        sigma_kind: ``"variance"`` (paper) or ``"sd"``.
        teacher_net_arch: hidden sizes of the teacher's ``mu``; teacher_inputs: the
            observation features it reads (None: all).
        *args, **kwargs: those of :class:`~stable_baselines3.sac.policies.SACPolicy`.

    The teacher is built after the actor and the critics without consuming torch's random
    stream, so a TransRL policy starts from the same actor and critic weights as SAC with the
    same seed (the teacher's weights are loaded afterwards: :class:`~.transrl.TransRL`).
    """

    def __init__(self, *args: Any, teacher_sigma: float | None = None,
                 sigma_kind: str = "variance", teacher_net_arch: tuple[int, ...] = (64, 64),
                 teacher_inputs: tuple[int, ...] | None = None, **kwargs: Any) -> None:
        self._teacher_kwargs = {
            "teacher_sigma": teacher_sigma, "sigma_kind": sigma_kind,
            "teacher_net_arch": list(teacher_net_arch),
            "teacher_inputs": None if teacher_inputs is None else list(teacher_inputs)}
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        sigma = self._teacher_kwargs["teacher_sigma"]
        if sigma is None:
            self.teacher: GaussianTeacher | FlatTeacher = FlatTeacher()
        else:
            assert self.observation_space.shape is not None
            with th.random.fork_rng(devices=[]):
                self.teacher = GaussianTeacher(
                    int(np.prod(self.observation_space.shape)), self.action_space.low,
                    self.action_space.high, sigma=float(sigma),
                    sigma_kind=self._teacher_kwargs["sigma_kind"],
                    net_arch=tuple(self._teacher_kwargs["teacher_net_arch"]),
                    inputs=self._teacher_kwargs["teacher_inputs"])
        self.teacher.requires_grad_(False)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), **self._teacher_kwargs}


MlpPolicy = TransRLPolicy
