"""Model selection on validation seeds (an option beyond the paper).

After training, the trained policy and the policy before any RL update (TransRL's warm-started
``initial_model.zip``, which acts as pre-DSO) are rolled out deterministically on the same
``N`` validation demand seeds (common random numbers, one :func:`~.evaluate.evaluate` of both
into ``<directory>/validation/``), and the trained one is **kept only if its mean validation
TTT is strictly lower** (the rule; a tie keeps the model before RL). The paired difference
TTT(trained) − TTT(before RL) with its 95 % Student-t interval is recorded beside the choice,
for information only: it does not enter the rule.

**Validation seeds** (:func:`validation_seeds`): the block right below the evaluation seeds,
``VALIDATION_SEED_END - N .. VALIDATION_SEED_END - 1`` (980..999 for N = 20; the studies and
``evaluate`` start at 1000). They are never evaluation seeds, and :func:`select_model` refuses
(:class:`~transrl_sumo.errors.UsageError`, one line) a block that meets the given evaluation
seeds or the run's training demand seeds (``TrainConfig.seed`` + k for episode k; the
imitation and teacher-rollout seeds lie at 1.9e9.. and cannot meet it).

**Record**: ``<directory>/selection.json`` (:data:`SELECTION_FILE`, written atomically): the
validation seeds, both TTT series (veh·s), the means, the paired difference and the choice,
under a key that hashes everything the rollouts depend on (the validation evaluation's episode
keys: scenario files, beta, settings, both policies with their model and config.json hashes,
seeds). A later call with the same key returns the record without simulating anything; with
another key (e.g. a retrained model) it is recomputed, the validation episode log re-running
only the episodes it lacks.

Users: :func:`select_run` for one finished run (``transrl-sumo train --select-on-validation N``)
and ``reproduce`` for every default-sigma TransRL run of a budget with
``Budget.validation_episodes`` (its ``...,selected)`` rows reuse the evaluation episodes of the
model kept).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from transrl_sumo.backends.config import LOCAL, Backend
from transrl_sumo.cache import cache_key
from transrl_sumo.errors import UsageError
from transrl_sumo.evaluation.episode_log import episode_keys
from transrl_sumo.evaluation.evaluate import EvaluationConfig, evaluate
from transrl_sumo.evaluation.metrics import mean_interval
from transrl_sumo.io import atomic_write_text
from transrl_sumo.policies import AssignmentContext
from transrl_sumo.rl.baselines import AlgorithmChoice
from transrl_sumo.rl.training import TrainConfig, planned_episodes
from transrl_sumo.rl.warm_start import INITIAL_MODEL, warm_start_on
from transrl_sumo.scenario.registry import scenario_directory

#: The record of a selection, in the run directory.
SELECTION_FILE = "selection.json"
#: The validation rollouts' evaluation directory, in the run directory.
VALIDATION_DIR = "validation"
#: Validation seeds end right below this seed: the first evaluation seed of the studies and of
#: ``evaluate`` (:class:`~.evaluate.EvaluationConfig`'s default seed, 1000).
VALIDATION_SEED_END: int = EvaluationConfig.seed
#: The rule, as stated in the record.
RULE = "keep the trained model only if its mean validation TTT is strictly lower"


def validation_seeds(episodes: int) -> range:
    """The ``episodes`` validation demand seeds: ``VALIDATION_SEED_END - episodes`` ..
    ``VALIDATION_SEED_END - 1``.

    Raises:
        UsageError: for fewer than 1 or more than :data:`VALIDATION_SEED_END` episodes.
    """
    if not 1 <= episodes <= VALIDATION_SEED_END:
        raise UsageError(f"validation episodes must be in [1, {VALIDATION_SEED_END}] (seeds "
                         f"below the evaluation seeds {VALIDATION_SEED_END}..), got {episodes}")
    return range(VALIDATION_SEED_END - episodes, VALIDATION_SEED_END)


def check_validation_seeds(seeds: Iterable[int], training: Iterable[int],
                           evaluation: Iterable[int], where: str) -> None:
    """Refuse validation ``seeds`` that meet the ``training`` or ``evaluation`` demand seeds.

    Raises:
        UsageError: one line naming ``where`` (e.g. the run directory), the overlap and its
            first seeds.
    """
    wanted = set(seeds)
    for kind, others in (("training", training), ("evaluation", evaluation)):
        common = sorted(wanted & set(others))
        if common:
            shown = ", ".join(map(str, common[:5])) + (", ..." if len(common) > 5 else "")
            raise UsageError(
                f"{where}: validation seeds {min(wanted)}-{max(wanted)} overlap {len(common)} "
                f"{kind} demand seed(s) ({shown}); validation seeds must be disjoint from both "
                f"(they are the {len(wanted)} seeds below {VALIDATION_SEED_END})")


@dataclass(frozen=True)
class Selection:
    """The outcome of :func:`select_model`.

    Attributes:
        trained, before_rl: the two policy specifications compared (model files or names).
        kept: the specification kept (one of the two).
        seeds: the validation demand seeds.
        trained_ttt, before_rl_ttt: TTT per validation seed, veh·s, in the order of ``seeds``.
        difference_veh_h, ci_low_veh_h, ci_high_veh_h: mean paired difference TTT(trained) −
            TTT(before RL), veh·h, and its 95 % Student-t interval (NaN for one seed).
        rule: the rule applied (:data:`RULE`); key: the record's key (module docstring).
    """

    trained: str
    before_rl: str
    kept: str
    seeds: tuple[int, ...]
    trained_ttt: tuple[float, ...]
    before_rl_ttt: tuple[float, ...]
    difference_veh_h: float
    ci_low_veh_h: float
    ci_high_veh_h: float
    rule: str
    key: str

    @property
    def kept_trained(self) -> bool:
        return self.kept == self.trained

    @property
    def trained_mean_veh_h(self) -> float:
        return sum(self.trained_ttt) / len(self.trained_ttt) / 3600.0

    @property
    def before_rl_mean_veh_h(self) -> float:
        return sum(self.before_rl_ttt) / len(self.before_rl_ttt) / 3600.0

    def brief(self) -> dict[str, Any]:
        """The choice in a few fields (``train --select-on-validation`` prints them)."""
        return {"kept": "trained" if self.kept_trained else "before RL",
                "kept_model": self.kept, "validation_seeds": [self.seeds[0], self.seeds[-1]],
                "trained_veh_h": self.trained_mean_veh_h,
                "before_rl_veh_h": self.before_rl_mean_veh_h,
                "diff_veh_h": self.difference_veh_h,
                "diff_ci_veh_h": [self.ci_low_veh_h, self.ci_high_veh_h]}

    def as_record(self) -> dict[str, Any]:
        return {**asdict(self), "kept_trained": self.kept_trained,
                "trained_mean_veh_h": self.trained_mean_veh_h,
                "before_rl_mean_veh_h": self.before_rl_mean_veh_h}

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> Selection:
        """Raises KeyError / TypeError / ValueError on a record of another shape."""
        selection = cls(
            trained=str(record["trained"]), before_rl=str(record["before_rl"]),
            kept=str(record["kept"]), seeds=tuple(int(s) for s in record["seeds"]),
            trained_ttt=tuple(float(v) for v in record["trained_ttt"]),
            before_rl_ttt=tuple(float(v) for v in record["before_rl_ttt"]),
            difference_veh_h=float(record["difference_veh_h"]),
            ci_low_veh_h=float(record["ci_low_veh_h"]),
            ci_high_veh_h=float(record["ci_high_veh_h"]), rule=str(record["rule"]),
            key=str(record["key"]))
        if selection.kept not in (selection.trained, selection.before_rl) or not (
                len(selection.seeds) == len(selection.trained_ttt)
                == len(selection.before_rl_ttt) > 0):
            raise ValueError("inconsistent selection record")
        return selection


def decide(trained: str, before_rl: str, seeds: tuple[int, ...], trained_ttt: tuple[float, ...],
           before_rl_ttt: tuple[float, ...], key: str = "") -> Selection:
    """Apply :data:`RULE` to the TTTs (veh·s) of both policies on the same ``seeds``."""
    interval = mean_interval([(a - b) / 3600.0 for a, b in
                              zip(trained_ttt, before_rl_ttt, strict=True)])
    kept = trained if sum(trained_ttt) < sum(before_rl_ttt) else before_rl
    return Selection(trained, before_rl, kept, seeds, trained_ttt, before_rl_ttt,
                     interval.mean, interval.low, interval.high, RULE, key)


def read_selection(path: Path, key: str) -> Selection | None:
    """The record in ``path`` if it parses and carries ``key``, else None (recompute)."""
    try:
        selection = Selection.from_record(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return selection if selection.key == key else None


def select_model(network: str | Path, trained: str, before_rl: str, directory: Path | str, *,
                 episodes: int, beta: float = EvaluationConfig.beta,
                 workers: int = EvaluationConfig.workers,
                 context: AssignmentContext | None = None,
                 training_seeds: Iterable[int] = (),
                 evaluation_seeds: Iterable[int] = (),
                 incidents: tuple[str, ...] = (), sumo_mode: str | None = None,
                 guidance: str | None = None, backend: Backend = LOCAL) -> Selection:
    """Choose between ``trained`` and ``before_rl`` (policy specifications: a
    ``PATH/model.zip`` or any policy of ``evaluate``) on ``episodes`` validation seeds.

    See the module docstring for the seeds, the rule and the record
    (``directory/selection.json``; the rollouts in ``directory/validation/``). ``beta``:
    demand variation of the rollouts; ``context``: settings of assignment-based policies
    (default: ``AssignmentContext()``); ``incidents``, ``sumo_mode``, ``guidance``: the
    simulated system, as in :class:`EvaluationConfig` (a run's own, for :func:`select_run`);
    ``backend``: where the rollouts run.

    Raises:
        UsageError: before any simulation, for two equal specifications, a number of
            episodes out of range, or validation seeds meeting ``training_seeds`` or
            ``evaluation_seeds``.
    """
    directory = Path(directory)
    if trained == before_rl:
        raise UsageError(f"{directory}: model selection needs two different policies, got "
                         f"{trained!r} twice")
    seeds = validation_seeds(episodes)
    check_validation_seeds(seeds, training_seeds, evaluation_seeds, str(directory))
    config = EvaluationConfig(policies=(trained, before_rl), episodes=episodes, seed=seeds[0],
                              beta=beta, incidents=incidents, sumo_mode=sumo_mode,
                              guidance=guidance, workers=workers,
                              context=context or AssignmentContext())
    tasks = [(spec, i, seed) for i, seed in enumerate(seeds) for spec in config.policies]
    key = cache_key("model_selection", {"rule": RULE, "episodes": episode_keys(
        scenario_directory(network), config, tasks)})
    record = directory / SELECTION_FILE
    stored = read_selection(record, key)
    if stored is not None:
        return stored
    rows = evaluate(network, config, directory / VALIDATION_DIR, backend=backend)
    ttt = {spec: rows[rows["spec"] == spec].set_index("seed")["ttt"].astype(float)
           for spec in config.policies}
    selection = decide(trained, before_rl, tuple(seeds),
                       tuple(float(ttt[trained][s]) for s in seeds),
                       tuple(float(ttt[before_rl][s]) for s in seeds), key)
    atomic_write_text(record, json.dumps(selection.as_record(), indent=2) + "\n")
    return selection


def run_training_seeds(config: TrainConfig) -> range:
    """The demand seeds of a run's training episodes: ``seed`` .. ``seed`` + planned episodes
    − 1 (episode k has seed ``seed`` + k, :mod:`transrl_sumo.rl.training`)."""
    episodes = planned_episodes(config, AlgorithmChoice(algo=config.algo))
    return range(config.seed, config.seed + episodes)


def default_evaluation_seeds() -> range:
    """The evaluation seeds of a default ``evaluate`` (1000 .. 1000 + episodes − 1)."""
    return range(EvaluationConfig.seed, EvaluationConfig.seed + EvaluationConfig.episodes)


def check_run_selection(config: TrainConfig, episodes: int, where: str) -> None:
    """What ``train --select-on-validation N`` checks before training: the run is
    warm-started (it then saves ``initial_model.zip``) and its training demand seeds and the
    default evaluation seeds miss the N validation seeds.

    Raises:
        UsageError: one line naming ``where``.
    """
    if not warm_start_on(config):
        raise UsageError(f"{where}: model selection compares the trained model with the one "
                         f"before RL ({INITIAL_MODEL}), which only a warm-started run saves "
                         "(TransRL, or --warm-start on)")
    try:
        seeds = validation_seeds(episodes)
    except UsageError as exc:
        raise UsageError(f"{where}: {exc}") from None
    check_validation_seeds(seeds, run_training_seeds(config), default_evaluation_seeds(), where)


def select_run(network: str | Path, config: TrainConfig, run_dir: Path | str, episodes: int,
               workers: int = EvaluationConfig.workers, backend: Backend = LOCAL) -> Selection:
    """:func:`select_model` for a finished run in ``run_dir`` trained with ``config``: its
    ``model.zip`` against its ``initial_model.zip`` at the run's beta, on ``episodes``
    validation seeds (``train --select-on-validation``).

    Raises:
        UsageError: as :func:`check_run_selection`, or without ``initial_model.zip``.
    """
    run_dir = Path(run_dir)
    check_run_selection(config, episodes, str(run_dir))
    initial = run_dir / INITIAL_MODEL
    if not initial.is_file():
        raise UsageError(f"{initial}: missing (model selection needs the model before RL)")
    context = AssignmentContext(mismatch=config.mismatch, mismatch_seed=config.mismatch_seed)
    return select_model(network, str(run_dir / "model.zip"), str(initial), run_dir,
                        episodes=episodes, beta=config.beta, workers=workers, context=context,
                        training_seeds=run_training_seeds(config),
                        evaluation_seeds=default_evaluation_seeds(),
                        incidents=config.incidents, sumo_mode=config.sumo_mode,
                        guidance=config.guidance, backend=backend)


__all__ = ["RULE", "SELECTION_FILE", "VALIDATION_DIR", "VALIDATION_SEED_END", "Selection",
           "check_run_selection", "check_validation_seeds", "decide", "default_evaluation_seeds",
           "read_selection", "run_training_seeds", "select_model", "select_run",
           "validation_seeds"]
