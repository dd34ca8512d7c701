"""Hyperparameters and factories for SAC, PPO and TransRL (stable-baselines3).

SAC and TransRL share one set (:data:`OFF_POLICY`): they differ only in the teacher term.
The sets are small-network, short-horizon choices suited to 12-step episodes with rewards of
order 1: gamma 0.99 over 12 control intervals, a replay buffer that holds every transition of
a run, learning after two episodes, one gradient step per environment step.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from stable_baselines3 import PPO, SAC

from transrl_sumo.rl.transrl import DEFAULT_ALPHA, GaussianTeacher, TransRL


@dataclass(frozen=True)
class OffPolicyHyperparameters:
    """Shared by SAC and TransRL."""

    learning_rate: float = 3e-4
    buffer_size: int = 100_000
    batch_size: int = 64
    tau: float = 0.005
    gamma: float = 0.99
    train_freq: int = 1
    gradient_steps: int = 1
    learning_starts_episodes: int = 2
    net_arch: tuple[int, ...] = (64, 64)


@dataclass(frozen=True)
class PPOHyperparameters:
    """PPO: one rollout = ``episodes_per_update`` episodes per worker."""

    learning_rate: float = 3e-4
    episodes_per_update: int = 2
    batch_size: int = 24
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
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


ALGORITHMS = {"transrl": TransRL, "sac": SAC, "ppo": PPO}


def make_model(choice: AlgorithmChoice, env: Any, steps_per_episode: int, seed: int,
               teacher: GaussianTeacher | None = None, tensorboard_log: str | None = None,
               device: str = "cpu") -> Any:
    """Build a fresh SB3 model for ``env`` (a VecEnv)."""
    common: dict[str, Any] = {"seed": seed, "device": device, "verbose": 0,
                              "tensorboard_log": tensorboard_log}
    if choice.algo in ("sac", "transrl"):
        hp = choice.off_policy
        kwargs = {k: v for k, v in asdict(hp).items()
                  if k not in ("learning_starts_episodes", "net_arch")}
        kwargs["learning_starts"] = hp.learning_starts_episodes * steps_per_episode
        kwargs["policy_kwargs"] = {"net_arch": list(hp.net_arch)}
        if choice.algo == "sac":
            return SAC("MlpPolicy", env, ent_coef="auto", **kwargs, **common)
        if teacher is None:
            raise ValueError("TransRL needs a teacher")
        return TransRL("MlpPolicy", env, teacher=teacher, alpha=choice.alpha, **kwargs,
                       **common)
    if choice.algo == "ppo":
        hp = choice.ppo
        n_envs = getattr(env, "num_envs", 1)
        n_steps = hp.episodes_per_update * steps_per_episode
        batch = min(hp.batch_size, n_steps * n_envs)
        return PPO("MlpPolicy", env, learning_rate=hp.learning_rate, n_steps=n_steps,
                   batch_size=batch, n_epochs=hp.n_epochs, gamma=hp.gamma,
                   gae_lambda=hp.gae_lambda, clip_range=hp.clip_range, ent_coef=hp.ent_coef,
                   policy_kwargs={"net_arch": list(hp.net_arch)}, **common)
    raise ValueError(f"unknown algorithm {choice.algo!r}")
