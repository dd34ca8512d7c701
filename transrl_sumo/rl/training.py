"""Training a learner on the SUMO environment: workers, checkpoints, exact resume, episode log.

``train(network, TrainConfig(...), out_dir)`` writes into ``out_dir``:

* ``config.json`` — the run record: network, scenario, label, the TrainConfig and the
  algorithm's hyperparameters. ``resume=True`` refuses, in one line and before anything is
  written, a configuration that differs from it in anything but the episode target and the
  bookkeeping settings (:data:`RESUMABLE_CHANGES`): another ``--incident``, ``--sumo-mode`` or
  ``--guidance`` too. A record written before a setting existed means that setting's default
  (:data:`RECORD_DEFAULTS`), so older runs still resume and stay finished;
* ``teacher.json`` — a report of the teacher (imitation error; it lives in TransRL's model)
  and of the warm start, and ``initial_model.zip``, the warm-started model before its first
  RL update (:mod:`transrl_sumo.rl.warm_start`);
* ``episodes.csv`` — one row per training episode: episode, seed, return, ttt (veh·s), arrived,
  vehicles, wall_seconds, overridden_steps (steps where the safety fallback executed the
  teacher's action, :mod:`transrl_sumo.rl.fallback`; 0 without it); after training,
  ``ue_ttt`` and ``worse_than_ue`` (the episode's TTT above the no-control UE's on the same
  demand and SUMO seed: training-time reliability);
* ``model.zip``, ``reward_baseline.json`` (the run's reward: the stationary baseline Fbar and
  the scale N, also in config.json under ``reward`` and in every checkpoint);
* ``finished.json`` — written last: the run is complete for its config.json. Resuming a finished
  run with the same configuration returns its table at once (``reproduce`` relies on it);
* ``checkpoints/`` — the last checkpoint, one atomic unit (:mod:`transrl_sumo.rl.checkpoint`):
  model, replay buffer, reward baseline, episodes so far, progress and RNG states.

**Reward.** Before learning, the run's Fbar is estimated from reference rollouts
(:mod:`transrl_sumo.policies.reward_reference`) and given to every worker in its EnvConfig, so
all workers and all transitions share one reward definition; a continued run keeps its
checkpoint's.

**The simulated system.** ``sumo_mode`` and ``guidance`` override the scenario's own
``[simulation]`` / ``[guidance]`` modes (None, the default, keeps them), ``incidents`` names the
scenario's incidents applied in SUMO (the paper trains one model per incident scenario). All
SUMO episodes of the run see this system: the workers, the teacher's imitation and rollouts,
the reward's reference rollouts and the UE comparison (:func:`run_scenario`); the model-based
teacher does not know the incidents (they exist in the true system only).

**Rounds.** Every episode has exactly ``scenario.timing.intervals`` steps, so SB3's lockstep
workers all finish their episodes at the same step. A *round* is ``n_envs`` episodes (one per
worker); for PPO the consistent point is a rollout boundary, every ``n_envs *
episodes_per_update`` episodes. The run is rounded up to whole rounds (PPO: rollouts), and
checkpoints are written only at these boundaries, so a checkpoint's episode count and its
timesteps always agree (timesteps = episodes x intervals).

**--checkpoint-every E** (``checkpoint_episodes``): a checkpoint is written at the first boundary
at or after every multiple of E episodes, and at the end of training. E.g. n_envs = 2, E = 3,
8 episodes: after episodes 4, 6 and 8.

**Exact resume.** Row k has episode seed ``seed + k``
(:class:`~transrl_sumo.rl.vec_env.SeedSchedule`), and the checkpoint holds everything the
continuation depends on (model with optimisers and counters, replay buffer, the reward
baseline, torch / numpy / python / action-space RNG states), restored after SB3's re-seeding
on load. A resumed run, and a run recovered from a dead
SUMO worker, therefore produce exactly the rows and the model of an uninterrupted one.

**Signals.** During learning, the first SIGTERM or SIGINT asks for a checkpoint at the next
boundary (at most one round, PPO one rollout, away); ``train`` then raises
:class:`TrainingInterrupted` (a KeyboardInterrupt: the CLI exits with 130). A second signal stops
at once, keeping the last checkpoint. Outside learning (teacher, UE comparison) a signal stops at
once. A run that fails before its first checkpoint removes what it wrote (config.json,
episodes.csv, teacher, checkpoints, tensorboard), so no stray config.json stays behind.

**Workers.** A SUMO worker that dies mid-run (killed, out of memory, its Ray node lost) is
replaced by the vector env, which replays the interrupted episode in the new worker (same seed,
same actions: :mod:`transrl_sumo.backends.replay_vec_env`), so nothing is lost or repeated and
the run's rows and model are those of an uninterrupted run; up to ``max_restarts`` times in a
call, with one warning each time, then a one-line error (the last checkpoint stays for
``--resume``). The workers are local subprocesses or, with ``backend`` Ray, Ray actors.

**Fallbacks.** A deleted or damaged ``episodes.csv`` or ``finished.json`` in ``out_dir`` is
rebuilt from the checkpoint on resume. A damaged checkpoint or config.json raises a one-line
:class:`~transrl_sumo.rl.checkpoint.CheckpointError` naming the file (train into another
``--out``, or delete the run to start over).
"""

from __future__ import annotations

import json
import logging
import pickle
import shutil
import signal
import threading
import time
import zipfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from stable_baselines3.common.callbacks import BaseCallback

from transrl_sumo.assignment import (
    mismatch_seed_setting,
    mismatch_setting,
    so_solver_setting,
    sumo_iterations_setting,
)
from transrl_sumo.backends.config import LOCAL, Backend, connect
from transrl_sumo.demand import beta_setting
from transrl_sumo.errors import UsageError
from transrl_sumo.io import (
    atomic_path,
    atomic_write_text,
    check_output_dir,
    removed_on_failure,
)
from transrl_sumo.policies import POLICY_SPECS
from transrl_sumo.policies.reward_reference import RewardReference, reward_reference
from transrl_sumo.policies.ue_reference import ue_ttt_per_seed
from transrl_sumo.rl import fallback
from transrl_sumo.rl.baselines import ALGORITHMS, AlgorithmChoice, make_model
from transrl_sumo.rl.checkpoint import (
    REWARD,
    Checkpoint,
    CheckpointError,
    CheckpointStore,
    restore_rng,
)
from transrl_sumo.rl.teacher import TeacherConfig, sigma_kind_setting, sigma_setting
from transrl_sumo.rl.teacher_choice import BEST_OF, candidates_problem
from transrl_sumo.rl.transrl import DEFAULT_ALPHA
from transrl_sumo.rl.vec_env import make_vec_env
from transrl_sumo.rl.warm_start import (
    INITIAL_MODEL,
    TEACHER_REPORT,
    WarmStartConfig,
    needs_teacher,
    prepare_teacher,
    start_from_teacher,
    sumo_episode_counts,
    warm_start_setting,
)
from transrl_sumo.scenario.fingerprint import scenario_fingerprint, truth_fingerprint
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.scenario.registry import resolve_scenario, scenario_directory
from transrl_sumo.settings import (
    MAX_EPISODES,
    MAX_WORKERS,
    SettingError,
    seed_setting,
    setting,
    validate,
)
from transrl_sumo.sumo.env import (
    EnvConfig,
    guidance_setting,
    incident_problem,
    incidents_setting,
    own_settings_as_none,
    simulated_scenario,
    sumo_mode_setting,
)

log = logging.getLogger(__name__)


#: TrainConfig fields a resume may change: the episode target (extend a run) and settings that
#: do not change the trained model (the UE comparison is recomputed when its settings change).
RESUMABLE_CHANGES = frozenset({"episodes", "checkpoint_episodes", "ue_check",
                               "sumo_iterations", "max_restarts", "torch_threads"})
#: TrainConfig fields that change no output at all: a finished run stays finished.
BOOKKEEPING = frozenset({"checkpoint_episodes", "max_restarts", "torch_threads"})

CONFIG = "config.json"
#: The record's key of the scenario's content hash.
FINGERPRINT = "scenario_fingerprint"
#: Key of the run record holding what SUMO simulates (``truth_fingerprint``): what a learner
#: that uses no CTM (SAC, PPO) is compared by, so a re-calibration keeps its finished runs.
TRUTH_FINGERPRINT = "truth_fingerprint"
#: Learners whose training never reads the CTM.
MODEL_FREE_ALGOS = ("sac", "ppo")
FINISHED = "finished.json"
#: Everything a run writes into its directory besides ``checkpoints/``.
RUN_FILES = (CONFIG, "episodes.csv", TEACHER_REPORT, INITIAL_MODEL, "model.zip",
             "reward_baseline.json", FINISHED)

#: Largest fixed KL temperature: rewards are of order 1 per step, so beyond it the reward is
#: negligible next to the KL term and the learner only copies the teacher.
MAX_ALPHA = 100.0


def parse_alpha(text: str) -> float | str:
    """``--alpha`` text: ``"auto"`` or a number (its range is checked by TrainConfig).

    Raises:
        ValueError: for any other text.
    """
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"must be a number or 'auto', got {text!r}") from None


def model_policy_problem(value: Any) -> str | None:
    """Why ``value`` is not a policy of :func:`transrl_sumo.policies.make_policy` (or None)."""
    names = [spec for spec in POLICY_SPECS if not spec.startswith("constant:")]
    if isinstance(value, str) and (value in names or value.startswith("constant:")):
        return None
    return f"must be one of {', '.join(names)} or constant:R1,R2,..., got {value!r}"


def teacher_policy_problem(value: Any) -> str | None:
    """A settings ``check``: one model policy, or ``best-of:P1,P2,...`` candidates checked in
    SUMO (:mod:`transrl_sumo.rl.teacher_choice`)."""
    if isinstance(value, str) and value.startswith(BEST_OF):
        return candidates_problem(value, model_policy_problem)
    problem = model_policy_problem(value)
    return None if problem is None else f"{problem} (or {BEST_OF}P1,P2,...)"


@dataclass(frozen=True)
class TrainConfig:
    """One training run.

    Attributes:
        algo: ``transrl``, ``sac`` or ``ppo``.
        episodes: training episodes (all workers together), rounded up to whole rounds of
            n_envs episodes (PPO: rollouts of n_envs * episodes_per_update episodes).
        sigma: TransRL's unreliability parameter, read as ``sigma_kind`` (the ratio's variance
            at the box centre, the paper's Sigma = diag(sigma), or its SD:
            :mod:`transrl_sumo.rl.transrl.policies`); alpha: its KL temperature (or "auto").
        beta: demand variation during training.
        seed: row k (episode k of the run) has episode seed seed + k; also seeds the learner
            and the teacher.
        n_envs: parallel SUMO workers.
        mismatch, mismatch_seed: CTM mismatch range and draw of the teacher's pre-DSO model
            (the comparison's: independent of the training seed).
        teacher_policy: the model policy imitated by the teacher, or ``best-of:P1,P2,...``:
            the candidate with the lowest mean TTT in SUMO on the check episodes
            (:mod:`transrl_sumo.rl.teacher_choice`, beyond the paper).
        so_solver: the SO solver of the teacher's pre-DSO and DSO candidates (the comparison's;
            SAC and PPO do not use it).
        warm_start: ``auto`` (TransRL: on; SAC, PPO: off), ``on`` or ``off``;
            warm_start_settings: how (:mod:`transrl_sumo.rl.warm_start`).
        checkpoint_episodes: checkpoint at the first round boundary at or after every
            multiple of this many episodes (module docstring).
        ue_check: compare every training episode with UE on the same seed afterwards.
        sumo_iterations: MSA iterations of the SUMO UE used by ``ue_check``.
        torch_threads: intra-op threads of the learner. 1 by default: with (64, 64) networks
            more threads only contend with the SUMO workers (measured: 48 ms per SAC update
            step with the default threads vs 10 ms with one, on 2 busy cores).
        fallback_distance: the safety fallback's trust region (TransRL), action units.
        incidents: the scenario's incidents applied in SUMO during the whole run.
        sumo_mode, guidance: SUMO's model (``micro`` / ``meso``) and where ratios apply
            (``departure`` / ``en-route``); None = the scenario's own (module docstring). A
            run records a value equal to the scenario's own as None (:func:`run_scenario`).
    """

    algo: str = setting("transrl", help="learner", choices=tuple(ALGORITHMS))
    episodes: int = setting(50, help="training episodes (all workers together)", low=1,
                            high=MAX_EPISODES)
    sigma: float = sigma_setting()
    sigma_kind: str = sigma_kind_setting()
    alpha: float | str = setting(DEFAULT_ALPHA, help="TransRL KL temperature, or 'auto' (dual "
                                 "descent on a KL target)", low=0.0, high=MAX_ALPHA,
                                 special=("auto",), parse=parse_alpha, metavar="A|auto",
                                 why="rewards are of order 1 per step")
    beta: float = beta_setting("demand variation during training")
    seed: int = seed_setting(0, help="episode k has seed seed + k; also seeds the learner "
                       "and the teacher")
    n_envs: int = setting(2, help="parallel SUMO workers", low=1, high=MAX_WORKERS)
    mismatch: tuple[float, float] | None = mismatch_setting(
        "CTM mismatch of the teacher's pre-DSO model: speeds and capacities scaled by "
        "1 +- U[LOW, HIGH]")
    mismatch_seed: int = mismatch_seed_setting(
        "seed of the CTM mismatch draw of the teacher's pre-DSO model (the comparison's)")
    teacher_policy: str = setting("pre-dso", help="the model policy imitated by the teacher, "
                                  "or best-of:P1,P2,... (beyond the paper): the candidate with "
                                  "the lowest mean TTT in SUMO on the teacher's check episodes",
                                  check=teacher_policy_problem, metavar="P")
    so_solver: str = so_solver_setting(
        "SO solver of the teacher's pre-DSO (and DSO) model on the CTM: msa, gradient or best")
    teacher: TeacherConfig = field(default_factory=TeacherConfig)
    warm_start: str = warm_start_setting()
    warm_start_settings: WarmStartConfig = field(default_factory=WarmStartConfig)
    checkpoint_episodes: int = setting(10, help="checkpoint every this many episodes", low=1,
                                       high=MAX_EPISODES, metavar="EPISODES")
    ue_check: bool = setting(True, help="compare every training episode with UE on the same "
                             "seed afterwards")
    sumo_iterations: int = sumo_iterations_setting(
        "MSA iterations of the SUMO UE used for the reliability check")
    max_restarts: int = setting(3, help="restarts after a SUMO worker died", low=0, high=100)
    torch_threads: int = setting(1, help="intra-op threads of the learner", low=1,
                                 high=MAX_WORKERS)
    fallback_distance: float | None = setting(
        None, help="safety fallback (TransRL): execute the teacher's action when the learner's "
        "is farther from it than this (max-norm, action units; rl/fallback.py)", low=0.0,
        high=1.0, metavar="D")
    incidents: tuple[str, ...] = incidents_setting()
    sumo_mode: str | None = sumo_mode_setting()
    guidance: str | None = guidance_setting()

    def __post_init__(self) -> None:
        validate(self)
        if self.fallback_distance is not None and self.algo != "transrl":
            raise SettingError(TrainConfig, "fallback_distance", "needs algo transrl (the "
                               f"trust region is around TransRL's teacher), got {self.algo}")

    @property
    def label(self) -> str:
        """Policy name in tables: ``transrl(sigma=0.1)`` (``sigma_sd=`` for a standard
        deviation; ``,alpha=...`` unless the default; ``,cold`` without warm start), ``sac``,
        ``ppo`` (``sac(warm)``, ``ppo(warm)`` with one); another teacher policy than pre-DSO
        adds ``,teacher=...`` (``best-of:pre-dso+ue`` for ``best-of:pre-dso,ue``: the label
        names a directory, and its commas separate options)."""
        if self.algo != "transrl":
            return f"{self.algo}(warm)" if self.warm_start == "on" else self.algo
        sigma = "sigma" if self.sigma_kind == "variance" else "sigma_sd"
        alpha = "" if self.alpha == TrainConfig.alpha else f",alpha={self.alpha}"
        safe = "" if self.fallback_distance is None else f",fallback={self.fallback_distance:g}"
        cold = ",cold" if self.warm_start == "off" else ""
        teacher = ("" if self.teacher_policy == TrainConfig.teacher_policy
                   else f",teacher={self.teacher_policy.replace(',', '+')}")
        return f"transrl({sigma}={self.sigma:g}{alpha}{safe}{cold}{teacher})"



class TrainingInterrupted(KeyboardInterrupt):
    """Training stopped on SIGTERM / SIGINT (after writing a checkpoint if one was due)."""


class _Interrupts:
    """SIGTERM and SIGINT handlers for the duration of :func:`train` (main thread only).

    While ``deferring`` (during learning) the first signal is only recorded in ``requested``;
    otherwise, and for a second signal, :class:`TrainingInterrupted` is raised at once.
    """

    SIGNALS = (signal.SIGTERM, signal.SIGINT)

    def __init__(self) -> None:
        self.requested: int | None = None
        self.deferring = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _Interrupts:
        if threading.current_thread() is threading.main_thread():
            for signum in self.SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc_info: object) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def _handle(self, signum: int, frame: object) -> None:
        if self.deferring and self.requested is None:
            self.requested = signum
            return
        raise TrainingInterrupted(f"stopped by {signal.Signals(signum).name}")

    @property
    def name(self) -> str:
        return signal.Signals(self.requested).name if self.requested else ""


class EpisodeLog(BaseCallback):
    """Records finished episodes (rows, episodes.csv, progress) and reports each consistent
    point: ``at_boundary(episodes)`` at the start of a rollout once a round has completed
    (SAC: after the step's transition is stored and trained on; PPO: after ``train()``)."""

    def __init__(self, out_dir: Path, rows: list[dict], progress: Callable[[int], None] | None,
                 at_boundary: Callable[[int], None]) -> None:
        super().__init__()
        self.out_dir = out_dir
        self.rows = rows
        self.progress = progress
        self.at_boundary = at_boundary
        self._returns = np.zeros(0)
        self._started = np.zeros(0)
        self._boundary = len(rows)

    def _on_training_start(self) -> None:
        n = self.training_env.num_envs
        self._returns = np.zeros(n)
        self._started = np.full(n, time.perf_counter())
        self._boundary = len(self.rows)

    def _on_rollout_start(self) -> None:
        episodes = len(self.rows)
        if episodes != self._boundary:
            if episodes % self.training_env.num_envs or self._returns.any():
                raise RuntimeError(f"rollout starts mid-round ({episodes} episodes): the "
                                   "workers are out of lockstep")
            self._boundary = episodes
            self.at_boundary(episodes)

    def _on_step(self) -> bool:
        self._returns += np.asarray(self.locals["rewards"], dtype=float)
        for i, (done, info) in enumerate(zip(self.locals["dones"], self.locals["infos"],
                                             strict=True)):
            if not done:
                continue
            now = time.perf_counter()
            self.rows.append({
                "episode": len(self.rows), "seed": int(info["episode_seed"]),
                "return": float(self._returns[i]), "ttt": float(info["ttt"]),
                "arrived": int(info["arrived"]), "vehicles": int(info["vehicles"]),
                "wall_seconds": now - float(self._started[i]),
                "overridden_steps": fallback.take_episode_overrides(self.model, i)})
            self._returns[i] = 0.0
            self._started[i] = now
            write_episodes(self.out_dir, self.rows)
            if self.progress is not None:
                self.progress(len(self.rows))
        return True


def write_episodes(out_dir: Path, rows: list[dict]) -> None:
    atomic_write_text(out_dir / "episodes.csv", pd.DataFrame(rows).to_csv(index=False))


# -- rounds and checkpoint schedule ------------------------------------------------------------


def episodes_per_boundary(config: TrainConfig, choice: AlgorithmChoice) -> int:
    """Episodes between two consistent points: a round of ``n_envs`` episodes; PPO: a rollout
    of ``n_envs * episodes_per_update`` episodes."""
    if config.algo == "ppo":
        return config.n_envs * choice.ppo.episodes_per_update
    return config.n_envs


def planned_episodes(config: TrainConfig, choice: AlgorithmChoice) -> int:
    """``config.episodes`` rounded up to whole rounds (PPO: rollouts)."""
    unit = episodes_per_boundary(config, choice)
    return -(-config.episodes // unit) * unit


def target_episodes(config: TrainConfig) -> int:
    """The episodes a run of ``config`` trains: :func:`planned_episodes` of its learner."""
    return planned_episodes(config, _choice(config))


def checkpoint_due(saved: int, episodes: int, every: int) -> bool:
    """Whether the boundary after ``episodes`` episodes gets a checkpoint, the last one having
    been written after ``saved``: the first boundary at or after each multiple of ``every``."""
    return episodes // every > saved // every


# -- the run record (config.json) and the finished marker --------------------------------------


def run_record(scenario_dir: Path, scenario: Scenario, config: TrainConfig,
               choice: AlgorithmChoice) -> dict:
    """What config.json holds, as it reads back from JSON: the scenario's directory, name and
    content hashes (``scenario_fingerprint`` and ``truth_fingerprint``, :mod:`~transrl_sumo.
    scenario.fingerprint`), the configuration and the algorithm's settings."""
    return json.loads(json.dumps({
        "network": str(scenario_dir), "scenario": scenario.name,
        FINGERPRINT: scenario_fingerprint(scenario),
        TRUTH_FINGERPRINT: truth_fingerprint(scenario), "label": config.label,
        "train": asdict(config), "algorithm": asdict(choice)}, default=str))


def _flatten(record: dict, prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in record.items():
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


#: Sections of the record's ``algorithm`` that one learner does not use: a change of PPO's
#: hyperparameters leaves a finished SAC or TransRL run valid, and the other way round.
UNUSED_SECTIONS = {"ppo": ("algorithm.off_policy.", "algorithm.alpha", "train.so_solver"),
                   "sac": ("algorithm.ppo.", "train.so_solver"),
                   "transrl": ("algorithm.ppo.",)}

#: What a record written before a setting existed means by its absence (as it reads back from
#: JSON): the setting's default, today's behaviour then. A setting whose default is None needs
#: no entry (absent reads as None).
RECORD_DEFAULTS: dict[str, Any] = {"train.incidents": [], "train.sumo_mode": None,
                                   "train.guidance": None, "train.so_solver": "msa",
                                   "train.teacher.check_episodes":
                                       TeacherConfig.check_episodes}


def record_differences(saved: dict, record: dict, allowed: frozenset[str]) -> list[str]:
    """``"field: X there, Y here"`` for every difference outside ``train.<allowed>`` (the
    derived ``label`` and ``reward`` left out: the reward follows from scenario and beta, and a
    continued run keeps its checkpoint's; the hyperparameters of the other learners left out:
    :data:`UNUSED_SECTIONS`; a key missing from either record reads as its
    :data:`RECORD_DEFAULTS` entry). The scenario is compared by its content hash
    (``scenario_fingerprint``), not by the directory it was read from; a record without one (older
    runs) by its directory. A learner that uses no CTM (:data:`MODEL_FREE_ALGOS`) is compared by
    what SUMO simulates (``truth_fingerprint``) when both records have it: a re-calibration of
    the model keeps its runs."""
    old, new = {**RECORD_DEFAULTS, **_flatten(saved)}, {**RECORD_DEFAULTS, **_flatten(record)}
    skip = {f"train.{name}" for name in allowed} | {"label"}
    if FINGERPRINT in old and FINGERPRINT in new:  # the same scenario by content: a study
        skip.add("network")  # moved to another checkout or machine still resumes
    elif FINGERPRINT not in old:  # a record from before the fingerprint: by its path
        skip.add(FINGERPRINT)
    if TRUTH_FINGERPRINT in old and TRUTH_FINGERPRINT in new:
        if new.get("train.algo") in MODEL_FREE_ALGOS:
            skip.add(FINGERPRINT)
    else:  # a record from before the truth fingerprint: by the whole scenario
        skip.add(TRUTH_FINGERPRINT)
    unused = UNUSED_SECTIONS.get(str(new.get("train.algo")), ())
    return [f"{key}: {old.get(key)!r} there, {new.get(key)!r} here"
            for key in sorted(set(old) | set(new))
            if key not in skip and not key.startswith(("reward.", *unused))
            and old.get(key) != new.get(key)]


def _read_record(path: Path) -> dict:
    try:
        record = json.loads(path.read_text())
        if not isinstance(record, dict) or not isinstance(record.get("train"), dict):
            raise ValueError("not a run record")
    except (ValueError, UnicodeDecodeError) as exc:
        raise CheckpointError(path, f"damaged ({' '.join(str(exc).split())[:80]}); train "
                                    "into another --out or delete the run") from None
    return record


def check_resumable(out_dir: Path, record: dict) -> None:
    """Refuse (one line) to resume a run whose config.json records another configuration."""
    path = out_dir / CONFIG
    if not path.exists():
        return
    differences = record_differences(_read_record(path), record, RESUMABLE_CHANGES)
    if differences:
        more = f"; and {len(differences) - 3} more" if len(differences) > 3 else ""
        raise UsageError(f"--resume: {path} records another run ({'; '.join(differences[:3])}"
                         f"{more}); resume it with the same options or train into another "
                         "--out")


def finished_table(out_dir: Path, record: dict) -> pd.DataFrame | None:
    """The episodes table of a run finished with this configuration, else None (also when
    its marker or table is damaged: the run is then finished again from its checkpoint)."""
    marker = out_dir / FINISHED
    if not marker.is_file() or not (out_dir / "model.zip").is_file():
        return None
    try:
        saved = json.loads(marker.read_text())
        episodes = pd.read_csv(out_dir / "episodes.csv")
        if record_differences(saved["config"], record, BOOKKEEPING) \
                or len(episodes) != int(saved["episodes"]):
            return None
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return episodes


def run_status(out_dir: Path | str, network: str | Path, config: TrainConfig
               ) -> tuple[list[str], bool]:
    """(what a run in ``out_dir`` records differently from ``config`` in the settings a resume
    cannot change (:func:`record_differences`; a damaged config.json counts as a difference;
    empty if there is no run there), whether it is finished with exactly this configuration),
    from one reading of the scenario."""
    out_dir = Path(out_dir)
    scenario_dir = scenario_directory(network)
    scenario, config = run_scenario(scenario_dir, config)
    record = run_record(scenario_dir, scenario, config, _choice(config))
    differences: list[str] = []
    if (out_dir / CONFIG).is_file():
        try:
            differences = record_differences(_read_record(out_dir / CONFIG), record,
                                             RESUMABLE_CHANGES)
        except CheckpointError as exc:
            differences = [str(exc)]
    return differences, not differences and finished_table(out_dir, record) is not None


def is_finished(out_dir: Path | str, network: str | Path, config: TrainConfig) -> bool:
    """Whether ``out_dir`` holds a run finished with exactly this configuration."""
    return run_status(out_dir, network, config)[1]


def superseded_by(out_dir: Path | str, network: str | Path, config: TrainConfig) -> list[str]:
    """What a run in ``out_dir`` records differently from ``config`` in the settings a resume
    cannot change (:func:`run_status`)."""
    return run_status(out_dir, network, config)[0]


def run_scenario(scenario_dir: Path, config: TrainConfig) -> tuple[Scenario, TrainConfig]:
    """The scenario as the run simulates it (``config.sumo_mode`` and ``guidance`` applied) and
    the configuration as the run records it: a mode equal to the scenario's own is recorded as
    None, so ``--sumo-mode micro`` on a micro scenario is the same run as no flag.

    Raises:
        SettingError: (field ``incidents``) an incident the scenario lacks, or one SUMO's meso
            model cannot apply.
        UsageError: en-route guidance that cannot watch a decision edge.
    """
    own = resolve_scenario(scenario_dir)
    sumo_mode, guidance = own_settings_as_none(own, config.sumo_mode, config.guidance)
    config = replace(config, sumo_mode=sumo_mode, guidance=guidance)
    scenario = simulated_scenario(own, config.sumo_mode, config.guidance)
    problem = incident_problem(scenario, config.incidents)
    if problem is not None:
        raise SettingError(TrainConfig, "incidents", problem)
    return scenario, config


def run_env_config(reward: RewardReference, config: TrainConfig) -> EnvConfig:
    """The EnvConfig of every SUMO episode the run learns from: its reward, beta, incidents."""
    return reward.env_config(beta=config.beta, incidents=config.incidents)


def _choice(config: TrainConfig) -> AlgorithmChoice:
    return AlgorithmChoice(algo=config.algo,
                           alpha=config.alpha if config.algo == "transrl" else "auto")


def _remove_run_files(out_dir: Path, store: CheckpointStore) -> None:
    for name in RUN_FILES:
        (out_dir / name).unlink(missing_ok=True)
    store.clear()
    shutil.rmtree(out_dir / "tensorboard", ignore_errors=True)


# -- train -------------------------------------------------------------------------------------


def train(network: str | Path, config: TrainConfig, out_dir: Path | str,
          resume: bool = False, progress: Callable[[int], None] | None = None,
          backend: Backend = LOCAL) -> pd.DataFrame:
    """Train (or resume) a run; returns the episodes table (see the module docstring).

    ``backend``: where the SUMO workers run (local subprocesses or Ray actors); the same
    seeds give the same run on both.

    ``resume=False`` starts over, removing an earlier run's files from ``out_dir``.
    ``resume=True`` continues from the last checkpoint (or starts fresh if there is none),
    returns a finished run's table at once, and may raise the episode target.

    Raises:
        UsageError: resuming with another configuration, or below the episodes already done.
        CheckpointError: a damaged checkpoint or config.json (nothing is written).
        TrainingInterrupted: on SIGTERM / SIGINT.
    """
    import torch as th

    th.set_num_threads(config.torch_threads)
    out_dir = Path(out_dir)
    scenario_dir = scenario_directory(network)
    scenario, config = run_scenario(scenario_dir, config)  # before --out: refused, no folder
    choice = _choice(config)
    record = run_record(scenario_dir, scenario, config, choice)
    store = CheckpointStore(out_dir / "checkpoints")
    target = planned_episodes(config, choice)
    checkpoint = None
    if resume:
        check_resumable(out_dir, record)
        finished = finished_table(out_dir, record)
        if finished is not None:
            return finished
        checkpoint = _resumable_checkpoint(store, target, scenario.timing.intervals)
    if backend.uses_ray:
        connect(backend)  # an unreachable cluster is refused before --out is made
    def resumable() -> bool:
        return store.exists() or (out_dir / "model.zip").exists()

    with removed_on_failure(out_dir, keep=resumable):  # no empty --out this call created
        check_output_dir(out_dir, "--out")
        if checkpoint is None:
            _remove_run_files(out_dir, store)
        else:
            (out_dir / FINISHED).unlink(missing_ok=True)
        try:
            with _Interrupts() as interrupts:
                reward = run_reward(scenario, config, checkpoint)  # Fbar before learning
                record["reward"] = reward.as_record()
                atomic_write_text(out_dir / CONFIG, json.dumps(record, indent=2))
                if checkpoint is None or checkpoint.episodes < target:
                    teacher = (prepare_teacher(scenario, config,  # rl/warm_start.py
                                               run_env_config(reward, config))
                               if needs_teacher(config) and checkpoint is None else None)
                    run = _Run(scenario, config, choice, out_dir, store, target,
                               scenario.timing.intervals, progress, interrupts, reward=reward,
                               backend=backend)
                    checkpoint = run.learn(checkpoint, teacher)
                return _finish(scenario, config, out_dir, checkpoint, record)
        except BaseException:
            if not resumable():
                _remove_run_files(out_dir, store)  # nothing to resume: no stray config.json
            raise


def _resumable_checkpoint(store: CheckpointStore, target: int,
                          steps_per_episode: int) -> Checkpoint | None:
    checkpoint = store.latest()
    if checkpoint is None:
        return None
    if checkpoint.timesteps != checkpoint.episodes * steps_per_episode:
        raise CheckpointError(checkpoint.directory / "state.json",
                              f"{checkpoint.timesteps} timesteps for {checkpoint.episodes} "
                              f"episodes of {steps_per_episode} steps: not a round boundary")
    if checkpoint.episodes > target:
        raise SettingError(TrainConfig, "episodes",
                           f"must be at least {checkpoint.episodes} to resume the run in "
                           f"{store.root.parent}, which has that many (a resume can only extend "
                           f"a run), got {target}")
    return checkpoint


@dataclass
class _Run:
    """The learning part of :func:`train`: workers, model, checkpoints, recovery."""

    scenario: Scenario  # as simulated (run_scenario)
    config: TrainConfig
    choice: AlgorithmChoice
    out_dir: Path
    store: CheckpointStore
    target: int  # episodes
    steps_per_episode: int
    progress: Callable[[int], None] | None
    interrupts: _Interrupts
    reward: RewardReference  # the run's Fbar and N, the same in every worker
    backend: Backend = LOCAL

    def learn(self, checkpoint: Checkpoint | None, teacher: Any) -> Checkpoint:
        """Train up to the target from ``checkpoint`` (None: from the start); returns the final
        checkpoint. Signals are deferred to the next boundary meanwhile; a SUMO worker that
        dies is replaced by the vector env, which replays its episode (nothing is lost or
        repeated), at most ``max_restarts`` times in the run."""
        self.interrupts.deferring = True
        try:
            return self._attempt(checkpoint, teacher)
        finally:
            self.interrupts.deferring = False

    def _attempt(self, checkpoint: Checkpoint | None, teacher: Any) -> Checkpoint:
        config = self.config
        first_round = checkpoint.episodes // config.n_envs if checkpoint else 0
        vec = None
        try:
            vec = make_vec_env(self.scenario, config.n_envs, run_env_config(self.reward, config),
                               seed=config.seed, first_round=first_round,
                               backend=self.backend, max_restarts=config.max_restarts)
            if checkpoint is None:
                model = make_model(self.choice, vec, self.steps_per_episode, config.seed,
                                   teacher.teacher if teacher else None,
                                   tensorboard_log=str(self.out_dir / "tensorboard"))
                if teacher is not None:  # warm start, teacher.json: rl/warm_start.py
                    start_from_teacher(model, teacher, config, self.out_dir)
                rows: list[dict] = []
            else:
                model, rows = _restore(checkpoint, vec, config.algo)
            fallback.enable(model, config.fallback_distance)  # rl/fallback.py
            saved = [checkpoint]

            def save() -> Checkpoint:
                episodes = len(rows)
                if model.num_timesteps != episodes * self.steps_per_episode:
                    raise RuntimeError(f"checkpoint after {episodes} episodes at "
                                       f"{model.num_timesteps} timesteps")
                check_worker_rewards(vec.env_method("reward_definition"),  # fails if a
                                     self.reward)                          # worker died
                saved[0] = self.store.write(model, episodes, self.reward.as_record(), rows)
                return saved[0]

            def at_boundary(episodes: int) -> None:
                last = saved[0].episodes if saved[0] else 0
                if self.interrupts.requested or checkpoint_due(last, episodes,
                                                               config.checkpoint_episodes):
                    save()
                self._stop_if_requested(episodes)

            remaining = self.target * self.steps_per_episode - model.num_timesteps
            model.learn(remaining, callback=EpisodeLog(self.out_dir, rows, self.progress,
                                                       at_boundary),
                        reset_num_timesteps=checkpoint is None, tb_log_name=config.algo)
            final = save()
            self._stop_if_requested(len(rows))
            return final
        finally:
            if vec is not None:
                close_quietly(vec)

    def _stop_if_requested(self, episodes: int) -> None:
        if self.interrupts.requested:
            log.warning("%s: stopped after %d episodes with a checkpoint; continue with "
                        "--resume", self.interrupts.name, episodes)
            raise TrainingInterrupted(f"stopped by {self.interrupts.name} after {episodes} "
                                      "episodes (checkpoint written)")


_LOAD_ERRORS = (ValueError, KeyError, TypeError, AttributeError, RuntimeError, EOFError,
                pickle.UnpicklingError, zipfile.BadZipFile)


def _restore(checkpoint: Checkpoint, vec: Any, algo: str) -> tuple[Any, list[dict]]:
    """The model (with replay buffer and RNG states) and rows of ``checkpoint`` (its reward
    baseline is the run's: :func:`run_reward`)."""
    try:
        model = ALGORITHMS[algo].load(checkpoint.model_path, env=vec, device="cpu")
        if checkpoint.replay_buffer_path is not None:
            model.load_replay_buffer(checkpoint.replay_buffer_path)
        rng = checkpoint.rng_state()
        rows = checkpoint.rows()
    except _LOAD_ERRORS as exc:
        raise CheckpointError(checkpoint.directory, f"cannot be loaded ({type(exc).__name__}: "
                                                    f"{' '.join(str(exc).split())[:80]})") \
            from None
    if model.num_timesteps != checkpoint.timesteps:
        raise CheckpointError(checkpoint.directory, "model does not match state.json")
    restore_rng(model, rng)  # after load: SB3 re-seeds every generator there
    return model, rows


def run_reward(scenario: Scenario, config: TrainConfig,
               checkpoint: Checkpoint | None) -> RewardReference:
    """The run's reward (Fbar and N): estimated from reference rollouts before learning
    (:func:`~transrl_sumo.policies.reward_reference.reward_reference`, cached; on ``scenario``
    as simulated, with the run's incidents), or the
    checkpoint's when a run continues (it keeps the reward it was trained with).

    Raises:
        CheckpointError: if the checkpoint has no readable reward record (e.g. it was written
            before the stationary baseline existed).
    """
    if checkpoint is None:
        return reward_reference(scenario, config.beta, config.incidents)
    try:
        return RewardReference.from_record(checkpoint.reward())
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(checkpoint.directory / REWARD,
                              f"cannot be read ({type(exc).__name__}); a checkpoint needs the "
                              "run's reward baseline: train into another --out") from None


def check_worker_rewards(definitions: list[dict], reward: RewardReference) -> None:
    """Every worker's :meth:`~transrl_sumo.sumo.env.RoutingEnv.reward_definition` must be the
    run's Fbar and N (a bug otherwise)."""
    for i, definition in enumerate(definitions):
        if definition["baseline"] != list(reward.baseline) or definition["scale"] != reward.scale:
            raise RuntimeError(f"SUMO worker {i} has another reward baseline or scale than the "
                               "run")


def _finish(scenario: Scenario, config: TrainConfig, out_dir: Path, checkpoint: Checkpoint,
            record: dict) -> pd.DataFrame:
    """The run's outputs from its final checkpoint; ``finished.json`` last."""
    with atomic_path(out_dir / "model.zip", suffix=".zip") as tmp:
        shutil.copyfile(checkpoint.model_path, tmp)
    atomic_write_text(out_dir / "reward_baseline.json", json.dumps(checkpoint.reward()))
    episodes = pd.DataFrame(checkpoint.rows())
    if config.ue_check and len(episodes):
        episodes = add_ue_comparison(scenario, episodes, config)
    write_episodes(out_dir, episodes.to_dict("records"))
    steps = scenario.timing.intervals
    atomic_write_text(out_dir / FINISHED, json.dumps({
        "episodes": len(episodes), "timesteps": checkpoint.timesteps,
        "checkpoint": checkpoint.directory.name,
        "sumo_episodes": sumo_episode_counts(config, _choice(config), steps, len(episodes)),
        "config": record}, indent=2))
    return episodes


def close_quietly(vec: Any) -> None:
    """Close a vector env (its workers stop even if one is already dead)."""
    vec.close()


def add_ue_comparison(scenario: Scenario, episodes: pd.DataFrame,
                      config: TrainConfig) -> pd.DataFrame:
    """Add ``ue_ttt`` and ``worse_than_ue``: UE run on every training seed (cached, shared), on
    ``scenario`` as simulated and with the run's incidents."""
    ue = ue_ttt_per_seed(scenario, episodes["seed"], config.beta, config.sumo_iterations,
                         config.incidents)
    episodes = episodes.copy()
    episodes["ue_ttt"] = [ue[int(seed)] for seed in episodes["seed"]]
    episodes["worse_than_ue"] = episodes["ttt"] > episodes["ue_ttt"]
    return episodes
