"""Training the teacher mean mu(s) by imitation of a model policy (paper: "Teacher policy").

States come from the SUMO environment: rollouts of the model policy tau itself, plus perturbed
rollouts in which the executed action is tau(s) plus Gaussian noise (clipped to the box) so
that mu is also defined off tau's own trajectory. The label of every visited state is always
tau(s), mapped into the action space by the inverse stick-breaking map.

**Fit.** In the teacher's own pre-squash space: the logit z(s) of mu (twice the teacher's
pre-squash mean) is fitted to the logit of the label clipped to [e, 1 - e] of the box
(:data:`~transrl_sumo.rl.transrl.policies.MEAN_EDGE`) by mean squared error, full batch, with
L-BFGS, on features standardised by their mean and SD over the imitation states. (Measured on
two-route: Adam on the action-unit MSE stalled at a largest error of 0.02 over 3000 epochs, the
sigmoid's flat ends and ReLU kinks that gradient steps hardly move; this fit reaches the label
up to the clip, 0.002, in under a second.) The training MSE and largest error, in action units
against the unclipped labels, are reported.

**Inputs.** An open-loop model policy (pre-DSO, UE, SO-SUMO, constant ratios: its action
depends on the interval only) is imitated from the time feature ``t / intervals``
(observation 0, :class:`~transrl_sumo.sumo.env.RoutingEnv`) alone; any other from the whole
observation. With the whole observation, mu generalised badly to unseen demand (measured on
two-route: largest error 0.17 on an evaluation episode for 0.02 on the imitation states), and
nothing in an open-loop policy's action depends on the traffic features.

The imitation episodes have the dedicated demand seeds :data:`IMITATION_SEED0` + i, disjoint
from the training seeds (0, 1, ...), the evaluation seeds (1000, ...) and the reward
baseline's reference seeds (2e9, ...). The teacher network is the policy's
(:class:`~transrl_sumo.rl.transrl.policies.GaussianTeacher`); this module only fits it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th

from transrl_sumo.policies import ConstantPolicy, OpenLoopPolicy, RoutingPolicy
from transrl_sumo.rl.transrl.policies import MEAN_EDGE, SIGMA_KINDS, GaussianTeacher
from transrl_sumo.settings import seed_setting, setting, validate
from transrl_sumo.sumo.env import RoutingEnv

#: Most imitation episodes of either kind (each is a SUMO episode).
MAX_ROLLOUTS = 1_000
#: Largest hidden layer of mu, and most layers.
MAX_LAYER_SIZE, MAX_LAYERS = 4096, 16
#: Demand seed of the first imitation episode (then +1 per episode).
IMITATION_SEED0 = 1_900_000_000
#: The observation's time feature t / intervals (RoutingEnv's layout).
TIME_FEATURE = 0


def sigma_setting() -> Any:
    """TransRL's unreliability parameter sigma: 0.01 by default, in (0, 1].

    Read as the paper's variance, 0.01 is a ratio SD of 0.1 at the box centre (pre-squash SD
    0.2). The paper's 0.1 (pre-squash SD 0.63) made training explore so widely that TransRL lost
    to pre-DSO on the corridor and at two-route beta 0.2; the narrower teacher won there on
    training and validation seeds (README, "Issue 8"), so it is the default.
    """
    return setting(0.01, help="TransRL unreliability parameter: the teacher's variance (or SD, "
                   "--sigma-kind sd) of the ratio at the box centre", low=0.0, low_open=True,
                   high=1.0, why="a variance on [0, 1] ratios; 0.2 is already nearly flat")


def sigma_kind_setting() -> Any:
    """How sigma is read: ``variance`` (the paper's Sigma = diag(sigma)) or ``sd``."""
    return setting("variance", help="sigma is the teacher's ratio variance at the box centre "
                   "(the paper's Sigma = diag(sigma)) or its standard deviation",
                   choices=SIGMA_KINDS)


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
    """Imitation settings (sigma is not one: it belongs to the TransRL policy).

    Attributes:
        rollouts: episodes following the model policy exactly.
        perturbed_rollouts: episodes executing the model action plus noise.
        noise: standard deviation of that noise, in action units.
        epochs: L-BFGS iterations at most; lr: its step size; net_arch: hidden sizes of mu.
        seed: seeds the perturbation noise and mu's initial weights (training runs pass their
            seed); the episodes' demand seeds are :data:`IMITATION_SEED0` + i.
        check_episodes: with ``TrainConfig.teacher_policy = "best-of:..."``, the SUMO episodes
            of every candidate in the check (:mod:`transrl_sumo.rl.teacher_choice`); unused
            otherwise. Why 6: on two-route at beta 0.2 the paired SD of UE minus pre-DSO is
            about 11 veh·h for a mean gap of 11.7, so 6 episodes pick UE by chance with
            probability about 0.5 % (4: 1.5 %; normal approximation).
    """

    rollouts: int = setting(2, help="imitation episodes following the model policy exactly",
                            low=1, high=MAX_ROLLOUTS)
    perturbed_rollouts: int = setting(
        4, help="imitation episodes executing the model action plus noise", low=0,
        high=MAX_ROLLOUTS)
    noise: float = setting(0.15, help="SD of the perturbation noise, action units (box [0, 1])",
                           low=0.0, high=1.0)
    epochs: int = setting(500, help="L-BFGS iterations of the imitation fit at most", low=1,
                          high=1_000_000)
    lr: float = setting(1.0, help="L-BFGS step size of the imitation fit", low=0.0,
                        low_open=True, high=1.0)
    net_arch: tuple[int, ...] = setting((64, 64), help="hidden layer sizes of mu",
                                        check=layer_sizes_problem)
    seed: int = seed_setting(0, help="seeds the perturbation noise and mu's initial weights")
    check_episodes: int = setting(
        6, help="with teacher_policy best-of:...: SUMO episodes per candidate of the check",
        low=1, high=MAX_ROLLOUTS)

    def __post_init__(self) -> None:
        validate(self)

    @property
    def episodes(self) -> int:
        """SUMO episodes of the imitation."""
        return self.rollouts + self.perturbed_rollouts


@dataclass(frozen=True)
class ImitationData:
    """Visited observations and the model policy's actions there (action units)."""

    observations: np.ndarray
    actions: np.ndarray


@dataclass(frozen=True)
class ImitationFit:
    """How well mu imitates the model policy on the imitation states (action units)."""

    mse: float
    max_error: float


def imitation_seeds(config: TeacherConfig) -> list[int]:
    """Demand seeds of the imitation episodes, exact ones first."""
    return [IMITATION_SEED0 + i for i in range(config.episodes)]


def collect_imitation_data(env: RoutingEnv, policy: RoutingPolicy,
                           config: TeacherConfig) -> ImitationData:
    """Roll out ``policy`` (and perturbed versions) in ``env``; label states with tau(s)."""
    rng = np.random.default_rng(config.seed)
    observations, actions = [], []
    for episode, seed in enumerate(imitation_seeds(config)):
        perturbed = episode >= config.rollouts
        obs, info = env.reset(seed=seed)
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


def teacher_inputs(policy: RoutingPolicy) -> tuple[int, ...] | None:
    """The observation features mu reads: the time feature for an open-loop model policy,
    else all (None)."""
    return (TIME_FEATURE,) if isinstance(policy, (OpenLoopPolicy, ConstantPolicy)) else None


def new_teacher(obs_dim: int, action_low: np.ndarray, action_high: np.ndarray, sigma: float,
                sigma_kind: str, config: TeacherConfig,
                inputs: tuple[int, ...] | None = None) -> GaussianTeacher:
    """An unfitted teacher, its weights drawn from ``config.seed`` (torch's global generator
    is left as it was)."""
    with th.random.fork_rng(devices=[]):
        th.manual_seed(config.seed)
        return GaussianTeacher(obs_dim, action_low, action_high, sigma=sigma,
                               sigma_kind=sigma_kind, net_arch=config.net_arch, inputs=inputs)


def fit_teacher(teacher: GaussianTeacher, data: ImitationData,
                config: TeacherConfig) -> ImitationFit:
    """Fit ``teacher`` to the labels (module docstring; in place, deterministic); freeze it."""
    obs = th.as_tensor(data.observations)
    target = th.as_tensor(data.actions)
    with th.no_grad():
        features = obs.index_select(-1, teacher.input_index)
        teacher.input_shift.copy_(features.mean(0))
        scale = features.std(0, unbiased=False)
        teacher.input_scale.copy_(th.where(scale > 1e-6, scale, th.ones_like(scale)))
        label01 = (target - teacher.low) / (teacher.high - teacher.low)
        target_logit = th.logit(label01.clamp(MEAN_EDGE, 1.0 - MEAN_EDGE))
    teacher.requires_grad_(True)
    optimizer = th.optim.LBFGS(teacher.mu_net.parameters(), lr=config.lr,
                               max_iter=config.epochs, history_size=100,
                               line_search_fn="strong_wolfe", tolerance_grad=1e-12,
                               tolerance_change=1e-15)

    def closure() -> th.Tensor:
        optimizer.zero_grad()
        loss = th.mean((teacher.logit(obs) - target_logit) ** 2)
        loss.backward()
        return loss

    optimizer.step(closure)
    teacher.requires_grad_(False)
    with th.no_grad():
        error = teacher.mean(obs) - target
    return ImitationFit(mse=float(th.mean(error**2)), max_error=float(error.abs().max()))
