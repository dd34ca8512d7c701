"""Policies built from dynamic traffic assignment solutions.

* ``pre-dso``: system optimum on the (possibly mismatched) CTM with the historical mean demand;
  open-loop ratios per interval, solved once and cached. Also TransRL's teacher.
* ``dso``: system optimum on the same CTM with the *realised* demand of the episode being run
  (solved at every reset): it knows the future, an upper reference, not deployable.
* ``ue``: dynamic user equilibrium in SUMO itself with mean demand, cached: what drivers settle
  into without guidance, the no-control baseline.
* ``ue-ctm``: the same equilibrium on the CTM.
* ``so-sumo``: system optimum in SUMO with mean demand: pre-DSO with a perfect model.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from transrl_sumo.assignment import (
    AssignmentSpec,
    ctm_iterations_setting,
    dt_setting,
    mismatch_seed_setting,
    mismatch_setting,
    so_solver_key,
    so_solver_setting,
    solve_assignment,
    solve_on_loader,
    sumo_iterations_setting,
)
from transrl_sumo.ctm import CTMConfig
from transrl_sumo.dta import CTMLoader
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.settings import setting, validate


@dataclass(frozen=True)
class AssignmentContext:
    """Settings shared by the assignment-based policies.

    Attributes:
        mismatch: CTM perturbation range for pre-DSO and DSO (None: calibrated model).
        mismatch_seed: seed of the perturbation.
        ctm_iterations: MSA iterations on the CTM.
        sumo_iterations: MSA iterations on SUMO (each one is a full SUMO episode).
        dt: CTM time step, s.
        use_cache: reuse solved assignments from the cache.
        so_solver: the SO solver of ``pre-dso`` and ``dso`` (:data:`SO_SOLVERS`).
    """

    mismatch: tuple[float, float] | None = mismatch_setting(
        "CTM mismatch for pre-dso and dso: speeds and capacities scaled by 1 +- U[LOW, HIGH]")
    mismatch_seed: int = mismatch_seed_setting()
    ctm_iterations: int = ctm_iterations_setting()
    sumo_iterations: int = sumo_iterations_setting()
    dt: float = dt_setting()
    use_cache: bool = setting(True, help="reuse solved assignments from the cache")
    so_solver: str = so_solver_setting(
        "SO solver of pre-dso and dso on the CTM: msa, gradient (exact marginal cost) or best")

    def __post_init__(self) -> None:
        validate(self)

    def key_settings(self, uses_so_solver: bool = True) -> dict[str, Any]:
        """The settings as a dict for cache keys: ``so_solver`` only when the keyed thing
        uses it (:func:`uses_so_solver`) and it is not ``msa`` (so keys made before the option
        existed stay valid)."""
        settings = asdict(self)
        if not uses_so_solver:
            del settings["so_solver"]
        return so_solver_key(settings, "so_solver")


def uses_physics_model(spec: str) -> bool:
    """Whether policy ``spec`` is computed on the CTM (pre-DSO, DSO, the CTM's UE), so that
    its results depend on the model's calibration; the others (UE and SO in SUMO, fixed
    splits, DP, trained models: their model file stands for their training) do not."""
    return spec == "dso" or (spec in SOLVED_POLICIES and SOLVED_POLICIES[spec][1] == "ctm")


def uses_so_solver(spec: str) -> bool:
    """Whether policy ``spec`` depends on :attr:`AssignmentContext.so_solver` (the policies
    solved by SO on the CTM: pre-DSO and DSO)."""
    return spec in ("pre-dso", "dso")


class OpenLoopPolicy:
    """Path ratios fixed per interval in advance (controlled ODs only)."""

    def __init__(self, name: str, scenario: Scenario, ratios: list[np.ndarray]) -> None:
        self.name = name
        self._controlled = [r for od, r in zip(scenario.ods, ratios, strict=True)
                            if od.controlled]

    def reset(self, scenario: Scenario, info: dict[str, Any]) -> None:
        pass

    def ratios(self, interval: int, observation: np.ndarray) -> list[np.ndarray]:
        return [r[interval] for r in self._controlled]


class DSOPolicy:
    """System optimum on the CTM for the realised demand of each episode (an oracle)."""

    name = "dso"

    def __init__(self, scenario: Scenario, context: AssignmentContext) -> None:
        self._loader = CTMLoader(scenario, CTMConfig(dt=context.dt, mismatch=context.mismatch,
                                                     mismatch_seed=context.mismatch_seed))
        self._iterations = context.ctm_iterations
        self._solver = context.so_solver
        self._open_loop: OpenLoopPolicy | None = None

    def reset(self, scenario: Scenario, info: dict[str, Any]) -> None:
        solution = solve_on_loader(self._loader, np.asarray(info["demand_counts"], dtype=float),
                                   "so", self._solver, self._iterations)
        self._open_loop = OpenLoopPolicy(self.name, scenario, solution.ratios)

    def ratios(self, interval: int, observation: np.ndarray) -> list[np.ndarray]:
        if self._open_loop is None:
            raise RuntimeError("DSOPolicy.reset must be called with the episode's info first")
        return self._open_loop.ratios(interval, observation)


#: policy name -> (method, model, uses the CTM mismatch)
SOLVED_POLICIES = {
    "pre-dso": ("so", "ctm", True),
    "ue": ("due", "sumo", False),
    "ue-ctm": ("due", "ctm", False),
    "so-sumo": ("so", "sumo", False),
}


def solved_policy(name: str, scenario: Scenario, context: AssignmentContext) -> OpenLoopPolicy:
    """One of :data:`SOLVED_POLICIES`, solved with mean demand (cached)."""
    method, model, mismatched = SOLVED_POLICIES[name]
    spec = AssignmentSpec(
        method=method, model=model, mismatch=context.mismatch if mismatched else None,
        mismatch_seed=context.mismatch_seed if mismatched else 0, demand_seed=None,
        max_iterations=context.ctm_iterations if model == "ctm" else context.sumo_iterations,
        dt=context.dt, solver=context.so_solver if (method, model) == ("so", "ctm") else None)
    result = solve_assignment(scenario, spec, use_cache=context.use_cache)
    return OpenLoopPolicy(name, scenario, result.ratios)
