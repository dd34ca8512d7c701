"""Solving DUE / SO on a chosen model, with an on-disk cache of solutions.

This module sits above the CTM, the DTA solvers and the SUMO loader and wires them together:
``solve_assignment(scenario, AssignmentSpec(...))``. Solutions of deterministic problems (mean
demand or a fixed episode seed) are cached in the ``solutions`` kind of :mod:`transrl_sumo.cache`,
the key hashing the scenario's content, every setting and the solver version, so pre-DSO and UE
are solved once. A damaged cached solution is re-solved (one warning line).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from numbers import Real
from pathlib import Path
from typing import Any, Literal

import numpy as np

from transrl_sumo.cache import cache_key, read_json, write_json
from transrl_sumo.ctm import CTMConfig
from transrl_sumo.demand import beta_setting, realise_demand
from transrl_sumo.dta import CTMLoader, SolverConfig, solve
from transrl_sumo.dta.gradient_so import GradientConfig, solve_gradient
from transrl_sumo.dta.msa import BestIterate, Iteration
from transrl_sumo.scenario.fingerprint import scenario_fingerprint
from transrl_sumo.scenario.load import SCENARIO_FILE
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.scenario.ue_baseline import (
    StoredBaseline,
    follows_ue_baseline,
    paths_digest,
    source_digest,
    write_ue_baseline,
)
from transrl_sumo.settings import SettingError, seed_setting, setting, validate

#: Bump when solver semantics change, so old cached solutions are not reused.
SOLVER_VERSION = 1

#: Cache kind of solutions.
SOLUTIONS = "solutions"

#: SO solvers (:attr:`AssignmentSpec.solver`).
SO_SOLVERS = ("msa", "gradient", "best")
#: The default SO solver, chosen by measurement (README "System optimum by exact gradient"):
#: the projected gradient is within 0.001 % of the analytic optimum where MSA is +0.21 %, and
#: lower on every bundled network's CTM (two-route -1.87 %, corridor -1.51 %).
DEFAULT_SO_SOLVER = "gradient"
#: The solver of every solve that is not SO on the CTM (DUE, SUMO): always MSA.
MSA = "msa"


#: Most MSA iterations on the CTM (a converged solve of a bundled network needs < 500).
MAX_CTM_ITERATIONS = 10_000
#: Most MSA iterations in SUMO (each one is a full SUMO episode).
MAX_SUMO_ITERATIONS = 1_000


def mismatch_problem(value: Any) -> str | None:
    """A settings ``check``: None, or a (LOW, HIGH) pair with 0 <= LOW <= HIGH < 1."""
    if value is None:
        return None
    if not (isinstance(value, tuple) and len(value) == 2
            and all(isinstance(x, Real) and not isinstance(x, bool) and np.isfinite(x)
                    for x in value)):
        return f"must be a (LOW, HIGH) pair of finite numbers or None, got {value!r}"
    low, high = value
    if not 0 <= low <= high < 1:
        return (f"needs 0 <= LOW <= HIGH < 1 (speeds and capacities are scaled by "
                f"1 +- U[LOW, HIGH]), got {low:g}:{high:g}")
    return None


def parse_mismatch(text: str | None) -> tuple[float, float] | None:
    """``"0.1:0.2"`` -> (0.1, 0.2); None/"" -> None. The range is checked by the
    configurations (:func:`mismatch_problem`).

    Raises:
        ValueError: if the text is not two numbers separated by ``:``.
    """
    if not text:
        return None
    try:
        low, high = (float(x) for x in text.split(":"))
    except ValueError:
        raise ValueError(f"must look like LOW:HIGH (e.g. 0.1:0.2), got {text!r}") from None
    return (low, high)


def parse_demand(text: str) -> int | None:
    """``"mean"`` -> None, ``"episode:SEED"`` -> SEED (its range is checked by the spec).

    Raises:
        ValueError: for any other text.
    """
    if text == "mean":
        return None
    if text.startswith("episode:"):
        try:
            return int(text.removeprefix("episode:"))
        except ValueError:
            pass
    raise ValueError(f"must be 'mean' or 'episode:SEED', got {text!r}")


def parse_method(text: str) -> str:
    """Command-line method -> spec method: ``so`` -> ``so``, ``ue`` (or ``due``) -> ``due``.

    Raises:
        ValueError: for any other text.
    """
    methods = {"so": "so", "ue": "due", "due": "due"}
    if text not in methods:
        raise ValueError(f"must be so or ue, got {text!r}")
    return methods[text]


def mismatch_setting(help: str = "CTM mismatch: perturb each link's speed and capacity by "
                     "1 +- U[LOW, HIGH] (None: the model as calibrated)") -> Any:
    """The ``mismatch`` field of a configuration (None by default)."""
    return setting(None, help=help, check=mismatch_problem, parse=parse_mismatch,
                   metavar="LOW:HIGH")


def mismatch_seed_setting(help: str = "seed of the CTM mismatch") -> Any:
    """The ``mismatch_seed`` field of a configuration (0 by default)."""
    return seed_setting(0, help=help)


def dt_setting() -> Any:
    """The CTM time step field, s: :class:`CTMConfig`'s default, in [0.1, 60] (cells are v*dt
    long)."""
    return setting(CTMConfig.dt, help="CTM time step, s", low=0.1, high=60.0)


def ctm_iterations_setting(help: str = "MSA iterations on the CTM at most") -> Any:
    """MSA iterations on the CTM: :class:`SolverConfig`'s default, in [1, MAX_CTM_ITERATIONS]."""
    return setting(SolverConfig.max_iterations, help=help, low=1, high=MAX_CTM_ITERATIONS)


def so_solver_setting(help: str) -> Any:
    """The SO solver on the CTM (:data:`SO_SOLVERS`, default :data:`DEFAULT_SO_SOLVER`)."""
    return setting(DEFAULT_SO_SOLVER, help=help, choices=SO_SOLVERS)


def so_solver_key(settings: dict[str, Any], name: str) -> dict[str, Any]:
    """``settings`` without ``name`` where it is ``msa``: keys (solutions, episodes, rewards)
    made before the SO solver was a setting were all MSA and stay valid."""
    if settings.get(name) == MSA:
        settings = {k: v for k, v in settings.items() if k != name}
    return settings


def sumo_iterations_setting(
        help: str = "MSA iterations in SUMO (each one a full SUMO episode)") -> Any:
    """MSA iterations in SUMO: 30 by default, in [1, MAX_SUMO_ITERATIONS]."""
    return setting(30, help=help, low=1, high=MAX_SUMO_ITERATIONS)


@dataclass(frozen=True)
class AssignmentSpec:
    """What to solve (bounds: :func:`transrl_sumo.settings.setting` metadata of each field).

    Attributes:
        method: ``"so"`` or ``"due"``.
        model: ``"ctm"`` (the physics model) or ``"sumo"`` (the true system).
        mismatch: CTM perturbation range (low, high), or None.
        mismatch_seed: seed of that perturbation (also SUMO's seed for the SUMO model).
        demand_seed: None = mean demand; else the demand of that episode seed (with ``beta``).
        beta: demand variation for ``demand_seed``.
        max_iterations: MSA iterations at most.
        dt: CTM time step, s.
        solver: the SO solver on the CTM (:data:`SO_SOLVERS`); None (the default) becomes
            :data:`DEFAULT_SO_SOLVER` for SO on the CTM and ``msa`` for every other solve (DUE,
            the SUMO model), which only MSA does.
    """

    method: Literal["so", "due"] = setting(
        "so", help="so (system optimum) or ue (dynamic user equilibrium)",
        choices=("so", "due"), parse=parse_method, metavar="so|ue")
    model: Literal["ctm", "sumo"] = setting(
        "ctm", help="solve on the CTM (physics model) or in SUMO (the true system)",
        choices=("ctm", "sumo"))
    mismatch: tuple[float, float] | None = mismatch_setting()
    mismatch_seed: int = mismatch_seed_setting(
        "seed of the CTM mismatch (CTM) or of SUMO (SUMO model)")
    demand_seed: int | None = seed_setting(
        None, help="mean demand, or the demand of episode SEED (drawn with beta)",
        parse=parse_demand, metavar="mean|episode:SEED",
        why="None: the mean demand; else the SEED of episode:SEED")
    beta: float = beta_setting("demand variation of an episode demand (demand_seed)")
    max_iterations: int = ctm_iterations_setting("iterations at most (MSA or gradient)")
    dt: float = dt_setting()
    solver: Literal["msa", "gradient", "best"] | None = setting(
        None, help="SO solver on the CTM: msa (approximate marginal cost), gradient (exact "
        "marginal cost, projected gradient) or best (both, the lower TTT); default: gradient "
        "for SO on the CTM, msa (the only one) for DUE and on SUMO", choices=SO_SOLVERS,
        metavar="msa|gradient|best")

    def __post_init__(self) -> None:
        validate(self)
        if self.mismatch is not None and self.model == "sumo":
            raise SettingError(AssignmentSpec, "mismatch",
                               "applies to the CTM model only, not to model 'sumo'")
        exact = self.method == "so" and self.model == "ctm"  # the exact marginal cost is
        if self.solver is None:  # the CTM's TTT gradient: MSA elsewhere
            object.__setattr__(self, "solver", DEFAULT_SO_SOLVER if exact else MSA)
        elif self.solver != MSA and not exact:
            raise SettingError(AssignmentSpec, "solver",
                               f"{self.solver!r} needs method so on model ctm (the exact "
                               "marginal cost is the CTM's TTT gradient); use msa")


@dataclass(frozen=True)
class AssignmentResult(BestIterate):
    """Ratios per OD (intervals x paths) and the convergence history of a solve."""

    spec: AssignmentSpec
    ratios: list[np.ndarray]
    history: tuple[Iteration, ...]
    best_iteration: int
    seconds: float
    from_cache: bool
    #: the solver whose solution this is ("msa" or "gradient"; for ``best`` the lower TTT's)
    chosen: str = "msa"


def _cache_key(scenario: Scenario, spec: AssignmentSpec) -> str:
    described = so_solver_key(asdict(spec), "solver")
    return cache_key(SOLUTIONS, {"scenario": scenario_fingerprint(scenario), "spec": described,
                                 "solver": SOLVER_VERSION})


def _encode(result: AssignmentResult) -> dict[str, Any]:
    return {"ratios": [r.tolist() for r in result.ratios],
            "history": [asdict(h) for h in result.history],
            "best_iteration": result.best_iteration, "seconds": result.seconds,
            "chosen": result.chosen}


def _decoder(scenario: Scenario, spec: AssignmentSpec) -> Callable[[Any], AssignmentResult]:
    """Turn a cached solution back into a result, raising ValueError/KeyError/TypeError if its
    shape does not fit ``scenario`` (one (intervals, paths) ratio array in [0, 1] per OD)."""

    def decode(data: Any) -> AssignmentResult:
        ratios = [np.asarray(r, dtype=float) for r in data["ratios"]]
        shapes = [(scenario.timing.intervals, od.n_paths) for od in scenario.ods]
        if [r.shape for r in ratios] != shapes:
            raise ValueError(f"ratio shapes {[r.shape for r in ratios]}, expected {shapes}")
        if not all(np.all((r >= -1e-9) & (r <= 1 + 1e-9)) for r in ratios):
            raise ValueError("ratios outside [0, 1] (or not numbers)")
        history = tuple(Iteration(**h) for h in data["history"])
        best = data["best_iteration"]
        if not isinstance(best, int) or not 0 <= best < len(history):
            raise ValueError(f"best_iteration {best!r} outside the {len(history)} iterations")
        chosen = data.get("chosen", "msa")
        if chosen not in ("msa", "gradient"):
            raise ValueError(f"chosen solver {chosen!r}")
        return AssignmentResult(spec=spec, ratios=ratios, history=history, best_iteration=best,
                                seconds=float(data["seconds"]), from_cache=True, chosen=chosen)

    return decode


def _vehicles(scenario: Scenario, spec: AssignmentSpec) -> np.ndarray:
    return realise_demand(scenario, spec.beta, spec.demand_seed).counts.astype(float)


@dataclass(frozen=True)
class Solved(BestIterate):
    """Ratios per OD, history and best iterate of one solve; ``chosen``: "msa" or
    "gradient"; ``seconds``: both solvers' for ``best``."""

    ratios: list[np.ndarray]
    history: tuple[Iteration, ...]
    best_iteration: int
    seconds: float
    chosen: str


def solve_on_loader(loader: Any, vehicles: np.ndarray, method: str, solver: str,
                    max_iterations: int,
                    on_iteration: Callable[[Iteration], None] | None = None) -> Solved:
    """Solve ``method`` on ``loader`` (a :class:`~transrl_sumo.dta.loading.NetworkLoader`;
    a :class:`CTMLoader` for ``gradient``/``best``) with ``solver`` (:data:`SO_SOLVERS`):
    ``best`` runs MSA and the gradient solver and keeps the lower TTT (a tie: MSA)."""
    candidates = []
    if solver in ("msa", "best"):
        solution = solve(loader, vehicles,
                         SolverConfig(method=method, max_iterations=max_iterations),
                         on_iteration=on_iteration)
        candidates.append(Solved(ratios=solution.ratios, history=solution.history,
                                 best_iteration=solution.best_iteration,
                                 seconds=solution.seconds, chosen="msa"))
    if solver in ("gradient", "best"):
        ratios, history, best, _ = solve_gradient(
            loader.network, vehicles, GradientConfig(max_iterations=max_iterations),
            on_iteration=on_iteration)
        candidates.append(Solved(ratios=ratios, history=history, best_iteration=best,
                                 seconds=history[-1].seconds, chosen="gradient"))
    chosen = min(candidates, key=lambda c: c.ttt)
    return replace(chosen, seconds=sum(c.seconds for c in candidates))


def solve_assignment(scenario: Scenario, spec: AssignmentSpec, use_cache: bool = True,
                     on_iteration: Callable[[Iteration], None] | None = None,
                     ) -> AssignmentResult:
    """Solve (or read from the cache) the assignment described by ``spec``."""
    key = _cache_key(scenario, spec)
    if use_cache:
        cached = read_json(SOLUTIONS, key, _decoder(scenario, spec))
        if cached is not None:
            return cached
    if spec.model == "ctm":
        loader = CTMLoader(scenario, CTMConfig(dt=spec.dt, mismatch=spec.mismatch,
                                               mismatch_seed=spec.mismatch_seed))
    else:
        from transrl_sumo.sumo.loader import SumoLoader

        loader = SumoLoader(scenario, seed=spec.mismatch_seed)
    solved = solve_on_loader(loader, _vehicles(scenario, spec), spec.method, spec.solver,
                             spec.max_iterations, on_iteration)
    result = AssignmentResult(spec=spec, ratios=solved.ratios, history=solved.history,
                              best_iteration=solved.best_iteration, seconds=solved.seconds,
                              from_cache=False, chosen=solved.chosen)
    if use_cache:
        write_json(SOLUTIONS, key, _encode(result))
    return result


@dataclass(frozen=True)
class UEBaselineSpec:
    """How ``transrl-sumo baseline`` solves the stored UE baseline (DUE by MSA, mean demand,
    over every OD that follows the baseline: :func:`solve_ue_baseline`).

    Attributes:
        model: ``"sumo"`` (the true system, each iteration a SUMO episode) or ``"ctm"``.
        max_iterations: MSA iterations at most (SUMO: at most :data:`MAX_SUMO_ITERATIONS`).
        seed: SUMO's seed (model ``sumo``; the CTM is deterministic).
        dt: CTM time step, s (model ``ctm``).
    """

    model: Literal["ctm", "sumo"] = setting(
        "sumo", help="solve in SUMO (the true system) or on the CTM (physics model)",
        choices=("ctm", "sumo"))
    max_iterations: int = sumo_iterations_setting(
        "MSA iterations at most (in SUMO each one a full SUMO episode)")
    seed: int = seed_setting(0, help="SUMO's seed (model sumo)")
    dt: float = dt_setting()

    def __post_init__(self) -> None:
        validate(self)


def solve_ue_baseline(scenario: Scenario, spec: UEBaselineSpec,
                      on_iteration: Callable[[Iteration], None] | None = None,
                      ) -> StoredBaseline:
    """The dynamic user equilibrium (mean demand) over every OD following the UE baseline:
    the controlled ODs and the uncontrolled ones without an explicit ``baseline`` (held at
    it otherwise), so uncontrolled ODs meet the congestion the controlled ones make at UE.
    Returns the per-interval ratios of the ODs that follow the baseline, with the settings
    and the gap reached. Does not read the scenario's current stored baseline (the assigned
    ODs start from free-flow all-or-nothing), so the result does not depend on it."""
    if spec.model == "ctm":
        loader = CTMLoader(scenario, CTMConfig(dt=spec.dt))
    else:
        from transrl_sumo.sumo.loader import SumoLoader

        loader = SumoLoader(scenario, seed=spec.seed)
    vehicles = realise_demand(scenario, 0.0, None).counts.astype(float)
    solution = solve(loader, vehicles,
                     SolverConfig(method="due", max_iterations=spec.max_iterations,
                                  assign="baseline"),
                     on_iteration=on_iteration)
    ratios, paths = {}, {}
    for od, r in zip(scenario.ods, solution.ratios, strict=True):
        if follows_ue_baseline(od):
            rows = r / r.sum(axis=1, keepdims=True)
            ratios[od.id] = tuple(tuple(float(v) for v in row) for row in rows)
            paths[od.id] = paths_digest(od.paths)
    settings = {**asdict(spec), "simulation": asdict(scenario.simulation),
                "guidance": scenario.guidance.mode, "solver": SOLVER_VERSION}
    return StoredBaseline(
        scenario=source_digest(scenario.directory / SCENARIO_FILE), settings=settings,
        gap=solution.gap, ttt=solution.ttt, iterations=len(solution.history),
        best_iteration=solution.best_iteration, seconds=solution.seconds,
        intervals=scenario.timing.intervals, ratios=ratios, paths=paths)


def store_ue_baseline(scenario: Scenario, stored: StoredBaseline) -> Path:
    """Write ``stored`` beside the scenario's scenario.toml (or into the cache if that
    directory is read-only); return the path. The next load of the scenario follows it."""
    return write_ue_baseline(scenario.directory / SCENARIO_FILE, stored)


def ratios_table(scenario: Scenario, ratios: list[np.ndarray]) -> str:
    """CSV text ``od,interval,path,ratio`` (one row per OD, interval and path)."""
    lines = ["od,interval,path,ratio"]
    for od, r in zip(scenario.ods, ratios, strict=True):
        for k in range(r.shape[0]):
            for p in range(r.shape[1]):
                lines.append(f"{od.id},{k},{p},{r[k, p]:.6f}")
    return "\n".join(lines) + "\n"


def convergence_table(history: tuple[Iteration, ...]) -> str:
    """CSV text ``iteration,gap,ttt,seconds``, and ``spread`` (s) for the gradient solver."""
    if any(h.spread is None for h in history):
        lines = ["iteration,gap,ttt,seconds"]
        lines += [f"{h.iteration},{h.gap:.8f},{h.ttt:.3f},{h.seconds:.4f}" for h in history]
    else:
        lines = ["iteration,gap,ttt,seconds,spread"]
        lines += [f"{h.iteration},{h.gap:.8f},{h.ttt:.3f},{h.seconds:.4f},{h.spread:.4f}"
                  for h in history]
    return "\n".join(lines) + "\n"
