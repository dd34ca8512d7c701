"""Training a learner on the SUMO environment: workers, checkpoints, resume, episode log.

``train(scenario, TrainConfig(...), out_dir)`` writes into ``out_dir``:

* ``config.json`` — the exact configuration (and hyperparameters) of the run;
* ``teacher.pt`` / ``teacher.json`` — TransRL's teacher with its imitation MSE;
* ``episodes.csv`` — one row per training episode: episode, seed, return, ttt (veh·s), arrived,
  vehicles, wall_seconds; after training, ``ue_ttt`` and ``worse_than_ue`` (the episode's TTT
  above the no-control UE's on the same demand and SUMO seed: training-time reliability);
* ``model.zip``, ``reward_baseline.json`` (the env-owned running means, one per worker);
* ``checkpoints/`` — the last checkpoint (model, replay buffer, reward baselines, progress),
  written every ``checkpoint_episodes`` episodes; ``resume=True`` continues from it. A SUMO
  worker that dies mid-run (the vector env raises EOFError / BrokenPipeError) is recovered
  the same way, up to ``max_restarts`` times, so the run is not lost.
"""

from __future__ import annotations

import json
import pickle
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from stable_baselines3.common.callbacks import BaseCallback

from transrl_sumo.assignment import mismatch_setting, sumo_iterations_setting
from transrl_sumo.demand import beta_setting
from transrl_sumo.io import atomic_write_text
from transrl_sumo.policies import POLICY_SPECS, AssignmentContext, make_policy
from transrl_sumo.policies.ue_reference import ue_ttt_per_seed
from transrl_sumo.rl.baselines import ALGORITHMS, AlgorithmChoice, make_model
from transrl_sumo.rl.teacher import (
    TeacherConfig,
    collect_imitation_data,
    fit_teacher,
    load_teacher,
    save_teacher,
    sigma_setting,
)
from transrl_sumo.rl.vec_env import make_vec_env
from transrl_sumo.scenario.registry import resolve_scenario, scenario_directory
from transrl_sumo.settings import MAX_EPISODES, MAX_WORKERS, seed_setting, setting, validate
from transrl_sumo.sumo.env import EnvConfig, RoutingEnv

WORKER_FAILURES = (EOFError, BrokenPipeError, ConnectionResetError)


#: Largest fixed KL temperature: rewards are of order 1 per step, so beyond it the reward is
#: negligible next to the KL term and the learner only copies the teacher.
MAX_ALPHA = 100.0


def parse_alpha(text: str) -> float | str:
    """``"auto"`` -> "auto", else the number (its range is checked by :class:`TrainConfig`).

    Raises:
        ValueError: if the text is neither.
    """
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"must be a number or 'auto', got {text!r}") from None


def teacher_policy_problem(value: Any) -> str | None:
    """A settings ``check``: a model-free or model policy of :data:`POLICY_SPECS`."""
    names = [spec for spec in POLICY_SPECS if not spec.startswith("constant:")]
    if isinstance(value, str) and (value in names or value.startswith("constant:")):
        return None
    return f"must be one of {', '.join(names)} or constant:R1,R2,..., got {value!r}"


@dataclass(frozen=True)
class TrainConfig:
    """One training run.

    Attributes:
        algo: ``transrl``, ``sac`` or ``ppo``.
        episodes: training episodes (all workers together).
        sigma: TransRL's unreliability parameter; alpha: its KL temperature (or "auto").
        beta: demand variation during training.
        seed: seeds workers (seed + i), the learner and the teacher.
        n_envs: parallel SUMO workers.
        mismatch: CTM mismatch range of the teacher's pre-DSO model.
        teacher_policy: the model policy imitated by the teacher.
        checkpoint_episodes: checkpoint period.
        ue_check: compare every training episode with UE on the same seed afterwards.
        sumo_iterations: MSA iterations of the SUMO UE used by ``ue_check``.
        torch_threads: intra-op threads of the learner. 1 by default: with (64, 64) networks
            more threads only contend with the SUMO workers (measured: 48 ms per SAC update
            step with the default threads vs 10 ms with one, on 2 busy cores).
    """

    algo: str = setting("transrl", help="learner", choices=tuple(ALGORITHMS))
    episodes: int = setting(50, help="training episodes (all workers together)", low=1,
                            high=MAX_EPISODES)
    sigma: float = sigma_setting()
    alpha: float | str = setting(0.1, help="TransRL KL temperature, or 'auto' (dual descent on "
                                 "a KL target)", low=0.0, high=MAX_ALPHA, special=("auto",),
                                 parse=parse_alpha, metavar="A|auto",
                                 why="rewards are of order 1 per step")
    beta: float = beta_setting("demand variation during training")
    seed: int = seed_setting(0, help="seeds the workers (seed + i), the learner and the teacher")
    n_envs: int = setting(2, help="parallel SUMO workers", low=1, high=MAX_WORKERS)
    mismatch: tuple[float, float] | None = mismatch_setting(
        "CTM mismatch of the teacher's pre-DSO model: speeds and capacities scaled by "
        "1 +- U[LOW, HIGH]")
    teacher_policy: str = setting("pre-dso", help="the model policy imitated by the teacher",
                                  check=teacher_policy_problem)
    teacher: TeacherConfig = field(default_factory=TeacherConfig)
    checkpoint_episodes: int = setting(10, help="checkpoint every this many episodes", low=1,
                                       high=MAX_EPISODES, metavar="EPISODES")
    ue_check: bool = setting(True, help="compare every training episode with UE on the same "
                             "seed afterwards")
    sumo_iterations: int = sumo_iterations_setting(
        "MSA iterations of the SUMO UE used for the reliability check")
    max_restarts: int = setting(3, help="restarts after a SUMO worker died", low=0, high=100)
    torch_threads: int = setting(1, help="intra-op threads of the learner", low=1,
                                 high=MAX_WORKERS)

    def __post_init__(self) -> None:
        validate(self)

    @property
    def label(self) -> str:
        """Policy name in tables: ``transrl(sigma=0.1)`` (``,alpha=...`` unless the default),
        ``sac``, ``ppo``."""
        if self.algo != "transrl":
            return self.algo
        alpha = "" if self.alpha == TrainConfig.alpha else f",alpha={self.alpha}"
        return f"transrl(sigma={self.sigma:g}{alpha})"


class EpisodeLog(BaseCallback):
    """Records finished episodes, writes episodes.csv, checkpoints, drives a progress bar."""

    def __init__(self, out_dir: Path, rows: list[dict], checkpoint: Callable[[], None],
                 checkpoint_episodes: int, progress: Callable[[int], None] | None) -> None:
        super().__init__()
        self.out_dir = out_dir
        self.rows = rows
        self.checkpoint = checkpoint
        self.checkpoint_episodes = checkpoint_episodes
        self.progress = progress
        self._returns: np.ndarray | None = None
        self._started: np.ndarray | None = None

    def _on_step(self) -> bool:
        n = self.training_env.num_envs
        if self._returns is None:
            self._returns = np.zeros(n)
            self._started = np.full(n, time.perf_counter())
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
                "wall_seconds": now - float(self._started[i])})
            self._returns[i] = 0.0
            self._started[i] = now
            write_episodes(self.out_dir, self.rows)
            if self.progress is not None:
                self.progress(len(self.rows))
            if len(self.rows) % self.checkpoint_episodes == 0:
                self.checkpoint()
        return True


def write_episodes(out_dir: Path, rows: list[dict]) -> None:
    atomic_write_text(out_dir / "episodes.csv", pd.DataFrame(rows).to_csv(index=False))


def build_teacher(scenario_dir: Path, config: TrainConfig, out_dir: Path) -> Any:
    """Imitate the model policy in SUMO (in this process) and save the teacher."""
    scenario = resolve_scenario(scenario_dir)
    context = AssignmentContext(mismatch=config.mismatch, mismatch_seed=config.seed)
    policy = make_policy(config.teacher_policy, scenario, context)
    env = RoutingEnv(scenario, EnvConfig(beta=config.beta))
    try:
        teacher_config = replace(config.teacher, sigma=config.sigma, seed=config.seed)
        data = collect_imitation_data(env, policy, teacher_config)
    finally:
        env.close()
    teacher, mse = fit_teacher(data, env.action_space.low, env.action_space.high,
                               teacher_config)
    save_teacher(teacher, out_dir / "teacher.pt", mse, teacher_config, config.teacher_policy)
    return teacher


def train(network: str | Path, config: TrainConfig, out_dir: Path | str,
          resume: bool = False, progress: Callable[[int], None] | None = None) -> pd.DataFrame:
    """Train (or resume) a run; returns the episodes table."""
    import torch as th

    th.set_num_threads(config.torch_threads)
    out_dir = Path(out_dir)
    scenario_dir = scenario_directory(network)
    scenario = resolve_scenario(scenario_dir)
    steps_per_episode = scenario.timing.intervals
    checkpoints = out_dir / "checkpoints"
    state_file = checkpoints / "state.json"
    if resume and not state_file.exists():
        resume = False  # nothing to resume: start fresh
    out_dir.mkdir(parents=True, exist_ok=True)
    choice = AlgorithmChoice(algo=config.algo,
                             alpha=config.alpha if config.algo == "transrl" else "auto")
    atomic_write_text(out_dir / "config.json", json.dumps({
        "network": str(scenario_dir), "scenario": scenario.name, "label": config.label,
        "train": asdict(config), "algorithm": asdict(choice)}, indent=2, default=str))

    teacher = None
    if config.algo == "transrl":
        teacher = (load_teacher(out_dir / "teacher.pt") if resume
                   and (out_dir / "teacher.pt").exists()
                   else build_teacher(scenario_dir, config, out_dir))

    rows: list[dict] = []
    total_steps = config.episodes * steps_per_episode
    restarts = 0
    while True:
        if resume:
            state = json.loads(state_file.read_text())
            rows = pd.read_csv(out_dir / "episodes.csv").to_dict("records")[:state["episodes"]]
        vec = make_vec_env(scenario_dir, config.n_envs, EnvConfig(beta=config.beta),
                           seed=config.seed + len(rows))
        try:
            if resume:
                model = ALGORITHMS[config.algo].load(checkpoints / "model.zip", env=vec,
                                                     device="cpu")
                if (checkpoints / "replay_buffer.pkl").exists():
                    model.load_replay_buffer(checkpoints / "replay_buffer.pkl")
                baselines = pickle.loads((checkpoints / "reward_baselines.pkl").read_bytes())
                for i, state_i in enumerate(baselines[:vec.num_envs]):
                    vec.env_method("load_reward_baseline", state_i, indices=[i])
            else:
                model = make_model(choice, vec, steps_per_episode, config.seed, teacher,
                                   tensorboard_log=str(out_dir / "tensorboard"))

            def checkpoint(model: Any = model, vec: Any = vec, rows: list = rows) -> None:
                save_checkpoint(model, vec, checkpoints, len(rows))

            callback = EpisodeLog(out_dir, rows, checkpoint, config.checkpoint_episodes,
                                  progress)
            remaining = max(total_steps - model.num_timesteps, 0)
            if remaining > 0:
                model.learn(remaining, callback=callback, reset_num_timesteps=not resume,
                            tb_log_name=config.algo)
            model.save(out_dir / "model.zip")
            atomic_write_text(out_dir / "reward_baseline.json",
                              json.dumps(vec.env_method("reward_baseline_state")))
            break
        except WORKER_FAILURES:
            # a SUMO worker died: continue from the last checkpoint (or start over if none)
            restarts += 1
            if restarts > config.max_restarts:
                raise
            resume = state_file.exists()
            if not resume:
                rows = []
        finally:
            close_quietly(vec)
    episodes = pd.DataFrame(rows)
    if config.ue_check and len(episodes):
        episodes = add_ue_comparison(scenario_dir, episodes, config)
    write_episodes(out_dir, episodes.to_dict("records"))
    return episodes


def close_quietly(vec: Any) -> None:
    """Close a vector env even if one of its workers is already dead."""
    try:
        vec.close()
    except (*WORKER_FAILURES, OSError):
        for process in getattr(vec, "processes", []):
            process.kill()


def save_checkpoint(model: Any, vec: Any, checkpoints: Path, episodes: int) -> None:
    """Model, replay buffer, reward baselines and progress, each written atomically; the
    progress file is written last, so a checkpoint interrupted half-way is never used."""
    checkpoints.mkdir(parents=True, exist_ok=True)
    baselines = vec.env_method("reward_baseline_state")  # first: fails if a worker died
    model.save(checkpoints / "model.tmp.zip")
    (checkpoints / "model.tmp.zip").replace(checkpoints / "model.zip")
    if hasattr(model, "save_replay_buffer"):
        model.save_replay_buffer(checkpoints / "replay_buffer.tmp.pkl")
        (checkpoints / "replay_buffer.tmp.pkl").replace(checkpoints / "replay_buffer.pkl")
    tmp = checkpoints / "reward_baselines.tmp.pkl"
    tmp.write_bytes(pickle.dumps(baselines))
    tmp.replace(checkpoints / "reward_baselines.pkl")
    atomic_write_text(checkpoints / "state.json", json.dumps(
        {"episodes": episodes, "timesteps": int(model.num_timesteps)}))


def add_ue_comparison(scenario_dir: Path, episodes: pd.DataFrame,
                      config: TrainConfig) -> pd.DataFrame:
    """Add ``ue_ttt`` and ``worse_than_ue``: UE run on every training seed (cached, shared)."""
    scenario = resolve_scenario(scenario_dir)
    ue = ue_ttt_per_seed(scenario, episodes["seed"], config.beta, config.sumo_iterations)
    episodes = episodes.copy()
    episodes["ue_ttt"] = [ue[int(seed)] for seed in episodes["seed"]]
    episodes["worse_than_ue"] = episodes["ttt"] > episodes["ue_ttt"]
    return episodes
