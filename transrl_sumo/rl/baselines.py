"""Hyperparameters and factories for SAC, PPO and TransRL (stable-baselines3).

**One learning problem for all three**: the same reward, gamma = 1 (the paper's reward
derivation needs it: the undiscounted return is TTT at interval resolution), the same networks.

**SAC is TransRL with a flat teacher** (``log pi_TC = 0``: the paper's Theorem 1, exactly SB3's
SAC for 1-step targets, tests/test_transrl.py), so SAC and TransRL share one implementation
and one hyperparameter set (:data:`OFF_POLICY`) and differ only in the teacher term: the
n-step soft targets (:mod:`transrl_sumo.rl.nstep`) carry the entropy of the intermediate steps
for SAC as they carry the KL for TransRL. SAC tunes its temperature by SB3's dual descent on
the entropy target ``-d`` (d action dimensions), **starting at 0.3** (:data:`SAC_INITIAL_ALPHA`,
TransRL's fixed alpha; SB3's default start of 1.0 weighed the entropy 3.3 times TransRL's KL at
the start of training). ``alpha="auto"`` for TransRL starts at 0.3 too.

**Sample efficiency.** Critic targets are n-step up to Monte-Carlo (``n_steps=None``: the
episode length, 12 on two-route and corridor, i.e. the whole rest of the episode, no
bootstrap). SB3 trains ``gradient_steps`` after every step of the vector env, i.e. every
``n_envs`` transitions, so ``gradient_steps = updates_per_transition x n_envs`` keeps the
update ratio fixed whatever the number of workers. How the values were chosen: README
("Hyperparameters").

**PPO's box.** SB3's Gaussian policy has mean 0 at initialisation and its actions are clipped
to the box: on the [0, 1] stick box its initial deterministic action was 0 (everyone on each
OD's last path). :class:`BoxCentredPolicy` maps the Gaussian sample z into the box,
``a = low + (high - low) (tanh(z) + 1) / 2``, and starts with mean exactly 0, so PPO's initial
deterministic policy is the box centre. The rollout buffer stores z, whose Gaussian log-density
PPO's ratio uses: the map is deterministic after sampling, so the ratio is unchanged by it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy

from transrl_sumo.rl.nstep import SoftNStepReplayBuffer
from transrl_sumo.rl.transrl import DEFAULT_ALPHA, GaussianTeacher, TransRL

#: SAC's initial entropy temperature (then tuned): TransRL's fixed alpha.
SAC_INITIAL_ALPHA = DEFAULT_ALPHA
#: The discount of every learner (the reward's derivation holds for gamma = 1 only).
GAMMA = 1.0


@dataclass(frozen=True)
class OffPolicyHyperparameters:
    """Shared by SAC and TransRL.

    Attributes:
        n_steps: steps per critic target; None = Monte-Carlo (the episode length).
        updates_per_transition: gradient steps per environment transition (all workers
            together); ``x n_envs`` must be a whole number.
    """

    learning_rate: float = 3e-4
    buffer_size: int = 100_000
    batch_size: int = 64
    tau: float = 0.005
    gamma: float = GAMMA
    n_steps: int | None = None
    updates_per_transition: float = 1.0
    learning_starts_episodes: int = 2
    net_arch: tuple[int, ...] = (64, 64)


@dataclass(frozen=True)
class PPOHyperparameters:
    """PPO: one rollout = ``episodes_per_update`` episodes per worker.

    ``log_std_init``: the log of the initial SD of the pre-map Gaussian z (SB3's default 0:
    SD 1, so the ratio ``(tanh(z) + 1) / 2`` has SD 0.31 around the box centre).
    ``learning_rate`` 1e-3 (SB3's default 3e-4) and ``log_std_init`` 0 were chosen on training
    seeds (``benchmarks/sweep_ppo.py``, README "Hyperparameters").
    """

    learning_rate: float = 1e-3
    episodes_per_update: int = 2
    batch_size: int = 24
    n_epochs: int = 10
    gamma: float = GAMMA
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    log_std_init: float = 0.0
    net_arch: tuple[int, ...] = (64, 64)


OFF_POLICY = OffPolicyHyperparameters()
PPO_DEFAULTS = PPOHyperparameters()


@dataclass(frozen=True)
class AlgorithmChoice:
    """Which learner and its specific settings."""

    algo: str  # "transrl" | "sac" | "ppo"
    #: TransRL KL temperature ("auto" allowed); SAC always tunes its entropy ("auto")
    alpha: float | str = DEFAULT_ALPHA
    off_policy: OffPolicyHyperparameters = field(default_factory=OffPolicyHyperparameters)
    ppo: PPOHyperparameters = field(default_factory=PPOHyperparameters)


class BoxCentredPolicy(ActorCriticPolicy):
    """PPO's Gaussian policy with its sample z mapped into the action box,
    ``a = low + (high - low) (tanh(z) + 1) / 2``, and an initial mean of exactly 0 (the
    action-mean layer starts at zero), so the initial deterministic action is the box centre.

    SB3 applies :meth:`unscale_action` to the sampled z before ``env.step`` and in
    ``predict`` whenever ``squash_output`` is set (which SB3 only allows with gSDE: set here
    after construction); the rollout buffer keeps z and its log-density.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs["squash_output"] = False  # SB3's constructor refuses True without gSDE
        super().__init__(*args, **kwargs)
        self._squash_output = True

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        with th.no_grad():  # mean(z) = 0 at initialisation: a = the box centre
            self.action_net.weight.zero_()
            self.action_net.bias.zero_()

    def unscale_action(self, scaled_action: np.ndarray) -> np.ndarray:
        """z (any real) -> a in [low, high]."""
        low, high = self.action_space.low, self.action_space.high  # type: ignore[attr-defined]
        return low + (high - low) * 0.5 * (np.tanh(scaled_action) + 1.0)

    def scale_action(self, action: np.ndarray) -> np.ndarray:
        """a in [low, high] -> z (the inverse map; the box's edges to +-atanh(1 - 1e-6))."""
        low, high = self.action_space.low, self.action_space.high  # type: ignore[attr-defined]
        u = np.clip(2.0 * (action - low) / (high - low) - 1.0, -1 + 1e-6, 1 - 1e-6)
        return np.arctanh(u)


ALGORITHMS = {"transrl": TransRL, "sac": TransRL, "ppo": PPO}


def gradient_steps(hp: OffPolicyHyperparameters, n_envs: int) -> int:
    """Gradient steps per vector-env step: ``updates_per_transition x n_envs``.

    Raises:
        ValueError: if that is not a whole number >= 1.
    """
    steps = hp.updates_per_transition * n_envs
    if steps < 1 or abs(steps - round(steps)) > 1e-9:
        raise ValueError(f"updates_per_transition x n_envs must be a whole number >= 1, got "
                         f"{hp.updates_per_transition} x {n_envs}")
    return int(round(steps))


def off_policy_kwargs(hp: OffPolicyHyperparameters, n_envs: int,
                      steps_per_episode: int) -> dict[str, Any]:
    """SB3 keywords of SAC / TransRL for these hyperparameters."""
    n_steps = steps_per_episode if hp.n_steps is None else hp.n_steps
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    return {"learning_rate": hp.learning_rate, "buffer_size": hp.buffer_size,
            "batch_size": hp.batch_size, "tau": hp.tau, "gamma": hp.gamma, "train_freq": 1,
            "gradient_steps": gradient_steps(hp, n_envs),
            "learning_starts": hp.learning_starts_episodes * steps_per_episode,
            "replay_buffer_class": SoftNStepReplayBuffer,
            "replay_buffer_kwargs": {"n_steps": n_steps, "gamma": hp.gamma},
            "policy_kwargs": {"net_arch": list(hp.net_arch)}}


def make_model(choice: AlgorithmChoice, env: Any, steps_per_episode: int, seed: int,
               teacher: GaussianTeacher | None = None, tensorboard_log: str | None = None,
               device: str = "cpu") -> Any:
    """Build a fresh SB3 model for ``env`` (a VecEnv)."""
    common: dict[str, Any] = {"seed": seed, "device": device, "verbose": 0,
                              "tensorboard_log": tensorboard_log}
    n_envs = getattr(env, "num_envs", 1)
    if choice.algo in ("sac", "transrl"):
        kwargs = off_policy_kwargs(choice.off_policy, n_envs, steps_per_episode)
        if choice.algo == "sac":
            # flat teacher: KL = log pi, so KL <= d is SAC's entropy target H >= -d
            d = int(np.prod(env.action_space.shape))
            return TransRL("MlpPolicy", env, teacher=None, alpha=f"auto_{SAC_INITIAL_ALPHA}",
                           target_kl=float(d), **kwargs, **common)
        if teacher is None:
            raise ValueError("TransRL needs a teacher")
        alpha = f"auto_{DEFAULT_ALPHA}" if choice.alpha == "auto" else choice.alpha
        return TransRL("MlpPolicy", env, teacher=teacher, alpha=alpha, **kwargs, **common)
    if choice.algo == "ppo":
        hp = choice.ppo
        n_steps = hp.episodes_per_update * steps_per_episode
        batch = min(hp.batch_size, n_steps * n_envs)
        return PPO(BoxCentredPolicy, env, learning_rate=hp.learning_rate, n_steps=n_steps,
                   batch_size=batch, n_epochs=hp.n_epochs, gamma=hp.gamma,
                   gae_lambda=hp.gae_lambda, clip_range=hp.clip_range, ent_coef=hp.ent_coef,
                   policy_kwargs={"net_arch": list(hp.net_arch),
                                  "log_std_init": hp.log_std_init}, **common)
    raise ValueError(f"unknown algorithm {choice.algo!r}")
