"""The teacher of a run, and the warm start: a learner that starts at its teacher.

**Teacher** (:func:`prepare_teacher`, before the learner exists). The model policy
(``TrainConfig.teacher_policy``, pre-DSO by default) is solved on the comparison's model: the
CTM with ``TrainConfig.mismatch`` and ``TrainConfig.mismatch_seed`` (0 by default, the draw of
the pre-DSO and DSO it is compared with), independent of the training seed. Its mu is imitated
in SUMO (:mod:`transrl_sumo.rl.teacher`). TransRL copies it into its policy, where it then
lives (saved and loaded with the model); ``teacher.json`` in the run directory is only a report
(imitation error, warm start figures).

**Warm start** (an extension beyond the paper's algorithm; ``TrainConfig.warm_start``:
``auto`` = on for TransRL, off for SAC and PPO; ``on`` / ``off`` for any learner):

1. *Behaviour cloning.* The actor's deterministic action is made the teacher's. When the
   actor has the teacher's architecture (ReLU MLP of the same hidden sizes, the default) the
   teacher's weights are copied into it (input standardisation folded into the first layer,
   unused features' weights 0, the output layer halved: ``tanh(z/2) = 2 sigmoid(z) - 1``), so
   the actor acts mu(s) exactly, on every state; otherwise (PPO, other architectures) its
   pre-squash mean is fitted to the teacher's by mean squared error with L-BFGS on the visited
   states and on copies of them whose non-input features are taken from other visited states.
   The initial spread is then set to ``WarmStartConfig.noise`` in pre-squash units, the same at
   every state (SAC / TransRL: the log-std layer's weights 0, its bias log noise; PPO: its
   log-std, PPO's Gaussian being over the same pre-squash variable). Ratio SD at the box centre:
   noise / 2 (0.05 by default), shrinking towards the edges like the teacher's. Why 0.1: on
   two-route (beta 0.1, the run's reward, 5 teacher-rollout seeds) the teacher's episodes had a
   mean TTT of 43.4 veh·h without noise, 42.8 with 0.1, 49.3 with 0.2 and 52.8 with 0.3 (one
   episode at 80.2; UE is about 56): more initial noise makes the first episodes as bad as no
   control.
2. *Teacher rollouts* (SAC, TransRL). ``teacher_rollouts`` SUMO episodes, rounded up to whole
   rounds of ``n_envs``, on the dedicated seeds :data:`TEACHER_ROLLOUT_SEED0` + i, each action
   ``u = tanh(m_TC(s) + noise eps)`` (the warm-started actor's own distribution), with the run's
   reward (its EnvConfig, stationary baseline included). They fill the replay buffer as if
   worker ``i % n_envs`` had run episode i, before any training episode.
3. *Critic pre-training* (SAC, TransRL). ``critic_steps`` Adam steps (``critic_lr``, an
   optimiser of their own) on the critics only, on minibatches of that buffer, with TransRL's
   soft n-step targets (:mod:`.nstep`; Monte-Carlo with the default ``n_steps``: the soft
   return of the rest of the episode under the cloned actor), Polyak targets, then the target
   critics set equal to the critics. Actor and teacher do not move.
4. *Warm-up* (SAC, TransRL). The ``learning_starts`` steps draw the actor's actions (the
   teacher's mean with the stated noise) instead of uniform ones (``TransRL.warmup_actions``).

So TransRL's policy before its first RL update is pre-DSO's (up to the teacher's imitation
error, reported). The warm-started model is saved as ``initial_model.zip`` next to
``model.zip``. Every SUMO episode outside the training episodes is counted
(:func:`sumo_episode_counts`: imitation, teacher rollouts; and the warm-up inside them).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.utils import polyak_update
from torch import nn
from torch.nn import functional as F

from transrl_sumo.io import atomic_path, atomic_write_text
from transrl_sumo.policies import AssignmentContext, RoutingPolicy, make_policy
from transrl_sumo.rl.baselines import AlgorithmChoice
from transrl_sumo.rl.nstep import intermediate_soft_values
from transrl_sumo.rl.teacher import (
    MAX_ROLLOUTS,
    ImitationData,
    ImitationFit,
    TeacherConfig,
    collect_imitation_data,
    fit_teacher,
    imitation_seeds,
    new_teacher,
    teacher_inputs,
)
from transrl_sumo.rl.teacher_choice import (
    TeacherCheck,
    candidate_cache_key,
    candidate_context,
    check_seeds,
    check_teachers,
    teacher_candidates,
)
from transrl_sumo.rl.transrl import GaussianTeacher, TransRL
from transrl_sumo.rl.transrl.policies import MEAN_EDGE
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.scenario.registry import resolve_scenario
from transrl_sumo.settings import setting, validate
from transrl_sumo.sumo.env import EnvConfig, RoutingEnv

if TYPE_CHECKING:
    from transrl_sumo.rl.training import TrainConfig

#: Demand seed of the first teacher rollout (then +1 per rollout): disjoint from training
#: (0, ...), evaluation (1000, ...), imitation (1.9e9, ...) and reward reference (2e9, ...).
TEACHER_ROLLOUT_SEED0 = 1_950_000_000
#: ``TrainConfig.warm_start`` values.
WARM_START_CHOICES = ("auto", "on", "off")
#: The run's report of its teacher and warm start.
TEACHER_REPORT = "teacher.json"
#: The warm-started model, before its first RL update.
INITIAL_MODEL = "initial_model.zip"


def warm_start_setting() -> Any:
    """``TrainConfig.warm_start``: auto (on for TransRL, off for SAC / PPO), on or off."""
    return setting("auto", help="warm start from the teacher (behaviour cloning, teacher "
                   "rollouts, critic pre-training, teacher warm-up): auto = on for transrl, off "
                   "for sac and ppo", choices=WARM_START_CHOICES)


@dataclass(frozen=True)
class WarmStartConfig:
    """Warm start settings (module docstring).

    Attributes:
        teacher_rollouts: SUMO episodes of the teacher with exploration noise put into the
            replay buffer (SAC, TransRL), rounded up to whole rounds of n_envs.
        noise: pre-squash SD of that noise, also the warm-started actor's initial spread
            (the ratio's SD at the box centre is noise / 2).
        bc_iterations: L-BFGS iterations of the gradient behaviour cloning (when the teacher
            cannot be copied into the actor).
        bc_copies: copies of each visited state, with other states' traffic features, added
            to the gradient behaviour cloning.
        critic_steps: critic-only gradient steps on the teacher rollouts; critic_lr: their
            Adam learning rate (an optimiser of their own: the critic's is left fresh).
    """

    teacher_rollouts: int = setting(4, help="SUMO episodes of the teacher with exploration "
                                    "noise put into the replay buffer", low=0,
                                    high=MAX_ROLLOUTS)
    noise: float = setting(0.1, help="pre-squash SD of the teacher rollouts' noise and the "
                           "warm-started actor's initial spread", low=0.0, low_open=True,
                           high=2.0, why="SB3's largest log-std is 2")
    bc_iterations: int = setting(500, help="L-BFGS iterations of the gradient behaviour "
                                 "cloning", low=1, high=1_000_000)
    bc_copies: int = setting(4, help="augmented copies per visited state in the gradient "
                             "behaviour cloning", low=0, high=1000)
    critic_steps: int = setting(1000, help="critic-only gradient steps on the teacher "
                                "rollouts", low=0, high=1_000_000)
    critic_lr: float = setting(3e-3, help="Adam learning rate of the critic pre-training",
                               low=0.0, low_open=True, high=1.0)

    def __post_init__(self) -> None:
        validate(self)


def warm_start_on(config: TrainConfig) -> bool:
    """Whether the run is warm-started (``auto``: TransRL only)."""
    return config.warm_start == "on" or (config.warm_start == "auto"
                                         and config.algo == "transrl")


def needs_teacher(config: TrainConfig) -> bool:
    """TransRL always has a teacher; SAC and PPO only for a warm start."""
    return config.algo == "transrl" or warm_start_on(config)


def teacher_rollout_episodes(config: TrainConfig) -> int:
    """Teacher rollouts of the run: ``teacher_rollouts`` rounded up to whole rounds (SAC,
    TransRL with a warm start), else 0."""
    if not warm_start_on(config) or config.algo == "ppo":
        return 0
    return -(-config.warm_start_settings.teacher_rollouts // config.n_envs) * config.n_envs


def teacher_check_episodes(config: TrainConfig) -> int:
    """SUMO episodes of the teacher's check: ``check_episodes`` per candidate of a
    ``best-of:`` teacher (:mod:`transrl_sumo.rl.teacher_choice`), else 0."""
    candidates = len(teacher_candidates(config.teacher_policy))
    return config.teacher.check_episodes * candidates \
        if needs_teacher(config) and candidates > 1 else 0


def teacher_check_identities(config: TrainConfig) -> list[tuple]:
    """Per candidate of the teacher's check, what its episodes depend on among the run's
    settings (not the training seed): runs sharing an identity share its cached episodes."""
    context = teacher_context(config)
    return [(name, json.dumps(candidate_context(name, context), default=str),
             config.teacher.check_episodes, config.beta, config.incidents, config.sumo_mode,
             config.guidance) for name in teacher_candidates(config.teacher_policy)]


def sumo_episode_counts(config: TrainConfig, choice: AlgorithmChoice, steps_per_episode: int,
                        training_episodes: int) -> dict[str, Any]:
    """Every SUMO episode of a run, by purpose.

    ``teacher_check`` (``best-of:`` teachers), ``imitation`` and ``teacher_rollouts`` come
    before the training episodes; ``warmup`` is
    the number of training episodes with warm-up steps (before ``learning_starts``: uniform
    actions, or the teacher's with a warm start), ``warmup_actions`` says which.
    """
    imitation = config.teacher.episodes if needs_teacher(config) else 0
    check = teacher_check_episodes(config)
    rollouts = teacher_rollout_episodes(config)
    warmup = 0
    if config.algo != "ppo":
        starts = choice.off_policy.learning_starts_episodes * steps_per_episode
        vector_steps = -(-starts // config.n_envs)
        warmup = min(training_episodes,
                     -(-vector_steps // steps_per_episode) * config.n_envs)
    return {"training": training_episodes, "warmup": warmup,
            "warmup_actions": ("none" if config.algo == "ppo" else
                               "teacher" if warm_start_on(config) else "uniform"),
            "teacher_check": check, "imitation": imitation, "teacher_rollouts": rollouts,
            "total": training_episodes + check + imitation + rollouts}


# -- the teacher of a run (SUMO) ----------------------------------------------------------------


@dataclass(frozen=True)
class TeacherRollouts:
    """Teacher episodes with exploration noise: arrays over (episode, step, ...).

    ``actions`` are SB3's squashed actions u in [-1, 1] (what the replay buffer stores).
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    dones: np.ndarray
    seeds: tuple[int, ...]
    ttt: np.ndarray  # veh·s per episode


@dataclass
class PreparedTeacher:
    """What :func:`prepare_teacher` produced in SUMO, before the learner exists."""

    teacher: GaussianTeacher
    imitation: ImitationData
    fit: ImitationFit
    source: str
    rollouts: TeacherRollouts | None
    check: TeacherCheck | None = None


def teacher_context(config: TrainConfig) -> AssignmentContext:
    """Assignment settings of the teacher's model policies: the comparison's model, mismatch
    draw and SO solver; a SUMO UE candidate with the run's ``sumo_iterations`` (the UE of its
    reliability check)."""
    return AssignmentContext(mismatch=config.mismatch, mismatch_seed=config.mismatch_seed,
                             sumo_iterations=config.sumo_iterations, so_solver=config.so_solver)


def teacher_model_policies(scenario: Scenario, config: TrainConfig) -> dict[str, RoutingPolicy]:
    """The candidate model policies of the teacher (one unless ``best-of:...``)."""
    context = teacher_context(config)
    return {name: make_policy(name, scenario, context)
            for name in teacher_candidates(config.teacher_policy)}


def choose_teacher_policy(env: RoutingEnv, scenario: Scenario, config: TrainConfig,
                          env_config: EnvConfig) -> tuple[str, RoutingPolicy, TeacherCheck | None]:
    """The model policy the teacher imitates: the only candidate, or the best of the check
    in ``env`` (:mod:`transrl_sumo.rl.teacher_choice`; cached)."""
    policies = teacher_model_policies(scenario, config)
    if len(policies) == 1:
        (name, policy), = policies.items()
        return name, policy, None
    seeds = check_seeds(config.teacher.check_episodes)
    context = teacher_context(config)
    keys = {name: candidate_cache_key(env.scenario, env_config, name, context)
            for name in policies}
    check = check_teachers(env, policies, seeds, keys)
    return check.chosen, policies[check.chosen], check


def prepare_teacher(scenario: Scenario | Path | str, config: TrainConfig,
                    env_config: EnvConfig) -> PreparedTeacher:
    """Imitate the model policy in SUMO (in this process) and, for an off-policy warm start,
    run the teacher rollouts with the run's reward and incidents (``env_config``).
    ``scenario``: as the run simulates it, or a scenario directory or bundled name."""
    if not isinstance(scenario, Scenario):
        scenario = resolve_scenario(scenario)
    imitation_config = _imitation_config(config)
    env = RoutingEnv(scenario, env_config)
    try:
        source, policy, check = choose_teacher_policy(env, scenario, config, env_config)
        data = collect_imitation_data(env, policy, imitation_config)
        teacher = new_teacher(env.observation_space.shape[0], env.action_space.low,
                              env.action_space.high, config.sigma, config.sigma_kind,
                              imitation_config, inputs=teacher_inputs(policy))
        fit = fit_teacher(teacher, data, imitation_config)
        episodes = teacher_rollout_episodes(config)
        rollouts = (run_teacher_rollouts(env, teacher, episodes,
                                         config.warm_start_settings.noise, config.seed)
                    if episodes else None)
    finally:
        env.close()
    return PreparedTeacher(teacher, data, fit, source, rollouts, check)


def _imitation_config(config: TrainConfig) -> TeacherConfig:
    """The run's imitation settings, seeded by the run's seed."""
    return replace(config.teacher, seed=config.seed)


def run_teacher_rollouts(env: RoutingEnv, teacher: GaussianTeacher, episodes: int,
                         noise: float, seed: int) -> TeacherRollouts:
    """``episodes`` SUMO episodes acting ``u = tanh(m_TC(s) + noise eps)``, eps from a
    generator seeded by ``seed``; seeds :data:`TEACHER_ROLLOUT_SEED0` + i."""
    rng = np.random.default_rng(seed)
    seeds = tuple(TEACHER_ROLLOUT_SEED0 + i for i in range(episodes))
    columns: dict[str, list] = {k: [] for k in ("obs", "u", "r", "next", "done")}
    ttt = []
    for episode_seed in seeds:
        obs, _ = env.reset(seed=episode_seed)
        rows: dict[str, list] = {k: [] for k in columns}
        done = False
        while not done:
            with th.no_grad():
                x_mean = teacher.x_mean(th.as_tensor(obs[None])).numpy()[0]
            u = np.tanh(x_mean + noise * rng.standard_normal(x_mean.shape))
            action = env.action_space.low + (u + 1.0) * (env.action_space.high
                                                         - env.action_space.low) / 2
            next_obs, reward, done, _, info = env.step(action.astype(np.float32))
            for key, value in zip(rows, (obs, u, reward, next_obs, done), strict=True):
                rows[key].append(value)
            obs = next_obs
        for key in columns:
            columns[key].append(rows[key])
        ttt.append(float(info["ttt"]))
    return TeacherRollouts(
        observations=np.asarray(columns["obs"], dtype=np.float32),
        actions=np.asarray(columns["u"], dtype=np.float32),
        rewards=np.asarray(columns["r"], dtype=np.float32),
        next_observations=np.asarray(columns["next"], dtype=np.float32),
        dones=np.asarray(columns["done"], dtype=bool), seeds=seeds, ttt=np.asarray(ttt))


# -- applying it to a fresh model ---------------------------------------------------------------


def start_from_teacher(model: Any, prepared: PreparedTeacher, config: TrainConfig,
                       out_dir: Path) -> None:
    """The training hook for a fresh model: warm-start it if the run asks for it, save it as
    ``initial_model.zip`` then, and write ``teacher.json``."""
    warm = None
    if warm_start_on(config):
        warm = warm_start(model, prepared, config.warm_start_settings)
        with atomic_path(out_dir / INITIAL_MODEL, suffix=".zip") as tmp:
            model.save(tmp)
    atomic_write_text(out_dir / TEACHER_REPORT,
                      json.dumps(teacher_report(prepared, config, warm), indent=2))


def teacher_report(prepared: PreparedTeacher, config: TrainConfig,
                   warm: dict[str, Any] | None) -> dict[str, Any]:
    """What ``teacher.json`` says (a report; the model holds the teacher itself)."""
    teacher = prepared.teacher
    seeds = imitation_seeds(_imitation_config(config))
    return {"source_policy": prepared.source, "mismatch": config.mismatch,
            "mismatch_seed": config.mismatch_seed, "imitation_mse": prepared.fit.mse,
            "imitation_max_error": prepared.fit.max_error, "imitation_episodes": len(seeds),
            "imitation_seeds": [seeds[0], seeds[-1]], "inputs": teacher.inputs,
            "sigma": teacher.sigma, "sigma_kind": teacher.sigma_kind,
            "pre_squash_sd": teacher.x_std.tolist(), "mean_edge": MEAN_EDGE,
            "config": asdict(_imitation_config(config)), "warm_start": warm,
            "teacher_policy": config.teacher_policy,
            "check": None if prepared.check is None else prepared.check.as_dict()}


def warm_start(model: Any, prepared: PreparedTeacher, settings: WarmStartConfig) -> dict:
    """Warm-start a fresh SAC / TransRL / PPO model (module docstring); returns its report."""
    teacher = prepared.teacher
    states = _visited_states(prepared)
    if isinstance(model, TransRL):
        method = clone_actor(model, teacher, states, settings)
        report: dict[str, Any] = {"behaviour_cloning": method}
        if prepared.rollouts is not None:
            add_rollouts(model.replay_buffer, prepared.rollouts)
            report |= pretrain_critic(model, settings.critic_steps, settings.critic_lr)
            report |= {"teacher_rollouts": len(prepared.rollouts.seeds),
                       "teacher_rollout_seeds": list(prepared.rollouts.seeds),
                       "teacher_rollout_mean_ttt": float(prepared.rollouts.ttt.mean())}
        model.warmup_actions = "actor"
    else:
        report = {"behaviour_cloning": clone_ppo(model, teacher, states, settings)}
    error = cloning_error(model, teacher, states)
    return {**report, "noise": settings.noise, "cloned_states": len(states),
            "cloning_max_error": error}


def _visited_states(prepared: PreparedTeacher) -> np.ndarray:
    states = [prepared.imitation.observations]
    if prepared.rollouts is not None:
        states.append(prepared.rollouts.observations.reshape(
            -1, prepared.rollouts.observations.shape[-1]))
    return np.concatenate(states).astype(np.float32)


def cloning_error(model: Any, teacher: GaussianTeacher, states: np.ndarray) -> float:
    """Largest |model's deterministic action - teacher's| on ``states``, action units."""
    actions, _ = model.predict(states, deterministic=True)
    with th.no_grad():
        wanted = teacher.action(th.as_tensor(states)).numpy()
    return float(np.abs(actions - wanted).max())


def clone_actor(model: TransRL, teacher: GaussianTeacher, states: np.ndarray,
                settings: WarmStartConfig) -> str:
    """Make the SAC / TransRL actor act like the teacher and set its spread; returns
    ``"copy"`` or ``"l-bfgs"``."""
    actor = model.actor
    method = "copy" if copy_teacher_into_actor(actor, teacher) else "l-bfgs"
    if method != "copy":
        _fit_pre_squash_mean(lambda obs: actor.get_action_dist_params(obs)[0],
                             [*actor.latent_pi.parameters(), *actor.mu.parameters()],
                             teacher, states, settings)
    with th.no_grad():  # the same pre-squash SD at every state
        actor.log_std.weight.zero_()
        actor.log_std.bias.fill_(math.log(settings.noise))
    return method


def copy_teacher_into_actor(actor: Any, teacher: GaussianTeacher) -> bool:
    """Copy the teacher's network into an SB3 SAC actor of the same architecture, so that
    ``tanh(actor mean) = 2 mu01 - 1`` exactly; False (nothing changed) if it does not fit."""
    hidden = list(actor.latent_pi)
    ours = [m for m in hidden if isinstance(m, nn.Linear)]
    theirs = [m for m in teacher.mu_net if isinstance(m, nn.Linear)]
    fits = (isinstance(actor.features_extractor, FlattenExtractor)
            and all(isinstance(m, (nn.Linear, nn.ReLU)) for m in hidden)
            and len(theirs) == len(ours) + 1
            and [m.out_features for m in ours] == [m.out_features for m in theirs[:-1]]
            and ours[0].in_features == teacher.obs_dim
            and actor.mu.out_features == theirs[-1].out_features)
    if not fits:
        return False
    with th.no_grad():
        first, scale = theirs[0], teacher.input_scale
        ours[0].weight.zero_()
        ours[0].weight[:, teacher.input_index] = first.weight / scale
        ours[0].bias.copy_(first.bias - (first.weight / scale) @ teacher.input_shift)
        for mine, source in zip(ours[1:], theirs[1:-1], strict=True):
            mine.weight.copy_(source.weight)
            mine.bias.copy_(source.bias)
        actor.mu.weight.copy_(theirs[-1].weight / 2)  # tanh(z / 2) = 2 sigmoid(z) - 1
        actor.mu.bias.copy_(theirs[-1].bias / 2)
    return True


def clone_ppo(model: Any, teacher: GaussianTeacher, states: np.ndarray,
              settings: WarmStartConfig) -> str:
    """PPO (:class:`~transrl_sumo.rl.baselines.BoxCentredPolicy`, a Gaussian over the
    pre-squash variable): fit its mean to the teacher's, set its log-std to log noise."""
    policy = model.policy
    _fit_pre_squash_mean(lambda obs: policy.get_distribution(obs).mode(),
                         [*policy.mlp_extractor.policy_net.parameters(),
                          *policy.action_net.parameters()], teacher, states, settings)
    with th.no_grad():
        policy.log_std.fill_(math.log(settings.noise))
    return "l-bfgs"


def _fit_pre_squash_mean(mean: Any, parameters: list[nn.Parameter], teacher: GaussianTeacher,
                         states: np.ndarray, settings: WarmStartConfig) -> None:
    """L-BFGS on MSE(mean(s), m_TC(s)) over ``states`` and ``bc_copies`` copies of each with
    the non-input features of other visited states (a seeded, local generator)."""
    rng = np.random.default_rng(0)
    copies = np.repeat(states, settings.bc_copies, axis=0)
    if len(copies):
        donors = states[rng.integers(0, len(states), len(copies))]
        keep = np.zeros(states.shape[1], dtype=bool)
        keep[teacher.input_index.numpy()] = True
        copies[:, ~keep] = donors[:, ~keep]
    obs = th.as_tensor(np.concatenate([states, copies]))
    with th.no_grad():
        target = teacher.x_mean(obs)
    optimizer = th.optim.LBFGS(parameters, lr=1.0, max_iter=settings.bc_iterations,
                               history_size=100, line_search_fn="strong_wolfe",
                               tolerance_grad=1e-12, tolerance_change=1e-15)

    def closure() -> th.Tensor:
        optimizer.zero_grad()
        loss = F.mse_loss(mean(obs), target)
        loss.backward()
        return loss

    optimizer.step(closure)
    optimizer.zero_grad()


def add_rollouts(buffer: Any, rollouts: TeacherRollouts) -> None:
    """Store the rollouts in an SB3 replay buffer of ``n_envs`` columns: episode i in column
    i % n_envs, its steps in order (so n-step windows see whole episodes)."""
    n_envs = buffer.n_envs
    episodes = len(rollouts.seeds)
    if episodes % n_envs:
        raise ValueError(f"{episodes} teacher rollouts for {n_envs} workers: not whole rounds")
    for first in range(0, episodes, n_envs):
        group = slice(first, first + n_envs)
        for t in range(rollouts.observations.shape[1]):
            buffer.add(rollouts.observations[group, t], rollouts.next_observations[group, t],
                       rollouts.actions[group, t], rollouts.rewards[group, t],
                       rollouts.dones[group, t], [{} for _ in range(n_envs)])


def _temperature(model: TransRL) -> th.Tensor:
    if model.ent_coef_optimizer is not None and model.log_ent_coef is not None:
        return th.exp(model.log_ent_coef.detach())
    return model.ent_coef_tensor


def soft_targets(model: TransRL, samples: Any) -> th.Tensor:
    """TransRL's critic target (as in ``TransRL.train``) for replay samples:
    ``r + (1 - d) gamma^m (min_i Qbar_i(s', a') + alpha (log pi_TC - log pi)(a'|s'))`` plus
    the intermediate soft terms of an n-step window; a' ~ pi(.|s')."""
    alpha = _temperature(model)
    with th.no_grad():
        next_actions, next_log_prob = model.actor.action_log_prob(samples.next_observations)
        next_teacher = model.teacher.log_prob_squashed(samples.next_observations, next_actions)
        next_q = th.cat(model.critic_target(samples.next_observations, next_actions), dim=1)
        next_q, _ = th.min(next_q, dim=1, keepdim=True)
        next_q = next_q + alpha * (next_teacher.reshape(-1, 1) - next_log_prob.reshape(-1, 1))
        discounts = samples.discounts if samples.discounts is not None else model.gamma
        return (samples.rewards + (1 - samples.dones) * discounts * next_q
                + alpha * intermediate_soft_values(model.actor, model.teacher, samples))


def pretrain_critic(model: TransRL, steps: int, lr: float) -> dict[str, Any]:
    """``steps`` critic-only Adam updates (learning rate ``lr``, an optimiser of their own) on
    replay minibatches (module docstring), then the target critics are set to the critics;
    returns the first and last losses."""
    losses = []
    optimizer = th.optim.Adam(model.critic.parameters(), lr=lr)
    model.policy.set_training_mode(True)
    for _ in range(steps):
        samples = model.replay_buffer.sample(model.batch_size, env=model._vec_normalize_env)
        target = soft_targets(model, samples)
        current = model.critic(samples.observations, samples.actions)
        loss = 0.5 * sum(F.mse_loss(q, target) for q in current)
        assert isinstance(loss, th.Tensor)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        polyak_update(model.critic.parameters(), model.critic_target.parameters(), model.tau)
        losses.append(loss.item())
    model.critic_target.load_state_dict(model.critic.state_dict())
    model.policy.set_training_mode(False)
    return {"critic_steps": steps, "critic_loss_first": losses[0] if losses else None,
            "critic_loss_last": losses[-1] if losses else None}
