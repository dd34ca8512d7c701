"""One command for a whole study: pre-DSO, teacher, TransRL / SAC / PPO, evaluation vs UE.

``reproduce(network, budget, out_dir)`` follows the paper's experiments:

* ``two-route`` at beta in {0.05, 0.10, 0.20}, the CTM as calibrated (its mismatch to SUMO is
  the model error);
* ``corridor`` at beta = 0.10 with a +-10-20 % CTM mismatch (speeds and capacities), one
  comparison per mismatch draw (:attr:`Budget.mismatch_seeds`);
* ``anaheim`` (the large network, mesoscopic SUMO) at beta = 0.10 under incident A and under
  incident B (:data:`INCIDENTS`), one comparison each, run as a study of its own in
  ``out_dir/incident-X`` (everything below holds there), and a combined ``report.md`` and
  ``summary.csv`` (an ``incident`` column first) in ``out_dir`` (:func:`incidents_report`).
  References UE and pre-DSO; one training seed at ``small`` and ``paper``.

**Comparisons.** A comparison is (network, beta, mismatch draw): its teacher, pre-DSO and DSO
use the same CTM and draw, whatever the training seed (the draw goes into the training runs'
``TrainConfig.mismatch_seed`` and the evaluation's ``AssignmentContext``). In each, TransRL
(for each sigma of :attr:`Budget.sigmas`), SAC and PPO are trained once per training seed
(:attr:`Budget.train_seeds`; seed s: episode k of the run has demand seed s + k, and s seeds
the learner and its teacher network); the sigmas of :attr:`Budget.sweep` with the first
training seed only. SAC, PPO, ``ue``, ``so-sumo`` and ``dp`` use no CTM, so they are trained
and evaluated once and shared by the draws. With :attr:`Budget.fallback_distance` TransRL at
the default sigma is trained once more with the safety fallback on (first training seed), and
the training table sets its shares beside those of its twin without it. Before training, UE is
run on every training demand seed in parallel (:func:`prefill_ue_checks`), for the runs' UE
comparison.

**Evaluation.** Every policy runs on the same demand seeds 1000 .. 1000 + N - 1 (common random
numbers; N per network and beta, :meth:`Budget.evaluation_episodes`). The tables
(:func:`~transrl_sumo.evaluation.metrics.summarise_policies`) give per policy family (a
learner pooled over its training seeds) mean ± SE, SD, CVaR10 %, CTTRaR10 % against UE and the
paired difference to pre-DSO with a 95 % Student-t interval over the demand seeds, pooled over
training seeds as the mean of the per-seed differences (and over the draws on ``corridor``,
where every draw also has its own block); a second table has one row per training seed. The
references: ``dso`` (SO on the CTM with the episode's realised demand: an oracle), ``so-sumo``
(SO solved in SUMO itself with mean demand: pre-DSO with a perfect model) and, on two-route,
``dp`` (the DP stochastic optimum, which reads SUMO's true queue state; shown as
:data:`DP_LABEL`). On two-route the default-sigma TransRL is also evaluated before any RL
update (its warm-started ``initial_model.zip``, first training seed; family ``... before RL``).

**Model selection on validation seeds** (beyond the paper; :attr:`Budget.validation_episodes`,
two-route): every default-sigma TransRL run rolls out its trained and its before-RL model on the
N validation seeds below the evaluation seeds, keeps the trained one only if its mean TTT is
strictly lower (:mod:`transrl_sumo.evaluation.selection`; record ``selection.json`` in the run
directory, reused on a re-run), and the family ``transrl(sigma=...,selected)`` takes the
evaluation rows of the kept model (:func:`selected_episodes`; nothing is retrained). A budget
whose validation seeds meet any training seed is refused before any work.

**Outputs** in ``out_dir``: ``report.md``; ``summary.csv/md`` (per family), ``summary_seeds.csv``
(per training seed), ``episodes.csv`` (with draws, the rows of the shared policies once per
draw), ``training.csv`` (per run; with its training curve against UE on the same demand
seeds, :mod:`~transrl_sumo.evaluation.curves`), ``training_curve.csv`` (that curve statistic
per run and pooled over training seeds, and over draws); ``ttt.png``,
``paired_differences.png``, ``training.png`` (top panel: TTT in excess of same-seed UE),
``policy_evolution.png``. Re-running after an interruption continues where it
stopped: a training run that finished with the same configuration (its ``model.zip`` and
``finished.json``) is skipped (its time shows as nan), an unfinished one resumes from its last
checkpoint, and each evaluation simulates only the episodes missing from its
``episode_log.jsonl``.

Budgets (:data:`BUDGETS`; their counts and wall-time estimates in :class:`Budget`): ``smoke``
exercises every stage on two-route (one beta, one sigma, one training seed, 2 evaluation
episodes; the safety-fallback run and the draws are exercised by the tiny study of the tests)
in a few minutes, most of them the one-off UE solves (cached); ``small`` is the study of the
README; ``paper`` uses paper-scale counts.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import pandas as pd

from transrl_sumo.backends.config import LOCAL, Backend, connect
from transrl_sumo.backends.ray_workers import ENV_ACTOR_CPUS
from transrl_sumo.errors import UsageError
from transrl_sumo.evaluation.curves import METHOD as CURVE_METHOD
from transrl_sumo.evaluation.curves import curve_table, run_trend_columns
from transrl_sumo.evaluation.evaluate import (
    EvaluationConfig,
    evaluate,
    mean_first_path_ratio,
    write_episodes_csv,
)
from transrl_sumo.evaluation.metrics import (
    assign_training_seeds,
    broadcast_shared_rows,
    summarise_policies,
)
from transrl_sumo.evaluation.plots import (
    PlotStyle,
    plot_paired_differences,
    plot_policy_evolution,
    plot_training_curves,
    plot_ttt_distribution,
)
from transrl_sumo.evaluation.selection import (
    VALIDATION_SEED_END,
    Selection,
    check_validation_seeds,
    run_training_seeds,
    select_model,
    validation_seeds,
)
from transrl_sumo.evaluation.tables import summary_markdown, write_summary
from transrl_sumo.io import atomic_write_text, check_output_dir
from transrl_sumo.policies import AssignmentContext
from transrl_sumo.policies.reward_reference import REFERENCE_EPISODES
from transrl_sumo.policies.ue_reference import cached_ttt_per_seed, ue_cache_key
from transrl_sumo.rl.teacher import TeacherConfig
from transrl_sumo.rl.training import TrainConfig, run_status, target_episodes, train
from transrl_sumo.rl.warm_start import (
    INITIAL_MODEL,
    WarmStartConfig,
    needs_teacher,
    teacher_check_episodes,
    teacher_check_identities,
    teacher_rollout_episodes,
    warm_start_on,
)
from transrl_sumo.scenario.registry import resolve_scenario
from transrl_sumo.settings import check_setting

PAPER_BETAS = {"two-route": (0.05, 0.10, 0.20), "corridor": (0.10,), "anaheim": (0.10,)}
MISMATCH = {"two-route": None, "corridor": (0.10, 0.20), "anaheim": None}
#: Incident scenarios of a network's study, one comparison each (the paper trains one model per
#: incident scenario). They exist in the true system only: every SUMO episode of the
#: comparison (training, teacher, UE comparison, evaluation) has the incident; the model-based
#: policies and the UE and pre-DSO solves do not know it.
INCIDENTS: dict[str, tuple[str, ...]] = {"anaheim": ("A", "B")}
#: Reference policies per network; other networks (tests) get :data:`DEFAULT_REFERENCES`.
#: On anaheim DSO (one CTM SO per episode, ~100 s each) and so-sumo (an SO solve in SUMO) are
#: left out for time.
REFERENCES = {"two-route": ("ue", "pre-dso", "dso", "dp"),
              "corridor": ("ue", "pre-dso", "dso", "so-sumo"),
              "anaheim": ("ue", "pre-dso")}
DEFAULT_REFERENCES = ("ue", "pre-dso", "dso")
#: References that use the CTM (and so the mismatch draw); the others run in SUMO only.
DRAWN_REFERENCES = frozenset({"pre-dso", "dso"})
#: Name of the ``dp`` policy in the study's tables.
DP_LABEL = "dp (reads SUMO state)"
#: The paired difference of the tables is against this policy.
PAIRED_WITH = "pre-dso"
#: The evaluation-count rule: the half-width target (veh·h) of the paired 95 % interval ...
HALF_WIDTH_TARGET = 1.0
#: ... on this network at this beta (issue 8).
HALF_WIDTH_AT = ("two-route", 0.10)
#: Networks on which the default-sigma TransRL before any RL update (its warm-started
#: ``initial_model.zip``, first training seed) is evaluated too (issue 8: within 1 % of pre-DSO).
BEFORE_RL_NETWORKS = frozenset({"two-route"})
#: Family-name suffix of that model.
BEFORE_RL = " before RL"
#: Label option of the default-sigma TransRL after model selection on validation seeds
#: (:attr:`Budget.validation_episodes`): ``transrl(sigma=0.01,selected)``.
SELECTED = "selected"
#: Evaluation directory (beside ``evaluation``) of the models before RL that model selection
#: kept but the study did not evaluate (those of the other training seeds).
SELECTED_EVALUATION = "evaluation-selected"
#: TransRL's default sigma (the fallback run and one-sigma budgets use it).
DEFAULT_SIGMA = TrainConfig.sigma
#: Trust region of the study's safety-fallback run: max-norm distance to the teacher's action,
#: action units (``TrainConfig.fallback_distance``; chosen, not tuned: a fifth of the box).
FALLBACK_DISTANCE = 0.2
#: The corridor study's TransRL teacher (beyond the paper, :mod:`transrl_sumo.rl.
#: teacher_choice`): pre-DSO or UE, whichever has the lower mean TTT in SUMO on the check
#: episodes. With the CTM mismatch draws 0 and 1 pre-DSO loses 111 and 49 veh·h to UE there.
CHECKED_TEACHER = "best-of:pre-dso,ue"


@dataclass(frozen=True)
class Sigma:
    """A TransRL teacher spread: ``TrainConfig.sigma`` = value read as ``sigma_kind`` = kind
    (``variance``, the paper's reading, or ``sd``). A plain float in a budget is a variance."""

    value: float
    kind: str = "variance"


def _sigma(entry: float | Sigma) -> Sigma:
    return entry if isinstance(entry, Sigma) else Sigma(float(entry))


#: The paper's sigma 0.1 read as a variance (the default until 2026-12-21): the sweep's wide
#: teacher, 3.2 times the default's spread.
PAPER_SIGMA = Sigma(0.10)
#: sigma 0.2 read as an SD (a variance of 0.04): the sweep's other reading, twice the default's.
SD_SIGMA = Sigma(0.20, "sd")


SigmaTable = tuple[float | Sigma, ...] | Mapping[str, tuple[float | Sigma, ...]
                                                  | Mapping[float, tuple[float | Sigma, ...]]]


@dataclass(frozen=True)
class Budget:
    """How much of the study to run.

    Attributes:
        name: budget name.
        train_episodes: per network, training episodes of every run.
        eval_episodes: per network, evaluation episodes per policy: a count for every beta,
            or a ``{beta: count}`` mapping (see :meth:`evaluation_episodes`).
        sigmas: TransRL's sigmas trained with every training seed: one tuple for all, or per
            network a tuple or a ``{beta: tuple}`` mapping (floats: variances, or
            :class:`Sigma`); see :meth:`network_sigmas`.
        sweep: more sigmas (same forms; none if the network or beta is absent), a
            sensitivity study trained with the first training seed only.
        betas: per network.
        ctm_iterations, sumo_iterations: MSA iterations of the CTM and SUMO solves.
        teacher: the teacher's imitation settings; warm_start: the warm start's (TransRL).
        n_envs: parallel SUMO workers of a training run.
        train_seeds: the training seeds of every learner; network_train_seeds: per network,
            other ones (anaheim: one seed, for time).
        mismatch_seeds: the CTM mismatch draws of a network with a mismatch (corridor).
        fallback_distance: also train TransRL at the default sigma with the safety fallback
            at this distance (first training seed), in every comparison; None: no such run;
            or per network (absent: none): :meth:`network_fallback`.
        teacher_policy: per network, ``TrainConfig.teacher_policy`` of the study's TransRL
            runs (absent: the paper's pre-DSO). Where it is another (``best-of:pre-dso,ue``
            on the corridor, :mod:`transrl_sumo.rl.teacher_choice`), the study also trains
            TransRL at the default sigma with the paper's teacher, first training seed, per
            draw: the plain ``transrl(sigma=...)`` row.
        validation_episodes: per network, N of the model selection on validation seeds (an
            option beyond the paper, :mod:`transrl_sumo.evaluation.selection`): every
            default-sigma TransRL run (each training seed and draw) is rolled out with its
            model before RL on the N seeds below the evaluation seeds, and the family
            ``transrl(sigma=...,selected)`` takes per run the evaluation rows of the model
            with the lower mean validation TTT (no retraining; :func:`selected_episodes`).
            A network absent (or 0): no selection. ``smoke`` 2, ``small`` 20 and ``paper`` 40
            on two-route (none on the corridor: 11-12 s per episode).

    The ``small`` budget (2 cores). Training: 60 (two-route) / 30 (corridor) episodes per
    run; training seeds 0 and 500 for TransRL at the default sigma, SAC and PPO (disjoint
    training demand, seeds 0-59 and 500-559, below the evaluation seeds 1000..); a sigma sweep
    with seed 0 only: the paper's 0.1 (:data:`PAPER_SIGMA`) at every two-route beta and 0.2
    read as an SD (:data:`SD_SIGMA`) at beta 0.1; the
    safety-fallback run (distance :data:`FALLBACK_DISTANCE`) in every two-route comparison;
    corridor draws 0, 1, 2, its TransRL with the checked teacher :data:`CHECKED_TEACHER` and
    the paper's teacher run (seed 0) in place of the fallback run (which was the corridor's
    worst policy on 2026-12-15: it never executed the actions it learned). Evaluation counts
    by the rule of issue 8 (:data:`HALF_WIDTH_TARGET`): the 95 % paired interval of a learner's
    difference to pre-DSO within +-1 veh·h on two-route at
    beta 0.1. Pilot, ``python benchmarks/evaluation_pilot.py --episodes 60`` (two-route, beta
    0.1, training-range demand seeds 0-59, never the evaluation seeds): the SD of TTT(policy) -
    TTT(pre-dso) is 8.6 veh·h for dso, 8.0 for dp and 8.2 for ue (10.5, 9.6, 6.3 on the first
    30 seeds: pre-DSO's open loop breaks down in about a quarter of the episodes, and a policy
    that avoids it gains 10-35 veh·h there). For SD 8.6, 288 episodes give +-1 veh·h
    (:func:`~transrl_sumo.evaluation.metrics.episodes_for_half_width`): 300 at beta 0.1
    (enough up to SD 8.8; the report states the half-widths reached). Without a rule, beta 0.05
    and 0.2 get 60 and 100 episodes and the corridor 40 (per draw; the pooled interval averages
    the three), to stay within the wall-time targets.

    Wall time of ``small`` on 2 cores (:func:`estimated_hours`: SUMO episode slots x seconds
    per episode, plus :data:`RUN_OVERHEAD_S` per run): two-route 3140 evaluation + 750
    training + 130 teacher + 180 UE-check + 74 reference slots, the model selection's 120
    validation slots (6 runs x 2 x 20 episodes / 2 workers) and at most 230 slots of evaluating
    kept models before RL (seed 500's at the three betas, (60 + 300 + 100) / 2), and 25 runs,
    i.e. 88 / 107 / 126 min at 1.0 / 1.25 / 1.5 s per episode (82 / 99 / 117 without the
    selection; target 2 h, met up to 1.42 s per episode; measured 87 min with 24 runs and no
    selection); anaheim (both incidents) 150 evaluation + 92 training + 20 teacher + 32
    UE-check + 66 reference slots and 6 runs, 2.1 / 2.4 h at 20 / 23 s per meso episode
    (:data:`ANAHEIM_SMALL`; target 3 h; the one-off pre-DSO solve, 100 gradient iterations of
    about 6.6 s on the calibrated CTM, comes on top; measured 2026-12-22: 78 min wall in all,
    8.5-10 s per evaluation episode and worker); corridor (no selection) 420 + 197 + 114 + 32
    + 78 slots (the teacher's 114: 90 of imitation and rollouts; the check's 6 pre-DSO
    episodes per draw and 6 UE episodes once) and 13 runs, 159 / 173 min at 11 / 12 s per
    episode (target 3 h).
    """

    name: str
    train_episodes: Mapping[str, int]
    eval_episodes: Mapping[str, int | Mapping[float, int]]
    sigmas: SigmaTable
    betas: Mapping[str, tuple[float, ...]]
    ctm_iterations: int
    sumo_iterations: int
    teacher: TeacherConfig = field(default_factory=TeacherConfig)
    warm_start: WarmStartConfig = field(default_factory=WarmStartConfig)
    n_envs: int = 2
    train_seeds: tuple[int, ...] = (0,)
    mismatch_seeds: tuple[int, ...] = (0,)
    fallback_distance: float | None | Mapping[str, float] = FALLBACK_DISTANCE
    sweep: SigmaTable = ()
    validation_episodes: Mapping[str, int] = field(default_factory=dict)
    teacher_policy: Mapping[str, str] = field(default_factory=dict)
    network_train_seeds: Mapping[str, tuple[int, ...]] = field(default_factory=dict)

    def seeds_of(self, network: str) -> tuple[int, ...]:
        """The training seeds of ``network``'s runs."""
        return self.network_train_seeds.get(network, self.train_seeds)

    def network_fallback(self, network: str) -> float | None:
        """The fallback run's distance on ``network`` (None: no fallback run)."""
        distance = self.fallback_distance
        return distance.get(network) if isinstance(distance, Mapping) else distance

    def network_teacher(self, network: str) -> str:
        """The teacher policy of the study's TransRL runs on ``network``."""
        return self.teacher_policy.get(network, TrainConfig.teacher_policy)

    def evaluation_episodes(self, network: str, beta: float) -> int:
        """Evaluation episodes per policy of ``network`` at ``beta``."""
        counts = self.eval_episodes[network]
        return int(counts if isinstance(counts, int) else counts[beta])

    def network_sigmas(self, network: str, beta: float, sweep: bool = False
                       ) -> tuple[Sigma, ...]:
        """TransRL's sigmas on ``network`` at ``beta`` (``sweep``: those of the sweep)."""
        table = self.sweep if sweep else self.sigmas
        entries = table if isinstance(table, tuple) else table.get(network, ())
        entries = entries if isinstance(entries, tuple) else entries.get(beta, ())
        return tuple(_sigma(entry) for entry in entries)


#: anaheim at ``small``: training episodes per run and evaluation episodes per policy (one
#: training seed, both incidents; see :class:`Budget` for the wall time).
ANAHEIM_SMALL = (30, 30)

BUDGETS = {
    "smoke": Budget("smoke", {"two-route": 2, "corridor": 2, "anaheim": 2},
                    {"two-route": 2, "corridor": 2, "anaheim": 2},
                    (DEFAULT_SIGMA,), {"two-route": (0.10,), "corridor": (0.10,),
                                       "anaheim": (0.10,)}, 10, 2,
                    TeacherConfig(rollouts=1, perturbed_rollouts=1, epochs=200),
                    WarmStartConfig(teacher_rollouts=2, bc_iterations=100, critic_steps=50),
                    fallback_distance=None, validation_episodes={"two-route": 2}),
    "small": Budget("small", {"two-route": 60, "corridor": 30, "anaheim": ANAHEIM_SMALL[0]},
                    {"two-route": {0.05: 60, 0.10: 300, 0.20: 100}, "corridor": 40,
                     "anaheim": ANAHEIM_SMALL[1]},
                    (DEFAULT_SIGMA,), PAPER_BETAS, 100, 20, TeacherConfig(),
                    train_seeds=(0, 500), mismatch_seeds=(0, 1, 2),
                    fallback_distance={"two-route": FALLBACK_DISTANCE},
                    sweep={"two-route": {0.05: (PAPER_SIGMA,), 0.10: (PAPER_SIGMA, SD_SIGMA),
                                         0.20: (PAPER_SIGMA,)}},
                    validation_episodes={"two-route": 20, "corridor": 20},
                    teacher_policy={"corridor": CHECKED_TEACHER},
                    network_train_seeds={"anaheim": (0,)}),
    "paper": Budget("paper", {"two-route": 300, "corridor": 300, "anaheim": 300},
                    {"two-route": 400, "corridor": 100, "anaheim": 100},
                    (DEFAULT_SIGMA, 0.05, 0.10, 0.20),
                    PAPER_BETAS,
                    200, 50, TeacherConfig(rollouts=4, perturbed_rollouts=16),
                    train_seeds=(0, 500), mismatch_seeds=(0, 1, 2),
                    fallback_distance={"two-route": FALLBACK_DISTANCE},
                    sweep={"two-route": {0.10: (SD_SIGMA,)}},
                    validation_episodes={"two-route": 40, "corridor": 40},
                    teacher_policy={"corridor": CHECKED_TEACHER},
                    network_train_seeds={"anaheim": (0,)}),
}


# -- the plan: training runs and evaluations -----------------------------------------------------


@dataclass(frozen=True)
class StudyRun:
    """One training run of the study.

    Attributes:
        family: the policy family in the tables (the run's label).
        config: the run's configuration; directory: its output directory.
        draw: the mismatch draw it depends on (None: independent of the draw, or no draw).
        twin: for a safety-fallback run, the family of the same run without it.
        before_rl: stands for the run's warm-started model before its first RL update
            (``initial_model.zip``; evaluated, not trained: the run itself is planned too).
    """

    family: str
    config: TrainConfig
    directory: Path
    draw: int | None
    twin: str | None = None
    before_rl: bool = False

    @property
    def model(self) -> str:
        """The model file, as the evaluation's policy specification."""
        return str(self.directory / (INITIAL_MODEL if self.before_rl else "model.zip"))

    @property
    def seed(self) -> int:
        return self.config.seed


@dataclass(frozen=True)
class StudyEvaluation:
    """One evaluation: policies on common demand seeds with one assignment context.

    Attributes:
        directory: its output directory; draw: its mismatch draw (None: shared by the draws).
        references: the reference policies it runs; runs: the trained models it runs.
        context: settings of its assignment-based policies.
        incidents: the incidents of its SUMO episodes (the comparison's).
    """

    directory: Path
    draw: int | None
    references: tuple[str, ...]
    runs: tuple[StudyRun, ...]
    context: AssignmentContext
    incidents: tuple[str, ...] = ()

    @property
    def policies(self) -> tuple[str, ...]:
        return (*self.references, *(run.model for run in self.runs))


def with_draw(config: TrainConfig, draw: int | None) -> TrainConfig:
    """``config`` with the comparison's mismatch draw (its teacher's CTM); unchanged for none."""
    return config if draw is None else replace(config, mismatch_seed=draw)


def with_fallback(config: TrainConfig, distance: float) -> TrainConfig:
    """``config`` with the safety fallback on at ``distance`` (action units)."""
    return replace(config, fallback_distance=distance)


def draws(budget: Budget, network: str) -> tuple[int | None, ...]:
    """The mismatch draws of ``network``'s comparisons: (None,) without a mismatch."""
    return budget.mismatch_seeds if MISMATCH[network] is not None else (None,)


def references(network: str) -> tuple[str, ...]:
    return REFERENCES.get(network, DEFAULT_REFERENCES)


def plan_runs(budget: Budget, network: str, beta: float, beta_dir: Path,
              incident: str | None = None) -> list[StudyRun]:
    """Every training run at ``beta``: per draw TransRL (sigmas x training seeds, the sweep's
    sigmas x the first seed, with the network's teacher; the paper's teacher run where that is
    another; the fallback run), then SAC and PPO per training seed (shared by the draws). The
    fallback run's ``twin`` is the same run without the fallback. With an ``incident`` every
    run has it (``TrainConfig.incidents``)."""
    episodes = budget.train_episodes[network]
    train_seeds = budget.seeds_of(network)
    base = TrainConfig(episodes=episodes, beta=beta, seed=train_seeds[0],
                       n_envs=budget.n_envs, mismatch=MISMATCH[network],
                       teacher=budget.teacher, warm_start_settings=budget.warm_start,
                       sumo_iterations=budget.sumo_iterations,
                       checkpoint_episodes=max(2, episodes // 5),
                       incidents=() if incident is None else (incident,))
    first = train_seeds[:1]
    runs = []
    for draw in draws(budget, network):
        where = beta_dir if draw is None else beta_dir / f"draw-{draw}"
        plain = with_draw(replace(base, algo="transrl"), draw)
        drawn = replace(plain, teacher_policy=budget.network_teacher(network))
        variants = [(sigma, train_seeds) for sigma in budget.network_sigmas(network, beta)]
        variants += [(sigma, first) for sigma in budget.network_sigmas(network, beta, sweep=True)]
        for sigma, seeds in variants:
            for seed in seeds:
                config = replace(drawn, sigma=sigma.value, sigma_kind=sigma.kind, seed=seed)
                runs.append(StudyRun(config.label, config, where / config.label / f"seed-{seed}",
                                     draw))
        if drawn.teacher_policy != plain.teacher_policy:  # the paper's teacher beside it
            config = replace(plain, sigma=DEFAULT_SIGMA)
            runs.append(StudyRun(config.label, config,
                                 where / config.label / f"seed-{config.seed}", draw))
        distance = budget.network_fallback(network)
        if distance is not None:
            twin = replace(drawn, sigma=DEFAULT_SIGMA)
            config = with_fallback(twin, distance)
            runs.append(StudyRun(config.label, config,
                                 where / config.label / f"seed-{config.seed}", draw,
                                 twin=twin.label))
    for algo in ("sac", "ppo"):
        for seed in train_seeds:
            config = replace(base, algo=algo, seed=seed)
            runs.append(StudyRun(config.label, config, beta_dir / algo / f"seed-{seed}", None))
    return runs


def before_rl_runs(network: str, runs: list[StudyRun]) -> list[StudyRun]:
    """On :data:`BEFORE_RL_NETWORKS`, per draw the default-sigma TransRL run of the first
    training seed as its model before RL (if that run is warm-started)."""
    if network not in BEFORE_RL_NETWORKS:
        return []
    chosen: dict[int | None, StudyRun] = {}
    for run in runs:
        config = run.config
        if config.algo == "transrl" and warm_start_on(config) and run.twin is None \
                and config.sigma == DEFAULT_SIGMA and config.sigma_kind == TrainConfig.sigma_kind \
                and run.draw not in chosen:
            chosen[run.draw] = replace(run, family=run.family + BEFORE_RL, before_rl=True)
    return list(chosen.values())


def selected_family(family: str) -> str:
    """``transrl(sigma=0.01)`` -> ``transrl(sigma=0.01,selected)`` (:data:`SELECTED`)."""
    return f"{family[:-1]},{SELECTED})" if family.endswith(")") else f"{family}({SELECTED})"


def selection_runs(budget: Budget, network: str, runs: list[StudyRun] | tuple[StudyRun, ...]
                   ) -> list[StudyRun]:
    """The runs model selection applies to (:attr:`Budget.validation_episodes` of
    ``network`` > 0): the warm-started TransRL runs at the default sigma without the fallback,
    every training seed and draw (their trained ``model.zip``; not the before-RL entries)."""
    if budget.validation_episodes.get(network, 0) <= 0:
        return []
    return [run for run in runs
            if run.config.algo == "transrl" and warm_start_on(run.config) and run.twin is None
            and not run.before_rl and run.config.sigma == DEFAULT_SIGMA
            and run.config.sigma_kind == TrainConfig.sigma_kind]


def check_selection_seeds(budget: Budget, network: str) -> None:
    """Refuse a budget whose validation seeds (:func:`~transrl_sumo.evaluation.selection.
    validation_seeds`) meet the training demand seeds of any of its runs on ``network`` (every
    beta) or its evaluation seeds, before any work.

    Raises:
        UsageError: one line naming the budget and the overlap.
    """
    count = budget.validation_episodes.get(network, 0)
    if count <= 0:
        return
    seeds = validation_seeds(count)
    for beta in budget.betas[network]:
        training = {seed for run in plan_runs(budget, network, beta, Path("."))
                    for seed in training_seeds(run)}
        first = EvaluationConfig.seed
        check_validation_seeds(seeds, training,
                               range(first, first + budget.evaluation_episodes(network, beta)),
                               f"budget {budget.name!r} on {network} at beta {beta:g}")


def selected_episodes(network: str, budget: Budget, beta: float, evaluation: StudyEvaluation,
                      rows: pd.DataFrame, workers: int, with_draws: bool,
                      backend: Backend = LOCAL
                      ) -> tuple[pd.DataFrame | None, list[tuple[StudyRun, Selection]]]:
    """Model selection for the :func:`selection_runs` of ``evaluation`` (whose episodes are
    ``rows``, as :func:`~transrl_sumo.evaluation.evaluate.evaluate` returned them): per run
    :func:`~transrl_sumo.evaluation.selection.select_model` between its ``model.zip`` and its
    ``initial_model.zip`` (record ``selection.json`` and rollouts ``validation/`` in the run's
    directory; reused on a re-run), then the evaluation rows of the kept model, tagged as
    family :func:`selected_family` with the run's training seed. A kept model before RL
    that the study did not evaluate (training seeds after the first) is evaluated on the same
    evaluation seeds in :data:`SELECTED_EVALUATION` beside the evaluation (resumable like
    it). Returns (rows or None without selection, [(run, selection)])."""
    chosen = selection_runs(budget, network, evaluation.runs)
    if not chosen:
        return None, []
    count = budget.evaluation_episodes(network, beta)
    first = EvaluationConfig.seed
    kept_runs, outcomes = [], []
    for run in chosen:
        selection = select_model(
            network, run.model, replace(run, before_rl=True).model, run.directory,
            episodes=budget.validation_episodes[network], beta=beta, workers=workers,
            context=evaluation.context, training_seeds=training_seeds(run),
            evaluation_seeds=range(first, first + count), backend=backend)
        outcomes.append((run, selection))
        kept_runs.append(replace(run, family=selected_family(run.family),
                                 before_rl=not selection.kept_trained))
    missing = tuple(run.model for run in kept_runs if run.model not in set(rows["spec"]))
    if missing:
        config = EvaluationConfig(policies=missing, episodes=count, beta=beta, workers=workers,
                                  context=evaluation.context)
        extra = evaluate(network, config, evaluation.directory.parent / SELECTED_EVALUATION,
                         backend=backend)
        rows = pd.concat([rows, extra], ignore_index=True)
    kept = rows[rows["spec"].isin([run.model for run in kept_runs])]
    return (tag_episodes(kept, replace(evaluation, runs=tuple(kept_runs)), beta, with_draws),
            outcomes)


def selection_frame(outcomes: Sequence[tuple[float, StudyRun, Selection]]) -> pd.DataFrame:
    """``selection.csv``: one row per selection (mean validation TTTs and difference, veh·h)."""
    return pd.DataFrame([{
        "beta": beta, "mismatch_seed": run.draw, "run": run.family, "train_seed": run.seed,
        "first_validation_seed": sel.seeds[0], "validation_episodes": len(sel.seeds),
        "trained_veh_h": sel.trained_mean_veh_h, "before_rl_veh_h": sel.before_rl_mean_veh_h,
        "diff_veh_h": sel.difference_veh_h, "diff_ci_low_veh_h": sel.ci_low_veh_h,
        "diff_ci_high_veh_h": sel.ci_high_veh_h,
        "kept": "trained" if sel.kept_trained else "before RL"} for beta, run, sel in outcomes])


def selection_markdown(outcomes: Sequence[tuple[float, StudyRun, Selection]]) -> str:
    """Per selection: beta, draw, run, training seed, the validation seeds, both mean TTTs
    (veh·h), the paired difference trained − before RL with its 95 % interval, and the model
    kept."""
    with_draws = any(run.draw is not None for _, run, _ in outcomes)
    head = ["beta", *(["draw"] if with_draws else []), "run", "training seed",
            "validation seeds", "trained", "before RL", "Δ trained − before RL [95 %]", "kept"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---:|" * len(head)]
    for beta, run, sel in outcomes:
        lines.append("| " + " | ".join([
            f"{beta:g}", *([str(run.draw)] if with_draws else []), run.family, str(run.seed),
            f"{sel.seeds[0]}-{sel.seeds[-1]}", f"{sel.trained_mean_veh_h:.2f}",
            f"{sel.before_rl_mean_veh_h:.2f}",
            f"{sel.difference_veh_h:+.2f} [{sel.ci_low_veh_h:+.2f}, {sel.ci_high_veh_h:+.2f}]",
            "trained" if sel.kept_trained else "before RL"]) + " |")
    return "\n".join(lines) + "\n"


def plan_evaluations(budget: Budget, network: str, beta_dir: Path,
                     runs: list[StudyRun], incident: str | None = None
                     ) -> list[StudyEvaluation]:
    """Without a mismatch one evaluation of everything; with one, an evaluation of the
    draw-independent policies and one per draw of pre-DSO, DSO and the TransRL runs. The
    models before RL (:func:`before_rl_runs`) come right after the references. With an
    ``incident`` every evaluation simulates it."""
    runs = before_rl_runs(network, runs) + runs
    refs = references(network)
    context = AssignmentContext(mismatch=MISMATCH[network], ctm_iterations=budget.ctm_iterations,
                                sumo_iterations=budget.sumo_iterations)
    incidents = () if incident is None else (incident,)
    all_draws = draws(budget, network)
    if all_draws == (None,):
        return [StudyEvaluation(beta_dir / "evaluation", None, refs, tuple(runs), context,
                                incidents)]
    shared = StudyEvaluation(beta_dir / "evaluation-shared", None,
                             tuple(r for r in refs if r not in DRAWN_REFERENCES),
                             tuple(run for run in runs if run.draw is None), context, incidents)
    return [shared] + [
        StudyEvaluation(beta_dir / f"draw-{draw}" / "evaluation", draw,
                        tuple(r for r in refs if r in DRAWN_REFERENCES),
                        tuple(run for run in runs if run.draw == draw),
                        replace(context, mismatch_seed=draw), incidents)
        for draw in all_draws]


def set_aside(directory: Path) -> Path:
    """Rename ``directory`` to the first free ``NAME.superseded-K`` beside it (K = 1, 2, ...)
    and return that path: a study run made with other settings is kept, not overwritten."""
    k = 1
    while (target := directory.with_name(f"{directory.name}.superseded-{k}")).exists():
        k += 1
    directory.rename(target)
    return target


# -- workload and wall-time estimate --------------------------------------------------------------

#: anaheim: per run besides its SUMO episodes, s (worker start-up on the large network, the
#: teacher's fit, ~500 gradient updates; estimate).
ANAHEIM_RUN_OVERHEAD_S = 60.0
#: Wall time per run besides its SUMO episodes, s: worker start-up, gradient updates (2 per
#: transition x ~12 ms on two-route) and the warm start's fits (estimate, 2 cores).
RUN_OVERHEAD_S = {"two-route": 25.0, "corridor": 20.0, "anaheim": ANAHEIM_RUN_OVERHEAD_S}


def sumo_workload(budget: Budget, network: str, workers: int = EvaluationConfig.workers
                  ) -> dict[str, float]:
    """The study's SUMO episodes as *slots* (episode durations back to back: parallel
    episodes divided by their processes), per stage: ``training`` (n_envs workers; PPO rounded
    to rollouts), ``teacher`` (imitation and warm-start rollouts, in the training process;
    the teacher's check once per comparison: cached), ``ue_check`` (UE on every training
    demand seed, ``workers`` processes), ``reference`` (the reward baseline's UE episodes and
    the SUMO solves: UE, the baseline's UE, so-sumo; one process), ``evaluation`` (``workers``
    processes), ``validation`` (model selection: 2 x
    N per selected run) and ``selected_evaluation`` (an upper bound: every selected run whose
    model before RL the study does not evaluate keeps it and has it evaluated); ``runs``:
    training runs."""
    slots = dict.fromkeys(("training", "teacher", "ue_check", "reference", "evaluation",
                           "validation", "selected_evaluation"), 0.0)
    runs = 0
    refs = references(network)
    comparisons = [(beta, incident) for incident in INCIDENTS.get(network, (None,))
                   for beta in budget.betas[network]]
    checks: dict[tuple, int] = {}
    for beta, incident in comparisons:
        planned = plan_runs(budget, network, beta, Path("."), incident)
        runs += len(planned)
        seeds: set[int] = set()
        for run in planned:
            config = run.config
            slots["training"] += len(training_seeds(run)) / config.n_envs
            slots["teacher"] += (config.teacher.episodes if needs_teacher(config) else 0) \
                + teacher_rollout_episodes(config)
            if teacher_check_episodes(config):  # cached per candidate, not per training seed
                checks.update(dict.fromkeys(teacher_check_identities(config),
                                            config.teacher.check_episodes))
            seeds |= set(training_seeds(run))
        slots["ue_check"] += len(seeds) / workers  # prefill_ue_checks
        slots["reference"] += REFERENCE_EPISODES
        count = budget.evaluation_episodes(network, beta)
        slots["evaluation"] += sum(len(e.policies) * count / workers
                                   for e in plan_evaluations(budget, network, Path("."), planned,
                                                             incident))
        selected = selection_runs(budget, network, planned)
        evaluated = {run.directory for run in before_rl_runs(network, planned)}
        slots["validation"] += len(selected) * 2 * budget.validation_episodes.get(network, 0) \
            / workers
        slots["selected_evaluation"] += sum(  # at most: every kept model is the one before RL
            count / workers for run in selected if run.directory not in evaluated)
    slots["teacher"] += sum(checks.values())
    slots["reference"] += budget.sumo_iterations * (1 + ("so-sumo" in refs)) \
        + AssignmentContext().sumo_iterations  # the reward baseline's own UE solve
    return {**slots, "runs": float(runs)}


def estimated_hours(budget: Budget, network: str, seconds_per_episode: float,
                    workers: int = EvaluationConfig.workers) -> float:
    """Wall time of a fresh study, h: :func:`sumo_workload`'s slots x ``seconds_per_episode``
    (one SUMO episode in one process of a busy pair of cores) plus :data:`RUN_OVERHEAD_S` per
    training run."""
    load = sumo_workload(budget, network, workers)
    slots = sum(v for k, v in load.items() if k != "runs")
    return (slots * seconds_per_episode + load["runs"] * RUN_OVERHEAD_S.get(network, 20.0)) \
        / 3600.0


def cluster_hours(budget: Budget, network: str, seconds_per_episode: float, nodes: int,
                  cpus_per_node: int = 2) -> dict[str, float]:
    """Wall time (h) of a fresh study swept on Ray over ``nodes`` machines of
    ``cpus_per_node`` cores, from :func:`sumo_workload` counted in episodes on one core
    (workers = 1) and ``seconds_per_episode`` (one SUMO episode on one busy core).

    The model: a training run holds one CPU of the sweep (:func:`run_cpus`: its two env
    actors share it), so a run takes its episodes, teacher episodes and
    :data:`RUN_OVERHEAD_S` back to back, and the runs share the C = nodes x cpus_per_node CPUs
    (never faster than the longest run); the evaluations, UE checks and validations are spread
    over the C CPUs; the reference solves (SUMO MSA iterations: sequential) stay serial.
    Returns the three parts and their ``total``.
    """
    load = sumo_workload(budget, network, workers=1)
    cpus = nodes * cpus_per_node
    overhead = RUN_OVERHEAD_S.get(network, 20.0)
    runs = load["runs"]
    per_run = ((load["training"] * budget.n_envs + load["teacher"]) / runs * seconds_per_episode
               + overhead)
    training = max(per_run, per_run * runs / cpus)
    spread = sum(load[k] for k in ("ue_check", "evaluation", "validation",
                                   "selected_evaluation")) * seconds_per_episode / cpus
    serial = load["reference"] * seconds_per_episode
    parts = {"training": training / 3600, "evaluation": spread / 3600,
             "reference": serial / 3600}
    return {**parts, "total": sum(parts.values())}


# -- the study -----------------------------------------------------------------------------------


def reproduce(network: str, budget_name: str, out_dir: Path | str | None = None,
              workers: int = EvaluationConfig.workers,
              log: Callable[[str], None] | None = None, out_label: str = "out_dir",
              backend: Backend = LOCAL,
              progress: Callable[[int, int], None] | None = None) -> Path:
    """Run the study; returns the path of ``report.md``.

    ``backend``: with Ray the training runs of the study are a sweep of Ray tasks
    (:func:`train_on_ray`) and the evaluations run on ``workers`` Ray actors; the tables are
    those of the local backend. ``progress(done, total)``: the study's training and
    evaluation episodes (one count per study; anaheim has one per incident).

    Raises:
        UsageError: before any work (and before the output directory is created), for an
            unknown network or budget, ``workers`` outside the bounds of
            ``EvaluationConfig.workers``, or an unusable output directory (named ``out_label``).
    """
    if network not in MISMATCH:
        raise UsageError(f"reproduce covers the networks {', '.join(MISMATCH)}, got {network!r}")
    if budget_name not in BUDGETS:
        raise UsageError(f"budget must be one of {', '.join(BUDGETS)}, got {budget_name!r}")
    check_setting(EvaluationConfig, "workers", workers)
    steps = resolve_scenario(network).timing.intervals  # before --out: a refused one leaves none
    budget = BUDGETS[budget_name]
    check_selection_seeds(budget, network)
    if backend.uses_ray:
        connect(backend)  # an unreachable cluster is refused before the folder is made
    out = check_output_dir(out_dir or f"runs/reproduce-{network}-{budget_name}", out_label)
    say = log or (lambda message: None)
    engine = _Engine(workers, backend, progress)
    if network not in INCIDENTS:
        return _study(network, budget, out, engine, say, steps)
    reports = {incident: _study(network, budget, out / f"incident-{incident}", engine, say,
                                steps, incident)
               for incident in INCIDENTS[network]}
    return incidents_report(network, budget, out, reports)


@dataclass
class _StudyCount:
    """One count over a study's training and evaluation episodes, for ``report(done, total)``
    (the command's progress bar): each part reports its own episodes on top of the parts
    finished before it."""

    report: Callable[[int, int], None] | None
    total: int
    done: int = 0

    def part(self) -> Callable[[int], None] | None:
        """The progress callback of the next part (None without a report)."""
        if self.report is None:
            return None
        report, base, total = self.report, self.done, self.total
        return lambda episodes: report(base + episodes, total)

    def finish(self, episodes: int) -> None:
        self.done += episodes
        if self.report is not None:
            self.report(self.done, self.total)


@dataclass(frozen=True)
class _Engine:
    """Where the study's SUMO episodes run: ``workers`` processes or actors, the backend, and
    the Ray sweep's progress callback."""

    workers: int
    backend: Backend = LOCAL
    progress: Callable[[int, int], None] | None = None


def _study(network: str, budget: Budget, out: Path, engine: _Engine,
           say: Callable[[str], None], steps: int, incident: str | None = None) -> Path:
    """One study (every beta and draw) in ``out``, with ``incident`` in every SUMO episode;
    returns the path of its ``report.md``."""
    timings: dict[str, float] = {}
    all_episodes, curves, train_rows, all_runs, train_episodes = [], {}, [], [], []
    selections: list[tuple[float, StudyRun, Selection]] = []
    tag = network if incident is None else f"{network} incident {incident}"
    workers, backend = engine.workers, engine.backend
    planned = {beta: plan_runs(budget, network, beta, out / f"beta-{beta:g}", incident)
               for beta in budget.betas[network]}
    finished_before: dict[Path, bool] = {}
    for beta, runs in planned.items():
        started = time.perf_counter()
        if workers > 1 and prefill_ue_checks(network, beta, runs, budget, workers,
                                             out / f"beta-{beta:g}" / "ue-check", backend):
            timings[f"UE on the training seeds beta={beta:g}"] = time.perf_counter() - started
        for run in runs:
            superseded, finished = run_status(run.directory, network, run.config)
            if superseded:  # made with other settings (e.g. a new default): train it again
                kept = set_aside(run.directory)
                say(f"[{tag}] {_run_name(run, beta)}: made with other settings "
                    f"({superseded[0]}{'; ...' if len(superseded) > 1 else ''}), moved to "
                    f"{kept.name}")
            finished_before[run.directory] = finished
    evaluations = {beta: plan_evaluations(budget, network, out / f"beta-{beta:g}", runs,
                                          incident) for beta, runs in planned.items()}
    count = _StudyCount(engine.progress, sum(
        target_episodes(run.config) for runs in planned.values() for run in runs) + sum(
        len(e.policies) * budget.evaluation_episodes(network, beta)
        for beta, planned_evaluations in evaluations.items() for e in planned_evaluations))
    swept: dict[Path, float] = {}
    if backend.uses_ray:
        todo = [run for runs in planned.values() for run in runs
                if not finished_before[run.directory]]
        say(f"[{tag}] training {len(todo)} runs as Ray tasks")
        started = time.perf_counter()
        report = count.part()
        swept = train_on_ray(network, todo, backend,
                             None if report is None else lambda done, _: report(done))
        count.finish(sum(target_episodes(run.config) for run in todo))
        if todo:
            timings["training sweep on Ray (wall)"] = time.perf_counter() - started
    for beta, runs in planned.items():
        all_runs += runs
        for run in runs:
            name = _run_name(run, beta)
            finished = finished_before[run.directory]
            say(f"[{tag}] training {name} ({run.config.episodes} episodes)"
                + (": finished earlier, skipped" if finished else
                   ": trained on Ray" if run.directory in swept else ""))
            started = time.perf_counter()
            episodes = train(network, run.config, run.directory, resume=True,
                             progress=None if run.directory in swept else count.part(),
                             backend=backend)
            if run.directory not in swept:
                count.finish(target_episodes(run.config))
            seconds = (float("nan") if finished else
                       swept.get(run.directory, time.perf_counter() - started))
            timings[f"train {name}" + (OVERLAPPING if run.directory in swept else "")] = seconds
            curves.setdefault(_curve_name(run, beta), []).append(episodes)
            train_rows.append(training_row(run, beta, episodes, seconds, steps))
            train_episodes.append(tag_training_episodes(run, beta, episodes))
        for evaluation in evaluations[beta]:
            episodes_each = budget.evaluation_episodes(network, beta)
            where = "" if evaluation.draw is None else f" draw={evaluation.draw}"
            say(f"[{tag} beta={beta:g}{where}] evaluating {len(evaluation.policies)} "
                f"policies x {episodes_each} episodes")
            config = EvaluationConfig(policies=evaluation.policies, episodes=episodes_each,
                                      beta=beta, workers=workers, context=evaluation.context,
                                      incidents=evaluation.incidents)
            started = time.perf_counter()
            rows = evaluate(network, config, evaluation.directory, progress=count.part(),
                            backend=backend)
            count.finish(len(evaluation.policies) * episodes_each)
            timings[f"evaluate beta={beta:g}{where}"] = time.perf_counter() - started
            all_episodes.append(tag_episodes(rows, evaluation, beta,
                                             MISMATCH[network] is not None))
            if selection_runs(budget, network, evaluation.runs):
                say(f"[{tag} beta={beta:g}{where}] model selection on "
                    f"{budget.validation_episodes[network]} validation seeds")
                started = time.perf_counter()
                selected, outcomes = selected_episodes(network, budget, beta, evaluation, rows,
                                                       workers, MISMATCH[network] is not None,
                                                       backend)
                timings[f"select beta={beta:g}{where}"] = time.perf_counter() - started
                all_episodes.append(selected)
                selections += [(beta, run, selection) for run, selection in outcomes]
    episodes = pd.concat(all_episodes, ignore_index=True)
    if MISMATCH[network] is not None:
        episodes = broadcast_shared_rows(episodes, "mismatch_seed")
        episodes["mismatch_seed"] = episodes["mismatch_seed"].astype(int)
    order = [*map(_shown_name, references(network)),
             *(run.family for run in before_rl_runs(network, all_runs)),
             *(run.family for run in all_runs),
             *(selected_family(run.family) for _, run, _ in selections)]
    episodes = in_table_order(episodes, order)
    return _report(network, budget, out, episodes, curves, pd.DataFrame(train_rows), all_runs,
                   timings, training_curves(pd.concat(train_episodes, ignore_index=True)),
                   selections, incident)


#: CPUs a training run's learner task declares on Ray. With its env actors
#: (:data:`~transrl_sumo.backends.ray_workers.ENV_ACTOR_CPUS` each) in the run's placement
#: group, a run of two workers takes one CPU of the sweep: a 2-core machine trains two at once.
RUN_TASK_CPUS = 0.5


def run_cpus(config: TrainConfig) -> float:
    """CPUs of a training run on Ray: its learner task and its env actors."""
    return RUN_TASK_CPUS + config.n_envs * ENV_ACTOR_CPUS


#: Marks a stage timing that ran alongside others (a run of a Ray sweep): left out of the total,
#: which counts the sweep's wall time instead.
OVERLAPPING = " (Ray task, overlapping)"


def _train_task(network: str, config: TrainConfig, directory: Path, backend: Backend,
                progress: Callable[[int], None]) -> float:
    """A sweep task: train (or resume) one run; returns its wall time (s)."""
    started = time.perf_counter()
    train(network, config, directory, resume=True, progress=progress, backend=backend)
    return time.perf_counter() - started


def train_on_ray(network: str, runs: Sequence[StudyRun], backend: Backend,
                 progress: Callable[[int, int], None] | None = None) -> dict[Path, float]:
    """Train ``runs`` as Ray tasks at once (each resumes from its checkpoint, as the local
    backend does), their SUMO workers as Ray actors; returns each run's wall time (s) by
    directory. ``progress(done, planned)``: training episodes over the whole sweep."""
    from transrl_sumo.backends.ray_pool import run_tasks

    planned = sum(target_episodes(run.config) for run in runs)
    report = None if progress is None else (lambda done: progress(done, planned))
    seconds = run_tasks(backend, _train_task,
                        [(network, run.config, run.directory, backend) for run in runs],
                        RUN_TASK_CPUS, [run_cpus(run.config) for run in runs], report)
    return {run.directory: s for run, s in zip(runs, seconds, strict=True)}


def incidents_report(network: str, budget: Budget, out: Path, reports: Mapping[str, Path]
                     ) -> Path:
    """The study of a network with incidents (:data:`INCIDENTS`): one sub-study per incident
    in ``out/incident-X`` (its own report and files), and in ``out`` ``summary.csv`` (every
    sub-study's per-family table with an ``incident`` column first) and ``report.md`` (their
    tables one after the other, linking the sub-reports). Returns its path."""
    tables = []
    for incident, report in reports.items():
        table = pd.read_csv(report.parent / "summary.csv")
        table.insert(0, "incident", incident)
        tables.append(table)
    atomic_write_text(out / "summary.csv", pd.concat(tables, ignore_index=True).to_csv(
        index=False, lineterminator="\n"))
    lines = [f"# Reproduction: {network}, budget `{budget.name}`, incidents "
             f"{', '.join(reports)}", "",
             "One comparison per incident scenario (the paper trains one model per incident): "
             "every SUMO episode of a comparison (training, teacher, UE comparison, "
             "evaluation) has the incident; the UE and pre-DSO solves and the CTM do not know "
             "it (it exists in the true system only). `summary.csv` holds every comparison's "
             "table with an `incident` column.", ""]
    for incident, report in reports.items():
        where = report.relative_to(out)
        table = (report.parent / "summary.md").read_text().strip().splitlines()
        if table and table[0].startswith("#"):  # its own title: the heading below says it
            table = table[1:]
        lines += [f"## Incident {incident} ([{where}]({where}))", *table, ""]
    path = out / "report.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


def training_seeds(run: StudyRun) -> range:
    """The demand seeds of a run's training episodes (row k: seed + k)."""
    return run_training_seeds(run.config)


def contiguous(seeds: list[int]) -> list[tuple[int, int]]:
    """``(first, count)`` of each run of consecutive seeds in sorted ``seeds``."""
    spans: list[tuple[int, int]] = []
    for seed in seeds:
        if spans and spans[-1][0] + spans[-1][1] == seed:
            spans[-1] = (spans[-1][0], spans[-1][1] + 1)
        else:
            spans.append((seed, 1))
    return spans


#: Fewer training seeds than this are left to the runs' own (serial) UE comparison: a worker
#: pool costs more than it saves.
PREFILL_MIN_SEEDS = 10


def prefill_ue_checks(network: str, beta: float, runs: list[StudyRun], budget: Budget,
                      workers: int, directory: Path, backend: Backend = LOCAL) -> bool:
    """UE on every training demand seed of ``runs``, in ``workers`` parallel processes, into
    the cache the training runs' UE comparison reads (``ue_episodes``,
    :mod:`transrl_sumo.policies.ue_reference`; the same UE solve, so the same TTT): the
    comparison then simulates nothing. Seeds already cached are not run; each span of missing
    seeds is one evaluation in ``directory`` (resumable like the others). Returns whether it
    ran (not below :data:`PREFILL_MIN_SEEDS` seeds)."""
    seeds = sorted({seed for run in runs if run.config.ue_check for seed in training_seeds(run)})
    context = AssignmentContext(sumo_iterations=budget.sumo_iterations)
    incidents = runs[0].config.incidents if runs else ()  # the comparison's, in every run

    def simulate(missing: list[int]) -> dict[int, float]:
        ttt: dict[int, float] = {}
        for first, count in contiguous(sorted(missing)):
            config = EvaluationConfig(policies=("ue",), episodes=count, seed=first, beta=beta,
                                      workers=workers, context=context, incidents=incidents)
            rows = evaluate(network, config, directory / f"seeds-{first}-{first + count - 1}",
                            backend=backend)
            ttt.update(zip(rows["seed"].astype(int), rows["ttt"].astype(float), strict=True))
        return ttt

    if len(seeds) < PREFILL_MIN_SEEDS:
        return False
    cached_ttt_per_seed(ue_cache_key(resolve_scenario(network), beta, budget.sumo_iterations,
                                     incidents), seeds, simulate)
    return True


def _draw_text(draw: int | None) -> str:
    return "" if draw is None else f" draw={draw}"


def _run_name(run: StudyRun, beta: float) -> str:
    return f"{run.family} #{run.seed} beta={beta:g}{_draw_text(run.draw)}"


def _curve_name(run: StudyRun, beta: float) -> str:
    return f"{run.family}, beta={beta:g}" + ("" if run.draw is None else f", draw {run.draw}")


def _shown_name(policy: str) -> str:
    return DP_LABEL if policy == "dp" else policy


def in_table_order(episodes: pd.DataFrame, families: list[str]) -> pd.DataFrame:
    """Episodes sorted by group, then family in the order of ``families`` (references first,
    then the learners as planned; others last), training seed and demand seed."""
    rank = {name: i for i, name in enumerate(dict.fromkeys(families))}
    keys = [c for c in ("beta", "mismatch_seed") if c in episodes.columns]
    frame = episodes.assign(_rank=episodes["family"].map(rank).fillna(len(rank)))
    frame = frame.sort_values([*keys, "_rank", "train_seed", "seed"], kind="stable",
                              na_position="first")
    return frame.drop(columns="_rank").reset_index(drop=True)


def tag_episodes(rows: pd.DataFrame, evaluation: StudyEvaluation, beta: float,
                 with_draws: bool) -> pd.DataFrame:
    """An evaluation's episodes named for the study: a model's rows get its family,
    training seed and the member name ``family #seed``; ``dp`` is shown as :data:`DP_LABEL`;
    ``beta`` (and ``mismatch_seed``, NaN for policies shared by the draws) in front."""
    frame = rows.drop(columns=[c for c in ("family", "train_seed") if c in rows.columns])
    families = {run.model: run.family for run in evaluation.runs}
    learned = frame["spec"].isin(list(families))
    frame.loc[learned, "policy"] = frame.loc[learned, "spec"].map(families)
    frame.loc[frame["spec"] == "dp", "policy"] = _shown_name("dp")
    frame = assign_training_seeds(frame, {run.model: run.seed for run in evaluation.runs})
    if with_draws:
        frame.insert(0, "mismatch_seed", math.nan if evaluation.draw is None
                     else float(evaluation.draw))
    frame.insert(0, "beta", beta)
    return frame


# -- training results ----------------------------------------------------------------------------

def sumo_episode_columns(run_dir: Path) -> dict[str, float | str]:
    """The SUMO episodes of a run by purpose, from ``sumo_episodes`` in its finished.json:
    ``warmup_episodes`` (training episodes with warm-up actions, of ``warmup_actions``:
    uniform, teacher or none), ``imitation_episodes`` (the teacher's imitation rollouts) and
    ``teacher_rollouts`` (the warm start's noisy teacher episodes), both besides the training
    episodes, and ``sumo_episodes`` (all of them); NaN where the run records nothing."""
    columns: dict[str, float | str] = {"warmup_episodes": math.nan, "warmup_actions": "",
                                       "imitation_episodes": math.nan,
                                       "teacher_rollouts": math.nan, "sumo_episodes": math.nan}
    try:
        counts = json.loads((run_dir / "finished.json").read_text()).get("sumo_episodes")
    except (OSError, ValueError, AttributeError):
        return columns
    if not isinstance(counts, dict):
        return columns
    for column, key in (("warmup_episodes", "warmup"), ("imitation_episodes", "imitation"),
                        ("teacher_rollouts", "teacher_rollouts"), ("sumo_episodes", "total")):
        if isinstance(counts.get(key), int | float):
            columns[column] = float(counts[key])
    columns["warmup_actions"] = str(counts.get("warmup_actions", ""))
    return columns


def _column_mean(episodes: pd.DataFrame, column: str) -> float:
    return float(episodes[column].astype(float).mean()) if column in episodes else math.nan


def overridden_share(episodes: pd.DataFrame, steps_per_episode: int) -> float:
    """Share of training steps whose action the safety fallback overrode (``overridden_steps``
    per episode); NaN if the run records none."""
    if "overridden_steps" not in episodes or not len(episodes):
        return math.nan
    return float(episodes["overridden_steps"].sum()) / (len(episodes) * steps_per_episode)


def training_row(run: StudyRun, beta: float, episodes: pd.DataFrame, seconds: float,
                 steps_per_episode: int) -> dict:
    """One row of ``training.csv``: the run, its episodes and the SUMO episodes outside them,
    wall times (s), the teacher's imitation error and the shares of training episodes worse
    than UE and of steps overridden (``steps_per_episode``: the scenario's intervals)."""
    teacher_file = run.directory / "teacher.json"
    try:
        mse = json.loads(teacher_file.read_text()).get("imitation_mse") \
            if teacher_file.is_file() else None
    except (OSError, ValueError):
        mse = None
    row: dict[str, object] = {"beta": beta}
    if _has_draw_column(run):
        row["mismatch_seed"] = _draw_cell(run)
    row.update({
        "run": run.family, "train_seed": run.seed, "episodes": len(episodes),
        **sumo_episode_columns(run.directory), "seconds": seconds,
        "wall_s_per_episode": _column_mean(episodes, "wall_seconds"),
        "teacher_mse": mse, "share_worse_than_ue": _column_mean(episodes, "worse_than_ue"),
        "share_overridden_steps": overridden_share(episodes, steps_per_episode),
        **run_trend_columns(episodes, f"training episodes of {_run_name(run, beta)}")})
    return row


def _has_draw_column(run: StudyRun) -> bool:
    return run.draw is not None or run.config.mismatch is not None


def _draw_cell(run: StudyRun) -> int | str:
    """The run's ``mismatch_seed`` cell: its draw, or ``shared`` (by the draws)."""
    return run.draw if run.draw is not None else "shared"


def tag_training_episodes(run: StudyRun, beta: float, episodes: pd.DataFrame) -> pd.DataFrame:
    """A run's training episodes with ``beta`` (and ``mismatch_seed``: :func:`_draw_cell`),
    ``run`` (its family) and ``train_seed`` in front, for :func:`training_curves`."""
    keys: dict[str, object] = {"beta": beta}
    if _has_draw_column(run):
        keys["mismatch_seed"] = _draw_cell(run)
    keys |= {"run": run.family, "train_seed": run.seed}
    frame = episodes.copy()
    for i, (column, value) in enumerate(keys.items()):
        frame.insert(i, column, [value] * len(frame))
    return frame


def training_curves(train_episodes: pd.DataFrame) -> pd.DataFrame:
    """The training-curve table (:func:`~transrl_sumo.evaluation.curves.curve_table`): per
    beta (and draw) and run one row per training seed and one pooled over the seeds; with
    draws also one pooled over the draws (``mismatch_seed`` = ``pooled``). Empty (no columns
    but the keys) if no run records ``ue_ttt``."""
    with_draws = "mismatch_seed" in train_episodes.columns
    groups = ["beta", "mismatch_seed"] if with_draws else ["beta"]
    if "ue_ttt" not in train_episodes.columns:
        return pd.DataFrame(columns=[*groups, "run", "train_seed"])
    measured = train_episodes[train_episodes["ue_ttt"].notna()]
    return curve_table(measured, group_by=groups,
                       pool_over="mismatch_seed" if with_draws else None)


# -- the report ----------------------------------------------------------------------------------


def study_summaries(episodes: pd.DataFrame, with_draws: bool) -> tuple[pd.DataFrame,
                                                                        pd.DataFrame]:
    """(per family, per training seed) summaries with the paired difference to pre-DSO.

    With draws the family table has the group column ``draw``: one block per mismatch draw
    and one ``pooled`` over the draws (each draw against its own pre-DSO).
    """
    groups = ["beta", "mismatch_seed"] if with_draws else ["beta"]
    options = {"reference": "ue", "paired_with": PAIRED_WITH}
    members = summarise_policies(episodes, group_by=groups, **options)
    families = summarise_policies(episodes, group_by=groups, by_family=True, **options)
    if not with_draws:
        return families, members
    pooled = summarise_policies(episodes, group_by=["beta"], by_family=True,
                                pool_over=["mismatch_seed"], **options)
    per_draw = families.rename(columns={"mismatch_seed": "draw"})
    per_draw["draw"] = per_draw["draw"].astype(int).astype(str)
    pooled.insert(1, "draw", "pooled")
    combined = pd.concat([per_draw, pooled], ignore_index=True)
    combined.attrs = dict(families.attrs)
    return combined, members


def half_width_lines(summary: pd.DataFrame, target: float, rule: tuple[str, float],
                     network: str) -> list[str]:
    """Per group, the widest half-width of the paired interval vs pre-DSO (and whose)."""
    shown = summary[(summary["policy"] != PAIRED_WITH) & summary["diff_ci_low_veh_h"].notna()]
    if shown.empty:
        return []
    groups = list(summary.columns[: list(summary.columns).index("policy")])
    lines = [f"Widest half-width of the 95 % interval of Δ vs {PAIRED_WITH} (the rule: at most "
             f"{target:g} veh·h on {rule[0]} at beta {rule[1]:g}):", ""]
    for key, rows in shown.groupby(groups, sort=False):
        key = key if isinstance(key, tuple) else (key,)
        half = (rows["diff_ci_high_veh_h"] - rows["diff_ci_low_veh_h"]) / 2
        widest = rows.loc[half.idxmax(), "policy"]
        label = ", ".join(f"{g} = {v}" for g, v in zip(groups, key, strict=True))
        ruled = network == rule[0] and math.isclose(float(key[0]), rule[1])
        verdict = ("" if not ruled else
                   " — within the rule" if half.max() <= target else " — **misses the rule**")
        lines.append(f"- {label} (n = {int(rows['n_pairs'].max())}): {half.max():.2f} veh·h "
                     f"({widest}){verdict}")
    return lines + [""]


def training_markdown(training: pd.DataFrame) -> str:
    """The training table: 3 decimals, the imitation MSE (action units squared) in e-notation."""
    shown = training.round(3)
    if "teacher_mse" in shown.columns:
        shown["teacher_mse"] = [f"{float(v):.1e}" if v is not None and not pd.isna(v) else "nan"
                                for v in training["teacher_mse"]]
    return shown.to_markdown(index=False)


def fallback_table(training: pd.DataFrame, runs: list[StudyRun]) -> str:
    """Markdown: per comparison, the safety-fallback run beside its twin without the fallback
    (same sigma and training seed): shares of training episodes worse than UE, and of training
    steps overridden."""
    keys = [c for c in ("beta", "mismatch_seed") if c in training.columns]
    rows = []
    for run in (r for r in runs if r.twin is not None):
        def share(family: str, run: StudyRun = run) -> pd.Series:
            match = training[(training["run"] == family) & (training["train_seed"] == run.seed)
                             & (training["beta"] == run.config.beta)]
            if "mismatch_seed" in training.columns:
                match = match[match["mismatch_seed"] == run.draw]
            return match.iloc[0] if len(match) else pd.Series(dtype=object)

        on, off = share(run.family), share(str(run.twin))
        rows.append([*(str(on.get(k, "")) for k in keys), str(run.twin), str(run.seed),
                     f"{float(off.get('share_worse_than_ue', math.nan)):.3f}",
                     f"{float(on.get('share_worse_than_ue', math.nan)):.3f}",
                     f"{float(on.get('share_overridden_steps', math.nan)):.3f}"])
    if not rows:
        return "No safety-fallback run in this budget.\n"
    distance = next(r.config.fallback_distance for r in runs if r.twin is not None)
    head = [*keys, "run", "training seed", "worse than UE, fallback off",
            f"worse than UE, fallback on (distance {distance:g})", "overridden steps, on"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---:|" * len(head)]
    lines += ["| " + " | ".join(cells) + " |" for cells in rows]
    return "\n".join(lines) + "\n"


def curve_markdown(curve_rows: pd.DataFrame) -> str:
    """The training-curve table: the keys, then the mean excess over same-seed UE (veh·h, 2
    decimals) of the first and last third and Δ with its Welch interval, and the verdict."""
    if curve_rows.empty or "curve" not in curve_rows.columns:
        return "No training run records UE on its demand seeds.\n"
    keys = list(curve_rows.columns[: list(curve_rows.columns).index("episodes") + 1])
    head = [*keys, "first third (veh·h)", "last third (veh·h)",
            "Δ last − first (veh·h) [95 % Welch]", "curve"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---:|" * len(head)]
    for _, row in curve_rows.iterrows():
        cells = [f"{row[k]:g}" if isinstance(row[k], float) else str(row[k]) for k in keys]
        cells += [_two(row["excess_first_third_veh_h"]), _two(row["excess_last_third_veh_h"]),
                  f"{_two(row['excess_change_veh_h'])} [{_two(row['excess_change_ci_low_veh_h'])}"
                  f", {_two(row['excess_change_ci_high_veh_h'])}]", str(row["curve"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _two(value: float) -> str:
    return "nan" if math.isnan(float(value)) else f"{float(value):+.2f}"


def curve_style(train_episodes: int) -> PlotStyle:
    """``training.png``'s style: a moving average over a third of a run's ``train_episodes``
    (the span of the first/last-third comparison; at least 1 episode)."""
    return PlotStyle(rolling_window=max(1, train_episodes // 3))


def mean_curves(curves: dict[str, list[pd.DataFrame]]) -> dict[str, pd.DataFrame]:
    """Per family (and beta, draw) the training curve averaged over its training seeds per
    episode index (``ttt``, and ``ue_ttt`` and ``return`` where every seed has them)."""
    averaged = {}
    for name, tables in curves.items():
        columns = [c for c in ("ttt", "ue_ttt", "return") if all(c in t for t in tables)]
        stacked = pd.concat([t[["episode", *columns]] for t in tables])
        averaged[name] = stacked.groupby("episode", as_index=False)[columns].mean()
    return averaged


def _report(network: str, budget: Budget, out: Path, episodes: pd.DataFrame,
            curves: dict[str, list[pd.DataFrame]], training: pd.DataFrame,
            runs: list[StudyRun], timings: dict[str, float], curve_rows: pd.DataFrame,
            selections: Sequence[tuple[float, StudyRun, Selection]] = (),
            incident: str | None = None) -> Path:
    with_draws = MISMATCH[network] is not None
    families, members = study_summaries(episodes, with_draws)
    where = "" if incident is None else f", incident {incident}"
    title = f"{network}{where}, budget {budget.name}: TTT on common random demand"
    write_summary(families, out, title)
    atomic_write_text(out / "summary_seeds.csv", members.to_csv(index=False, lineterminator="\n"))
    write_episodes_csv(episodes, out / "episodes.csv")
    atomic_write_text(out / "training.csv", training.to_csv(index=False))
    atomic_write_text(out / "training_curve.csv", curve_rows.to_csv(index=False))
    if selections:
        atomic_write_text(out / "selection.csv", selection_frame(selections).to_csv(index=False))
    groups = ["beta", "mismatch_seed"] if with_draws else ["beta"]
    by_family = episodes.assign(policy=episodes["family"])
    plot_ttt_distribution(by_family, out / "ttt.png", title, group_by=groups)
    plot_paired_differences(families, out / "paired_differences.png",
                            f"{network}: TTT − TTT({PAIRED_WITH}) per demand seed, mean and "
                            "95 % interval")
    style = curve_style(budget.train_episodes[network])
    plot_training_curves(mean_curves(curves), out / "training.png",
                         f"{network}: training episodes (mean over training seeds)", style=style)
    betas = sorted(episodes["beta"].unique())
    shown_beta = betas[len(betas) // 2]  # the middle beta (0.1 in the paper's settings)
    shown = by_family[by_family["beta"] == shown_beta]
    if with_draws:
        shown = shown[shown["mismatch_seed"] == shown["mismatch_seed"].min()]
    plot_policy_evolution(mean_first_path_ratio(shown), out / "policy_evolution.png",
                          f"{network}, beta={shown_beta:g}: share of the first path (mean over "
                          "episodes and training seeds)",
                          interval_s=resolve_scenario(network).timing.interval)
    eval_rows = episodes.groupby("beta")["wall_seconds"].mean()
    known = [v for k, v in timings.items() if not math.isnan(v) and not k.endswith(OVERLAPPING)]
    lines = [f"# Reproduction: {network}{where}, budget `{budget.name}`", "",
             *design_lines(network, budget), "",
             summary_markdown(families, title),
             *half_width_lines(families, HALF_WIDTH_TARGET, HALF_WIDTH_AT, network),
             *reference_lines(network), "",
             summary_markdown(members, f"{network}: one row per training seed"),
             "## Training", "", training_markdown(training), "",
             "SUMO episodes per run: `episodes` training episodes (of which `warmup_episodes` "
             "with warm-up actions, `warmup_actions`), plus `imitation_episodes` (the teacher's "
             "imitation of pre-DSO) and `teacher_rollouts` (the warm start's noisy teacher "
             "episodes, into the replay buffer) before them; `sumo_episodes` is the total. "
             "`share_worse_than_ue`: training episodes with TTT above UE's on the same demand "
             "seed; `share_overridden_steps`: training steps where the safety fallback "
             "executed the teacher's action. `seconds`: nan for a run finished earlier. "
             "`excess_*`, `curve`: the training curve against UE, below.", "",
             "### Training curve against UE on the same demand seed", "",
             curve_markdown(curve_rows), CURVE_METHOD + " In `training.png` the top panel "
             f"shows e with its {style.rolling_window}-episode trailing mean (mean over "
             "training seeds).", "",
             "### Safety fallback", "", fallback_table(training, runs),
             *selection_lines(selections),
             "Mean wall time per evaluation episode and worker (s): "
             + ", ".join(f"beta={b:g}: {s:.2f}" for b, s in eval_rows.items()), "",
             "## Stage timings (s)", "",
             *(f"- {k}: {v:.1f}" for k, v in timings.items()),
             f"- total of the stages run now: {sum(known):.1f}", "",
             "Figures: `ttt.png`, `paired_differences.png`, `training.png`, "
             "`policy_evolution.png`.", "",
             "Budget: " + json.dumps({k: v for k, v in asdict(budget).items()
                                      if k not in ("teacher", "warm_start")}, default=str)]
    report = out / "report.md"
    atomic_write_text(report, "\n".join(lines) + "\n")
    return report


def selection_lines(selections: Sequence[tuple[float, StudyRun, Selection]]) -> list[str]:
    """The report's section on model selection (none without it)."""
    if not selections:
        return []
    return ["### Model selection on validation seeds (beyond the paper)", "",
            "Per default-sigma TransRL run, its trained model and its model before RL "
            "(warm-started, acting as pre-DSO) rolled out deterministically on the same "
            f"validation demand seeds (the block below the evaluation seeds "
            f"{VALIDATION_SEED_END}..; disjoint from every training seed); rule: "
            f"{selections[0][2].rule}. The rows `...,{SELECTED})` of the tables are the "
            "evaluation episodes of the model kept (nothing retrained). Mean validation TTT, "
            "veh·h:", "", selection_markdown(selections)]


def design_lines(network: str, budget: Budget) -> list[str]:
    """The study's design in a few lines (what is compared on what)."""
    counts = budget.eval_episodes[network]
    per_beta = (f"{counts}" if isinstance(counts, int)
                else ", ".join(f"{n} at beta {b:g}" for b, n in counts.items()))
    lines = [f"Training: {budget.train_episodes[network]} episodes per run, training seeds "
             f"{', '.join(map(str, budget.seeds_of(network)))} for every learner (seed s: demand "
             "seeds s, s + 1, ...). Evaluation: every policy on the same demand seeds "
             f"{EvaluationConfig.seed}.. ({per_beta} episodes per policy)."]
    validation = budget.validation_episodes.get(network, 0)
    if validation > 0:
        seeds = validation_seeds(validation)
        lines.append(f"Model selection on validation seeds (beyond the paper): every "
                     f"default-sigma TransRL run against its model before RL on demand seeds "
                     f"{seeds[0]}-{seeds[-1]}; family `...,{SELECTED})`.")
    if MISMATCH[network] is not None:
        low, high = MISMATCH[network]
        lines.append(f"CTM mismatch ±{low:.0%}–{high:.0%}, draws (mismatch seeds) "
                     f"{', '.join(map(str, budget.mismatch_seeds))}: the teacher, pre-DSO and "
                     "DSO of a draw share its CTM; UE, so-sumo, SAC and PPO use no CTM and are "
                     "shared by the draws.")
    return lines


def reference_lines(network: str) -> list[str]:
    notes = {"dso": "dso: SO on the CTM with the episode's realised demand (an oracle)",
             "so-sumo": "so-sumo: SO solved in SUMO itself with mean demand (pre-DSO with a "
                        "perfect model)",
             "dp": f"{DP_LABEL}: the DP stochastic optimum of a point-queue model, reading "
                   "SUMO's true bottleneck queue every interval (a reference, not deployable)"}
    shown = [notes[r] for r in references(network) if r in notes]
    return ["References: " + "; ".join(shown) + "."] if shown else []


__all__ = ["BUDGETS", "INCIDENTS", "Budget", "MISMATCH", "StudyEvaluation", "StudyRun",
           "incidents_report", "plan_evaluations", "plan_runs", "reproduce"]
