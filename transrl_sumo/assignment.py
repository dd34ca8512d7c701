"""Solving DUE / SO on a chosen model, with an on-disk cache of solutions.

This module sits above the CTM, the DTA solvers and the SUMO loader and wires them together:
``solve_assignment(scenario, AssignmentSpec(...))``. Solutions of deterministic problems (mean
demand or a fixed episode seed) are cached under ``<cache root>/solutions/<key>.json``, the key
hashing the scenario's content and every setting, so pre-DSO and UE are solved once.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from transrl_sumo.ctm import CTMConfig
from transrl_sumo.demand import realise_demand
from transrl_sumo.dta import CTMLoader, SolverConfig, solve
from transrl_sumo.dta.msa import BestIterate, Iteration
from transrl_sumo.errors import UsageError
from transrl_sumo.io import atomic_write_text
from transrl_sumo.scenario.build import cache_root
from transrl_sumo.scenario.fingerprint import scenario_fingerprint
from transrl_sumo.scenario.model import Scenario

#: Bump when solver semantics change, so old cached solutions are not reused.
SOLVER_VERSION = 1


@dataclass(frozen=True)
class AssignmentSpec:
    """What to solve.

    Attributes:
        method: ``"so"`` or ``"due"``.
        model: ``"ctm"`` (the physics model) or ``"sumo"`` (the true system).
        mismatch: CTM perturbation range (low, high), or None.
        mismatch_seed: seed of that perturbation (also SUMO's seed for the SUMO model).
        demand_seed: None = mean demand; else the demand of that episode seed (with ``beta``).
        beta: demand variation for ``demand_seed``.
        max_iterations: MSA iterations at most.
        dt: CTM time step, s.
    """

    method: Literal["so", "due"] = "so"
    model: Literal["ctm", "sumo"] = "ctm"
    mismatch: tuple[float, float] | None = None
    mismatch_seed: int = 0
    demand_seed: int | None = None
    beta: float = 0.1
    max_iterations: int = 100
    dt: float = 5.0

    def __post_init__(self) -> None:
        if self.method not in ("so", "due"):
            raise UsageError(f"method must be so or ue, got {self.method!r}")
        if self.model not in ("ctm", "sumo"):
            raise UsageError(f"model must be ctm or sumo, got {self.model!r}")
        if self.max_iterations < 1:
            raise UsageError("--max-iter must be at least 1")
        if self.mismatch is not None and self.model == "sumo":
            raise UsageError("--mismatch applies to the CTM model only")


@dataclass(frozen=True)
class AssignmentResult(BestIterate):
    """Ratios per OD (intervals x paths) and the convergence history of a solve."""

    spec: AssignmentSpec
    ratios: list[np.ndarray]
    history: tuple[Iteration, ...]
    best_iteration: int
    seconds: float
    from_cache: bool


def parse_mismatch(text: str | None) -> tuple[float, float] | None:
    """``"0.1:0.2"`` -> (0.1, 0.2); None/"" -> None."""
    if not text:
        return None
    try:
        low, high = (float(x) for x in text.split(":"))
    except ValueError:
        raise UsageError(f"--mismatch must look like LOW:HIGH (e.g. 0.1:0.2), got {text!r}") \
            from None
    if not 0 <= low <= high < 1:
        raise UsageError(f"--mismatch needs 0 <= LOW <= HIGH < 1, got {text!r}")
    return (low, high)


def _cache_key(scenario: Scenario, spec: AssignmentSpec) -> str:
    payload = json.dumps({"scenario": scenario_fingerprint(scenario), "spec": asdict(spec),
                          "version": SOLVER_VERSION}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:32]


def _vehicles(scenario: Scenario, spec: AssignmentSpec) -> np.ndarray:
    return realise_demand(scenario, spec.beta, spec.demand_seed).counts.astype(float)


def solve_assignment(scenario: Scenario, spec: AssignmentSpec, use_cache: bool = True,
                     on_iteration: Callable[[Iteration], None] | None = None,
                     ) -> AssignmentResult:
    """Solve (or read from the cache) the assignment described by ``spec``."""
    path = cache_root() / "solutions" / f"{_cache_key(scenario, spec)}.json"
    if use_cache and path.exists():
        data = json.loads(path.read_text())
        return AssignmentResult(
            spec=spec, ratios=[np.array(r) for r in data["ratios"]],
            history=tuple(Iteration(**h) for h in data["history"]),
            best_iteration=data["best_iteration"], seconds=data["seconds"], from_cache=True)
    if spec.model == "ctm":
        loader = CTMLoader(scenario, CTMConfig(dt=spec.dt, mismatch=spec.mismatch,
                                               mismatch_seed=spec.mismatch_seed))
    else:
        from transrl_sumo.sumo.loader import SumoLoader

        loader = SumoLoader(scenario, seed=spec.mismatch_seed)
    solution = solve(loader, _vehicles(scenario, spec),
                     SolverConfig(method=spec.method, max_iterations=spec.max_iterations),
                     on_iteration=on_iteration)
    result = AssignmentResult(spec=spec, ratios=solution.ratios, history=solution.history,
                              best_iteration=solution.best_iteration,
                              seconds=solution.seconds, from_cache=False)
    if use_cache:
        atomic_write_text(path, json.dumps({
            "ratios": [r.tolist() for r in result.ratios],
            "history": [asdict(h) for h in result.history],
            "best_iteration": result.best_iteration, "seconds": result.seconds}))
    return result


def ratios_table(scenario: Scenario, ratios: list[np.ndarray]) -> str:
    """CSV text ``od,interval,path,ratio`` (one row per OD, interval and path)."""
    lines = ["od,interval,path,ratio"]
    for od, r in zip(scenario.ods, ratios, strict=True):
        for k in range(r.shape[0]):
            for p in range(r.shape[1]):
                lines.append(f"{od.id},{k},{p},{r[k, p]:.6f}")
    return "\n".join(lines) + "\n"


def convergence_table(history: tuple[Iteration, ...]) -> str:
    """CSV text ``iteration,gap,ttt,seconds``."""
    lines = ["iteration,gap,ttt,seconds"]
    lines += [f"{h.iteration},{h.gap:.8f},{h.ttt:.3f},{h.seconds:.4f}" for h in history]
    return "\n".join(lines) + "\n"
