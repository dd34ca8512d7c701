"""Evaluation on common random demand: every policy x the same episode seeds, in parallel.

Episodes run in worker processes (``forkserver``), each holding one SUMO environment and the
policies it was asked for. Assignment-based policies are solved once in the parent first, so
workers only read the cache. Results: ``episodes.csv`` (one row per policy and episode),
``summary.csv`` / ``summary.md`` (mean, SD, CVaR, CTTRaR against ``ue``), ``ttt.png`` and
``policy_evolution.png``, all written atomically into the output directory.

``sumo_mode`` and ``guidance`` override the scenario's own modes for every policy (an
assignment-based policy solved in SUMO is solved in that mode) and, like beta and the
incidents, are part of every episode's identity (:mod:`.episode_log`): an evaluation in another
mode into the same directory reuses none of its episodes.
"""

from __future__ import annotations

import logging
import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from transrl_sumo.backends.config import LOCAL, Backend, connect
from transrl_sumo.demand import beta_setting
from transrl_sumo.errors import SimulationError
from transrl_sumo.evaluation.episode_log import (
    EPISODE_LOG,
    EpisodeLogWriter,
    episode_keys,
    read_episode_log,
    relocated_rows,
)
from transrl_sumo.evaluation.metrics import assign_training_seeds, summarise_policies
from transrl_sumo.evaluation.plots import plot_policy_evolution, plot_ttt_distribution
from transrl_sumo.evaluation.tables import write_summary
from transrl_sumo.io import atomic_write_text, check_output_dir
from transrl_sumo.policies import AssignmentContext
from transrl_sumo.policies.rollout import run_episode
from transrl_sumo.rl.learned import check_policy_spec, policy_from_spec, read_model_config
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.scenario.registry import resolve_scenario, scenario_directory
from transrl_sumo.settings import (
    MAX_EPISODES,
    MAX_WORKERS,
    SettingError,
    check_seed_span,
    distinct_names,
    seed_setting,
    setting,
    validate,
)
from transrl_sumo.sumo.env import (
    EnvConfig,
    RoutingEnv,
    guidance_setting,
    incident_problem,
    incidents_setting,
    own_settings_as_none,
    simulated_scenario,
    sumo_mode_setting,
)

log = logging.getLogger(__name__)
#: Times the workers are restarted after one of them died (a killed SUMO, out of memory).
MAX_POOL_RESTARTS = 3


def parse_policies(text: str) -> tuple[str, ...]:
    """``"ue, pre-dso,"`` -> ("ue", "pre-dso") (blanks and empty items dropped)."""
    return tuple(p.strip() for p in text.split(",") if p.strip())


def policies_problem(value: object) -> str | None:
    """A settings ``check``: at least one policy, none twice."""
    if value == ():
        return "needs at least one policy, got none"
    return distinct_names(value)


@dataclass(frozen=True)
class EvaluationConfig:
    """An evaluation.

    Attributes:
        policies: policy specifications (see ``transrl-sumo simulate --policy``).
        episodes: episodes per policy; seeds ``seed .. seed + episodes - 1`` for all.
        beta: demand variation; incidents: scenario incidents applied in SUMO.
        sumo_mode, guidance: SUMO's model and where ratios apply; None = the scenario's own.
        workers: parallel worker processes.
        context: settings of the assignment-based policies (mismatch, iterations).
    """

    policies: tuple[str, ...] = setting(
        help="policies to compare, comma-separated, e.g. ue,pre-dso,dso,runs/transrl/model.zip",
        check=policies_problem, parse=parse_policies, metavar="P1,P2,...")
    episodes: int = setting(100, help="episodes per policy", low=1, high=MAX_EPISODES)
    seed: int = seed_setting(1000, help="seed of the first episode")
    beta: float = beta_setting()
    incidents: tuple[str, ...] = incidents_setting()
    sumo_mode: str | None = sumo_mode_setting()
    guidance: str | None = guidance_setting()
    workers: int = setting(2, help="parallel worker processes (one SUMO each)", low=1,
                           high=MAX_WORKERS)
    context: AssignmentContext = AssignmentContext()

    def __post_init__(self) -> None:
        validate(self)
        check_seed_span(EvaluationConfig, self.seed, self.episodes)


def evaluation_scenario(network: str | Path, config: EvaluationConfig) -> Scenario:
    """The scenario as the evaluation simulates it (``sumo_mode`` and ``guidance`` applied).

    Raises:
        UsageError: en-route guidance that cannot watch a decision edge (one line).
    """
    return simulated_scenario(resolve_scenario(network), config.sumo_mode, config.guidance)


def training_condition_warnings(network: str | Path, config: EvaluationConfig) -> list[str]:
    """One line per ``PATH/model.zip`` of ``config`` whose training run saw another system than
    this evaluation: other incidents, SUMO model or guidance (from the run's ``config.json``;
    a recorded None is the scenario's own setting, an absent one a run from before the
    setting existed: none / the scenario's own). Evaluating in other conditions is a
    legitimate robustness test, so this warns and does not refuse."""
    own = resolve_scenario(network)
    evaluated = simulated_scenario(own, config.sumo_mode, config.guidance)
    here = {"incidents": sorted(config.incidents), "mode": evaluated.simulation.mode,
            "guidance": evaluated.guidance.mode}
    lines = []
    for spec in config.policies:
        if not spec.endswith(".zip"):
            continue
        record, _ = read_model_config(Path(spec).parent / "config.json")
        train = record["train"]
        there = {"incidents": sorted(train.get("incidents") or []),
                 "mode": train.get("sumo_mode") or own.simulation.mode,
                 "guidance": train.get("guidance") or own.guidance.mode}
        changed = [f"{name} {there[name]!r} in training, {here[name]!r} here"
                   for name in here if there[name] != here[name]]
        if changed:
            lines.append(f"{spec}: trained in other conditions ({'; '.join(changed)})")
    return lines


def recorded_config(network: str | Path, config: EvaluationConfig) -> EvaluationConfig:
    """``config`` with a mode equal to the scenario's own as None: ``--sumo-mode micro`` on a
    micro scenario is the same evaluation as no flag (the same episode identities)."""
    sumo_mode, guidance = own_settings_as_none(resolve_scenario(network), config.sumo_mode,
                                               config.guidance)
    return replace(config, sumo_mode=sumo_mode, guidance=guidance)


def check_inputs(network: str | Path, config: EvaluationConfig, out_dir: Path | str,
                 out_label: str = "out_dir", backend: Backend = LOCAL) -> Path:
    """Everything :func:`evaluate` can check before any solve or simulation: the output
    directory (created, last, so that a refused run leaves no new folder; named
    ``out_label`` in the error), the scenario, its incidents and every policy specification
    (names, ratios, model files and their config.json). Returns the output directory.

    Raises:
        TransRLError: one line naming the field, file or specification.
    """
    scenario = evaluation_scenario(network, config)
    problem = incident_problem(scenario, config.incidents)
    if problem is not None:
        raise SettingError(EvaluationConfig, "incidents", problem)
    for spec in config.policies:
        check_policy_spec(spec, scenario)
    if backend.uses_ray:
        connect(backend)  # an unreachable cluster is refused here, before the folder exists
    return check_output_dir(out_dir, out_label)


class EpisodeWorker:
    """A worker's SUMO environment and the policies it was asked for (a worker process of the
    local pool, or a Ray actor)."""

    def __init__(self, network: str, config: EvaluationConfig) -> None:
        import torch as th

        th.set_num_threads(1)  # tiny policy networks; the worker's time is SUMO's
        scenario = evaluation_scenario(network, config)
        self.env = RoutingEnv(scenario, EnvConfig(beta=config.beta, incidents=config.incidents))
        self.policies = {spec: policy_from_spec(spec, scenario, config.context)
                         for spec in config.policies}

    def run(self, task: tuple[str, int, int]) -> dict:
        """One episode: ``task`` = (policy specification, episode index, demand seed)."""
        spec, episode, seed = task
        result = run_episode(self.env, self.policies[spec], seed, episode)
        row = result.as_dict()
        row["spec"] = spec
        row["first_path_ratio"] = [float(r) for r in result.first_path_ratio]
        return row


@dataclass
class _Process:
    """The local pool's per-process worker (it holds the process's libsumo simulation)."""

    worker: EpisodeWorker | None = None


_PROCESS = _Process()  # one per worker process


def _init_worker(network: str, config: EvaluationConfig) -> None:
    _PROCESS.worker = EpisodeWorker(network, config)


def _run(task: tuple[str, int, int]) -> dict:
    assert _PROCESS.worker is not None
    return _PROCESS.worker.run(task)


def evaluate(network: str | Path, config: EvaluationConfig, out_dir: Path | str,
             progress: Callable[[int], None] | None = None,
             backend: Backend = LOCAL) -> pd.DataFrame:
    """Run the evaluation and write its tables and plots; returns the episodes table.

    ``backend``: episodes run in ``config.workers`` local processes or Ray actors (one SUMO
    each; on Ray a dead actor is replaced and only its episode runs again); the same table
    either way.

    Every finished (policy, episode) row is appended to ``out_dir/episode_log.jsonl`` at once
    (fsync'd): a re-run of the same evaluation (e.g. after an interruption, also with the models
    moved to another directory) simulates only the episodes missing there and gives the same
    table (:mod:`.episode_log`). A SUMO worker that
    dies (killed, out of memory) restarts the workers, at most :data:`MAX_POOL_RESTARTS` times
    with one warning line each, and every finished episode is kept.

    Raises:
        SimulationError: when the workers died more often than that (one line; a re-run
            continues).
    """
    check_inputs(network, config, out_dir, backend=backend)  # before any solve or simulation
    for line in training_condition_warnings(network, config):
        log.warning(line)
    out_dir = Path(out_dir)
    directory = scenario_directory(network)
    config = recorded_config(directory, config)
    scenario = evaluation_scenario(directory, config)
    for spec in config.policies:  # fail early on bad specs; fill the solution cache
        policy_from_spec(spec, scenario, config.context)
    seeds = [config.seed + i for i in range(config.episodes)]
    tasks = [(spec, i, seed) for i, seed in enumerate(seeds) for spec in config.policies]
    keys = episode_keys(directory, config, tasks)
    log_path = out_dir / EPISODE_LOG
    logged = read_episode_log(log_path)
    rows = {i: logged[key] for i, key in enumerate(keys) if key in logged}
    rows |= relocated_rows(directory, config, tasks,
                           (i for i in range(len(tasks)) if i not in rows), logged)
    todo = [i for i in range(len(tasks)) if i not in rows]
    if progress is not None and rows:
        progress(len(rows))
    if backend.uses_ray and todo:
        _simulate_on_ray(backend, directory, config, tasks, keys, todo, rows, log_path,
                         progress)
        todo = []
    restarts = 0
    while todo:
        try:
            _simulate(directory, config, tasks, keys, todo, rows, log_path, progress)
        except BrokenProcessPool:
            restarts += 1
            if restarts > MAX_POOL_RESTARTS:
                raise SimulationError(
                    f"SUMO workers died {restarts} times; {len(rows)} of {len(tasks)} episodes "
                    f"are kept in {log_path}: re-run the same command to continue") from None
            log.warning("a SUMO worker died; restarted the workers (%d of %d episodes kept, "
                        "restart %d of %d)", len(rows), len(tasks), restarts, MAX_POOL_RESTARTS)
        todo = [i for i in range(len(tasks)) if i not in rows]
    episodes = distinct_model_names(pd.DataFrame([rows[i] for i in range(len(tasks))]))
    write_results(scenario.name, episodes, out_dir, config, scenario.timing.interval)
    return episodes


def _simulate(directory: Path, config: EvaluationConfig, tasks: list[tuple[str, int, int]],
              keys: list[str], todo: list[int], rows: dict[int, dict], log_path: Path,
              progress: Callable[[int], None] | None) -> None:
    """Simulate the tasks ``todo`` in a pool of ``config.workers`` SUMO processes, adding each
    finished row to ``rows`` and to the episode log at once (raises BrokenProcessPool if a
    worker dies; the rows finished until then are kept)."""
    context = multiprocessing.get_context("forkserver")
    # workers fork from a server that imported torch/SB3/libsumo once (effective only if
    # the process's forkserver is not running yet)
    context.set_forkserver_preload([__name__])
    with ProcessPoolExecutor(max_workers=config.workers, mp_context=context,
                             initializer=_init_worker,
                             initargs=(str(directory), config)) as pool, \
            EpisodeLogWriter(log_path) as episode_log:
        for i, row in zip(todo, pool.map(_run, [tasks[i] for i in todo]), strict=True):
            episode_log.append(keys[i], row)
            rows[i] = row
            if progress is not None:
                progress(len(rows))


def _simulate_on_ray(backend: Backend, directory: Path, config: EvaluationConfig,
                     tasks: list[tuple[str, int, int]], keys: list[str], todo: list[int],
                     rows: dict[int, dict], log_path: Path,
                     progress: Callable[[int], None] | None) -> None:
    """:func:`_simulate` on ``config.workers`` Ray actors (rows logged as they finish)."""
    from transrl_sumo.backends.ray_pool import run_on_actors

    with EpisodeLogWriter(log_path) as episode_log:
        def finished(position: int, row: dict) -> None:
            i = todo[position]
            episode_log.append(keys[i], row)
            rows[i] = row
            if progress is not None:
                progress(len(rows))

        run_on_actors(backend, EpisodeWorker, (str(directory), config),
                      [tasks[i] for i in todo], config.workers, finished,
                      max_restarts=MAX_POOL_RESTARTS)


def _train_seed(spec: str) -> int | None:
    """The training seed in a model's config.json (None if it names none)."""
    seed = read_model_config(Path(spec).parent / "config.json")[0]["train"].get("seed")
    return seed if isinstance(seed, int) else None


def distinct_model_names(episodes: pd.DataFrame) -> pd.DataFrame:
    """Policies of different specifications that share a name (e.g. the training seeds of one
    learner, all labelled ``transrl(sigma=0.1)``) made distinct: a model becomes
    ``label #seed`` (:func:`~transrl_sumo.evaluation.metrics.member_name`, the seed from its
    config.json; columns ``family`` and ``train_seed`` added); a model whose name still repeats
    (e.g. ``initial_model.zip`` beside ``model.zip`` of one run) gets its file name added,
    ``label #seed [initial_model.zip]``, and any other repeat is named by its specification.
    Unique names are kept."""
    specs = episodes.groupby("policy", sort=False)["spec"].unique()
    shared = [str(spec) for many in specs if len(many) > 1 for spec in many]
    if not shared:
        return episodes
    seeds = {spec: seed for spec in shared
             if spec.endswith(".zip") and (seed := _train_seed(spec)) is not None}
    named = assign_training_seeds(episodes, seeds)
    for policy, many in named.groupby("policy", sort=False)["spec"].unique().items():
        if len(many) < 2:
            continue
        files = {spec: f"{policy} [{Path(spec).name}]" for spec in many}
        unique = len(set(files.values())) == len(files)
        rows = named["policy"] == policy
        name = named.loc[rows, "spec"].map(files) if unique else named.loc[rows, "spec"]
        named.loc[rows, "policy"] = name
        named.loc[rows, "family"] = name
    return named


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
             + (f", incidents: {', '.join(config.incidents)}" if config.incidents else "")
             + (f", SUMO {config.sumo_mode}" if config.sumo_mode else "")
             + (f", {config.guidance} guidance" if config.guidance else ""))
    write_summary(summary, out_dir, title)
    plot_ttt_distribution(episodes, out_dir / "ttt.png", title)
    plot_policy_evolution(mean_first_path_ratio(episodes), out_dir / "policy_evolution.png",
                          f"{scenario_name}: share of the first path of the first controlled "
                          "OD (mean over episodes)", interval_s=interval_s)
    atomic_write_text(out_dir / "evaluation.json", pd.Series(
        {k: str(v) for k, v in asdict(config).items()}).to_json(indent=2))
