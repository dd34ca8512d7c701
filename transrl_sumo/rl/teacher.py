"""Training the teacher mean mu(s) by imitation of a model policy (paper: "Teacher policy").

States come from the SUMO environment: rollouts of the model policy tau itself, plus perturbed
rollouts in which the executed action is tau(s) plus Gaussian noise (clipped to the box) so
that mu is also defined off tau's own trajectory. The label of every visited state is always
tau(s), mapped into the action space by the inverse stick-breaking map. mu is fitted by mean
squared error (Adam, full-batch epochs) and the final training MSE is reported.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from transrl_sumo.io import atomic_path, atomic_write_text
from transrl_sumo.policies.base import RoutingPolicy
from transrl_sumo.rl.transrl.policies import GaussianTeacher
from transrl_sumo.settings import seed_setting, setting, validate
from transrl_sumo.sumo.env import RoutingEnv

#: Most imitation episodes of either kind (each is a SUMO episode).
MAX_ROLLOUTS = 1_000
#: Largest hidden layer of mu, and most layers.
MAX_LAYER_SIZE, MAX_LAYERS = 4096, 16


def sigma_setting() -> Any:
    """TransRL's unreliability parameter sigma: 0.1 by default, in (0, 1]."""
    return setting(0.1, help="TransRL unreliability parameter: variance on the teacher's "
                   "covariance diagonal", low=0.0, low_open=True, high=1.0,
                   why="a variance on [0, 1] actions; 0.2 is already nearly flat")


def layer_sizes_problem(value: Any) -> str | None:
    """A settings ``check``: 1 to MAX_LAYERS integers in [1, MAX_LAYER_SIZE]."""
    if not (isinstance(value, tuple) and 1 <= len(value) <= MAX_LAYERS
            and all(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= MAX_LAYER_SIZE
                    for n in value)):
        return (f"must be a tuple of 1 to {MAX_LAYERS} integers in [1, {MAX_LAYER_SIZE}], "
                f"got {value!r}")
    return None


@dataclass(frozen=True)
class TeacherConfig:
    """Imitation settings.

    Attributes:
        sigma: the unreliability parameter (teacher covariance diagonal).
        rollouts: episodes following the model policy exactly.
        perturbed_rollouts: episodes executing the model action plus noise.
        noise: standard deviation of that noise, in action units.
        epochs: full-batch Adam epochs; lr: learning rate; net_arch: hidden sizes of mu.
        seed: seeds the episodes (seed, seed+1, ...), the noise and the network.
    """

    sigma: float = sigma_setting()
    rollouts: int = setting(2, help="imitation episodes following the model policy exactly",
                            low=1, high=MAX_ROLLOUTS)
    perturbed_rollouts: int = setting(
        4, help="imitation episodes executing the model action plus noise", low=0,
        high=MAX_ROLLOUTS)
    noise: float = setting(0.15, help="SD of the perturbation noise, action units (box [0, 1])",
                           low=0.0, high=1.0)
    epochs: int = setting(2000, help="full-batch Adam epochs of the imitation fit", low=1,
                          high=1_000_000)
    lr: float = setting(3e-3, help="Adam learning rate of the imitation fit", low=0.0,
                        low_open=True, high=1.0)
    net_arch: tuple[int, ...] = setting((64, 64), help="hidden layer sizes of mu",
                                        check=layer_sizes_problem)
    seed: int = seed_setting(0, help="seeds the imitation episodes, the noise and the network")

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class ImitationData:
    """Visited observations and the model policy's actions there."""

    observations: np.ndarray
    actions: np.ndarray


def collect_imitation_data(env: RoutingEnv, policy: RoutingPolicy,
                           config: TeacherConfig) -> ImitationData:
    """Roll out ``policy`` (and perturbed versions) in ``env``; label states with tau(s)."""
    rng = np.random.default_rng(config.seed)
    observations, actions = [], []
    total = config.rollouts + config.perturbed_rollouts
    for episode in range(total):
        perturbed = episode >= config.rollouts
        obs, info = env.reset(seed=config.seed + episode)
        policy.reset(env.scenario, info)
        done, interval = False, 0
        while not done:
            label = env.action_map.to_action(policy.ratios(interval, obs))
            observations.append(obs.copy())
            actions.append(label)
            executed = label
            if perturbed:
                executed = np.clip(label + rng.normal(0, config.noise, label.shape),
                                   env.action_space.low, env.action_space.high)
            obs, _, done, _, _ = env.step(executed.astype(np.float32))
            interval += 1
    return ImitationData(np.array(observations, dtype=np.float32),
                         np.array(actions, dtype=np.float32))


def fit_teacher(data: ImitationData, action_low: np.ndarray, action_high: np.ndarray,
                config: TeacherConfig) -> tuple[GaussianTeacher, float]:
    """Fit mu(s) by MSE; returns the teacher and its final training MSE (action units^2)."""
    th.manual_seed(config.seed)
    teacher = GaussianTeacher(data.observations.shape[1], action_low, action_high,
                              sigma=config.sigma, net_arch=config.net_arch)
    obs = th.as_tensor(data.observations)
    target = th.as_tensor(data.actions)
    optimizer = th.optim.Adam(teacher.mu_net.parameters(), lr=config.lr)
    for _ in range(config.epochs):
        optimizer.zero_grad()
        loss = th.mean((teacher.mean(obs) - target) ** 2)
        loss.backward()
        optimizer.step()
    with th.no_grad():
        mse = float(th.mean((teacher.mean(obs) - target) ** 2))
    teacher.requires_grad_(False)
    return teacher, mse


def save_teacher(teacher: GaussianTeacher, path: Path, mse: float, config: TeacherConfig,
                 source: str) -> None:
    """Save weights (``path``) and a JSON description next to it (``path`` + ``.json``)."""
    path = Path(path)
    with atomic_path(path, suffix=path.suffix) as tmp:
        th.save(teacher.state_dict(), tmp)
    atomic_write_text(path.with_suffix(".json"), json.dumps({
        "source_policy": source, "imitation_mse": mse, "config": asdict(config),
        "obs_dim": teacher.obs_dim, "action_low": teacher.low.tolist(),
        "action_high": teacher.high.tolist()}, indent=2))


def load_teacher(path: Path) -> GaussianTeacher:
    """Inverse of :func:`save_teacher`."""
    path = Path(path)
    meta = json.loads(path.with_suffix(".json").read_text())
    config = meta["config"]
    teacher = GaussianTeacher(meta["obs_dim"], np.array(meta["action_low"]),
                              np.array(meta["action_high"]), sigma=config["sigma"],
                              net_arch=tuple(config["net_arch"]))
    teacher.load_state_dict(th.load(path, weights_only=True))
    teacher.requires_grad_(False)
    return teacher
