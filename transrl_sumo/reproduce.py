"""One command for a whole study: pre-DSO, teacher, TransRL / SAC / PPO, evaluation vs UE.

``reproduce(network, budget, out_dir)`` follows the paper's experiments:

* ``two-route`` at beta in {0.05, 0.10, 0.20}, the CTM as calibrated (its mismatch to SUMO is
  the model error);
* ``corridor`` at beta = 0.10 with a +-10-20 % CTM mismatch (speeds and capacities).

For every beta: train TransRL for each sigma in {0.05, 0.10, 0.20}, SAC and PPO (same seed,
so the same training demand); evaluate UE, pre-DSO, DSO and the trained models on common
evaluation seeds; then write ``summary.csv`` / ``summary.md`` (grouped by beta), ``ttt.png``,
``training.png``, ``policy_evolution.png`` and ``report.md`` with timings.

Re-running after an interruption continues where it stopped: a training run that finished with
the same configuration (its ``model.zip`` and ``finished.json``) is skipped (its time shows as
nan), an unfinished one resumes from its last checkpoint, and the evaluation simulates only the
episodes missing from its ``episode_log.jsonl``.

Budgets (:data:`BUDGETS`): ``smoke`` exercises every stage in about a minute on the tiny
budget (one beta, one sigma; in the test suite), ``small`` fits in under an hour on 2 cores for
each network, ``paper`` uses the paper-scale counts given there.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import pandas as pd

from transrl_sumo.errors import UsageError
from transrl_sumo.evaluation.evaluate import (
    EvaluationConfig,
    evaluate,
    mean_first_path_ratio,
    write_episodes_csv,
)
from transrl_sumo.evaluation.metrics import summarise_policies
from transrl_sumo.evaluation.plots import (
    plot_policy_evolution,
    plot_training_curves,
    plot_ttt_distribution,
)
from transrl_sumo.evaluation.tables import summary_markdown, write_summary
from transrl_sumo.io import atomic_write_text, check_output_dir
from transrl_sumo.policies import AssignmentContext
from transrl_sumo.rl.teacher import TeacherConfig
from transrl_sumo.rl.training import TrainConfig, is_finished, train
from transrl_sumo.scenario.registry import resolve_scenario
from transrl_sumo.settings import check_setting


@dataclass(frozen=True)
class Budget:
    """How much of the study to run."""

    name: str
    train_episodes: dict[str, int]  # per network
    eval_episodes: int
    sigmas: tuple[float, ...]
    betas: dict[str, tuple[float, ...]]  # per network
    ctm_iterations: int
    sumo_iterations: int
    teacher: TeacherConfig
    n_envs: int = 2


PAPER_BETAS = {"two-route": (0.05, 0.10, 0.20), "corridor": (0.10,)}
MISMATCH = {"two-route": None, "corridor": (0.10, 0.20)}

BUDGETS = {
    "smoke": Budget("smoke", {"two-route": 2, "corridor": 2}, 2, (0.10,),
                    {"two-route": (0.10,), "corridor": (0.10,)}, 10, 2,
                    TeacherConfig(rollouts=1, perturbed_rollouts=1, epochs=200)),
    "small": Budget("small", {"two-route": 60, "corridor": 30}, 20, (0.05, 0.10, 0.20),
                    PAPER_BETAS, 100, 20, TeacherConfig()),
    "paper": Budget("paper", {"two-route": 300, "corridor": 300}, 100, (0.05, 0.10, 0.20),
                    PAPER_BETAS, 200, 50, TeacherConfig(rollouts=4, perturbed_rollouts=16)),
}


def _runs(budget: Budget, network: str, beta: float) -> list[TrainConfig]:
    base = TrainConfig(episodes=budget.train_episodes[network], beta=beta, seed=0,
                       n_envs=budget.n_envs, mismatch=MISMATCH[network],
                       teacher=budget.teacher, sumo_iterations=budget.sumo_iterations,
                       checkpoint_episodes=max(2, budget.train_episodes[network] // 5))
    runs = [replace(base, algo="transrl", sigma=s) for s in budget.sigmas]
    return runs + [replace(base, algo="sac"), replace(base, algo="ppo")]


def reproduce(network: str, budget_name: str, out_dir: Path | str | None = None,
              workers: int = EvaluationConfig.workers,
              log: Callable[[str], None] | None = None) -> Path:
    """Run the study; returns the path of ``report.md``.

    Raises:
        UsageError: before any work, for an unknown network or budget, ``workers`` outside
            the bounds of ``EvaluationConfig.workers``, or an unusable output directory.
    """
    if network not in MISMATCH:
        raise UsageError(f"reproduce covers the networks {', '.join(MISMATCH)}, got {network!r}")
    if budget_name not in BUDGETS:
        raise UsageError(f"budget must be one of {', '.join(BUDGETS)}, got {budget_name!r}")
    check_setting(EvaluationConfig, "workers", workers)
    out = check_output_dir(out_dir or f"runs/reproduce-{network}-{budget_name}", "out_dir")
    budget = BUDGETS[budget_name]
    say = log or (lambda message: None)
    context = AssignmentContext(mismatch=MISMATCH[network], ctm_iterations=budget.ctm_iterations,
                                sumo_iterations=budget.sumo_iterations)
    timings: dict[str, float] = {}
    all_episodes, curves, train_rows = [], {}, []
    for beta in budget.betas[network]:
        beta_dir = out / f"beta-{beta:g}"
        models = []
        for run in _runs(budget, network, beta):
            run_dir = beta_dir / run.label
            finished = is_finished(run_dir, network, run)  # then train() only reads it back
            say(f"[{network} beta={beta:g}] training {run.label} ({run.episodes} episodes)"
                + (": finished earlier, skipped" if finished else ""))
            started = time.perf_counter()
            episodes = train(network, run, run_dir, resume=True)
            seconds = float("nan") if finished else time.perf_counter() - started
            timings[f"train {run.label} beta={beta:g}"] = seconds
            models.append(str(run_dir / "model.zip"))
            curves[f"{run.label}, beta={beta:g}"] = episodes
            teacher_file = run_dir / "teacher.json"
            mse = (json.loads(teacher_file.read_text())["imitation_mse"]
                   if teacher_file.exists() else None)
            train_rows.append({"beta": beta, "run": run.label, "episodes": len(episodes),
                               "seconds": seconds, "teacher_mse": mse,
                               "wall_s_per_episode": episodes["wall_seconds"].mean(),
                               "share_worse_than_ue": episodes.get("worse_than_ue",
                                                                   pd.Series(dtype=float)).mean()})
        say(f"[{network} beta={beta:g}] evaluating {3 + len(models)} policies x "
            f"{budget.eval_episodes} episodes")
        config = EvaluationConfig(policies=("ue", "pre-dso", "dso", *models),
                                  episodes=budget.eval_episodes, beta=beta, workers=workers,
                                  context=context)
        started = time.perf_counter()
        episodes = evaluate(network, config, beta_dir / "evaluation")
        timings[f"evaluate beta={beta:g}"] = time.perf_counter() - started
        episodes.insert(0, "beta", beta)
        all_episodes.append(episodes)
    return _report(network, budget, out, pd.concat(all_episodes, ignore_index=True), curves,
                   pd.DataFrame(train_rows), timings)


def _report(network: str, budget: Budget, out: Path, episodes: pd.DataFrame,
            curves: dict[str, pd.DataFrame], training: pd.DataFrame,
            timings: dict[str, float]) -> Path:
    summary = summarise_policies(episodes, reference="ue", group_by=["beta"])
    title = f"{network}, budget {budget.name}: TTT on common random demand"
    write_summary(summary, out, title)
    write_episodes_csv(episodes, out / "episodes.csv")
    atomic_write_text(out / "training.csv", training.to_csv(index=False))
    plot_ttt_distribution(episodes, out / "ttt.png", title, group_by=["beta"])
    plot_training_curves(curves, out / "training.png", f"{network}: training episodes")
    betas = sorted(episodes["beta"].unique())
    shown_beta = betas[len(betas) // 2]  # the middle beta (0.1 in the paper's settings)
    plot_policy_evolution(mean_first_path_ratio(episodes[episodes["beta"] == shown_beta]),
                          out / "policy_evolution.png",
                          f"{network}, beta={shown_beta:g}: share of the first path",
                          interval_s=resolve_scenario(network).timing.interval)
    eval_rows = episodes.groupby("beta")["wall_seconds"].mean()
    lines = [f"# Reproduction: {network}, budget `{budget.name}`", "",
             summary_markdown(summary, title), "",
             "## Training", "", training.round(3).to_markdown(index=False), "",
             "Mean wall time per evaluation episode (s): "
             + ", ".join(f"beta={b:g}: {s:.2f}" for b, s in eval_rows.items()), "",
             "## Stage timings (s)", "",
             *(f"- {k}: {v:.1f}" for k, v in timings.items()), "",
             "Figures: `ttt.png`, `training.png`, `policy_evolution.png`.", "",
             "Budget: " + json.dumps({k: v for k, v in asdict(budget).items()
                                      if k != "teacher"})]
    report = out / "report.md"
    atomic_write_text(report, "\n".join(lines) + "\n")
    return report
