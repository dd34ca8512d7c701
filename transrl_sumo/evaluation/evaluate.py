"""Evaluation on common random demand: every policy x the same episode seeds, in parallel.

Episodes run in worker processes (``forkserver``), each holding one SUMO environment and the
policies it was asked for. Assignment-based policies are solved once in the parent first, so
workers only read the cache. Results: ``episodes.csv`` (one row per policy and episode),
``summary.csv`` / ``summary.md`` (mean, SD, CVaR, CTTRaR against ``ue``), ``ttt.png`` and
``policy_evolution.png``, all written atomically into the output directory.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from transrl_sumo.evaluation.metrics import summarise_policies
from transrl_sumo.evaluation.plots import plot_policy_evolution, plot_ttt_distribution
from transrl_sumo.evaluation.tables import write_summary
from transrl_sumo.io import atomic_write_text
from transrl_sumo.policies import AssignmentContext
from transrl_sumo.policies.rollout import run_episode
from transrl_sumo.rl.learned import policy_from_spec
from transrl_sumo.scenario.registry import resolve_scenario, scenario_directory
from transrl_sumo.sumo.env import EnvConfig, RoutingEnv


@dataclass(frozen=True)
class EvaluationConfig:
    """An evaluation.

    Attributes:
        policies: policy specifications (see ``transrl-sumo simulate --policy``).
        episodes: episodes per policy; seeds ``seed .. seed + episodes - 1`` for all.
        beta: demand variation; incidents: scenario incidents applied in SUMO.
        workers: parallel worker processes.
        context: settings of the assignment-based policies (mismatch, iterations).
    """

    policies: tuple[str, ...]
    episodes: int = 100
    seed: int = 1000
    beta: float = 0.1
    incidents: tuple[str, ...] = ()
    workers: int = 2
    context: AssignmentContext = AssignmentContext()


@dataclass
class _Worker:
    """Per-process state of a worker: its environment and the policies built so far."""

    env: RoutingEnv | None = None
    policies: dict | None = None


_WORKER = _Worker()  # one per worker process (holds its libsumo simulation)


def _init_worker(network: str, config: EvaluationConfig) -> None:
    import torch as th

    th.set_num_threads(1)  # tiny policy networks; the worker's time is SUMO's
    scenario = resolve_scenario(network)
    _WORKER.env = RoutingEnv(scenario, EnvConfig(beta=config.beta, incidents=config.incidents))
    _WORKER.policies = {spec: policy_from_spec(spec, scenario, config.context)
                        for spec in config.policies}


def _run(task: tuple[str, int, int]) -> dict:
    spec, episode, seed = task
    assert _WORKER.env is not None and _WORKER.policies is not None
    result = run_episode(_WORKER.env, _WORKER.policies[spec], seed, episode)
    row = result.as_dict()
    row["spec"] = spec
    row["first_path_ratio"] = [float(r) for r in result.first_path_ratio]
    return row


def evaluate(network: str | Path, config: EvaluationConfig, out_dir: Path | str,
             progress: Callable[[int], None] | None = None) -> pd.DataFrame:
    """Run the evaluation and write its tables and plots; returns the episodes table."""
    out_dir = Path(out_dir)
    directory = scenario_directory(network)
    scenario = resolve_scenario(directory)
    for spec in config.policies:  # fail early on bad specs; fill the solution cache
        policy_from_spec(spec, scenario, config.context)
    seeds = [config.seed + i for i in range(config.episodes)]
    tasks = [(spec, i, seed) for i, seed in enumerate(seeds) for spec in config.policies]
    context = multiprocessing.get_context("forkserver")
    rows = []
    with ProcessPoolExecutor(max_workers=config.workers, mp_context=context,
                             initializer=_init_worker,
                             initargs=(str(directory), config)) as pool:
        for row in pool.map(_run, tasks):
            rows.append(row)
            if progress is not None:
                progress(len(rows))
    episodes = pd.DataFrame(rows)
    write_results(scenario.name, episodes, out_dir, config, scenario.timing.interval)
    return episodes


def write_episodes_csv(episodes: pd.DataFrame, path: Path) -> None:
    """The scalar columns of an episodes table (the per-interval ratios stay out)."""
    columns = [c for c in episodes.columns if c != "first_path_ratio"]
    atomic_write_text(path, episodes[columns].to_csv(index=False))


def mean_first_path_ratio(episodes: pd.DataFrame) -> dict[str, np.ndarray]:
    """Per policy, the first-path ratio per interval averaged over its episodes."""
    return {policy: np.mean(np.stack(group["first_path_ratio"].tolist()), axis=0)
            for policy, group in episodes.groupby("policy", sort=False)}


def write_results(scenario_name: str, episodes: pd.DataFrame, out_dir: Path,
                  config: EvaluationConfig, interval_s: float) -> None:
    """episodes.csv, summary.csv/md and the two plots (``interval_s``: control interval, s)."""
    write_episodes_csv(episodes, out_dir / "episodes.csv")
    reference = "ue" if "ue" in set(episodes["policy"]) else str(episodes["policy"].iloc[0])
    summary = summarise_policies(episodes, reference=reference)
    title = (f"{scenario_name}: {config.episodes} episodes per policy, beta = {config.beta:g}"
             + (f", incidents: {', '.join(config.incidents)}" if config.incidents else ""))
    write_summary(summary, out_dir, title)
    plot_ttt_distribution(episodes, out_dir / "ttt.png", title)
    plot_policy_evolution(mean_first_path_ratio(episodes), out_dir / "policy_evolution.png",
                          f"{scenario_name}: share of the first path of the first controlled "
                          "OD (mean over episodes)", interval_s=interval_s)
    atomic_write_text(out_dir / "evaluation.json", pd.Series(
        {k: str(v) for k, v in asdict(config).items()}).to_json(indent=2))
