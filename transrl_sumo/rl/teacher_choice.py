"""Choosing the teacher's model policy by a check in SUMO (an option beyond the paper).

``TrainConfig.teacher_policy = "best-of:pre-dso,ue"`` names candidate model policies instead of
one. Before the imitation, every candidate is run exactly (its own ratios, no noise) for
``TeacherConfig.check_episodes`` SUMO episodes on the dedicated demand seeds
:data:`CHECK_SEED0` + i, all candidates on the same seeds and with the run's environment
(reward, incidents, simulation and guidance modes); the candidate with the lowest mean TTT
becomes the teacher (a tie goes to the one listed first). The check's episodes are SUMO
episodes of the run and are counted (``warm_start.sumo_episode_counts``).

Why: pre-DSO is only as good as the model it is solved on. On the corridor, with the CTM
mismatch draws 0 and 1, pre-DSO loses 111 and 49 veh·h to UE (no control) in SUMO, and a
narrow teacher keeps TransRL there (every training episode worse than UE). A deployment would
check the model's guidance against the true system before trusting it; with ``ue`` among the
candidates the teacher is never worse than no control on the check seeds.

A candidate's TTT on the check seeds depends on the scenario, the environment's demand
variation, incidents and SUMO options, the candidate and the assignment settings it uses (the
CTM mismatch only for pre-DSO and DSO) and the seed, not on the training seed: each is cached
per seed (``teacher_checks/`` in :mod:`transrl_sumo.cache`, by the per-seed cache of UE's
episodes, :func:`~transrl_sumo.policies.ue_reference.cached_ttt_per_seed`), so the runs of one
comparison that differ only in their training seed run the check once, and UE is run once for
all mismatch draws.

The check seeds lie between the imitation seeds (``teacher.IMITATION_SEED0`` + fewer than
1000) and the teacher rollouts' (``warm_start.TEACHER_ROLLOUT_SEED0``), disjoint from the
training (0, 1, ...), validation (below 1000) and evaluation (1000, ...) seeds.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from transrl_sumo.assignment import SOLVER_VERSION
from transrl_sumo.cache import cache_key
from transrl_sumo.policies import (
    SOLVED_POLICIES,
    AssignmentContext,
    RoutingPolicy,
    uses_physics_model,
    uses_so_solver,
)
from transrl_sumo.policies.rollout import run_episode
from transrl_sumo.policies.ue_reference import cached_ttt_per_seed
from transrl_sumo.scenario.fingerprint import scenario_fingerprint, truth_fingerprint
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.sumo.env import EnvConfig, RoutingEnv

#: Prefix of a teacher specification with candidates: ``best-of:P1,P2,...``.
BEST_OF = "best-of:"
#: Demand seed of the first check episode (then +1 per episode).
CHECK_SEED0 = 1_920_000_000
#: Most candidates of one check.
MAX_CANDIDATES = 8
#: Cache kind of finished checks.
TEACHER_CHECKS = "teacher_checks"


def teacher_candidates(spec: str) -> tuple[str, ...]:
    """The candidate model policies of a teacher specification: one for a plain policy."""
    if not spec.startswith(BEST_OF):
        return (spec,)
    return tuple(name.strip() for name in spec[len(BEST_OF):].split(","))


def candidates_problem(spec: str, policy_problem: Callable[[str], str | None]) -> str | None:
    """Why ``best-of:...`` is not a valid list of candidates (None if it is); each candidate
    must pass ``policy_problem``. ``constant:`` candidates cannot be listed (their own commas
    separate paths)."""
    names = teacher_candidates(spec)
    if len(names) < 2 or len(names) > MAX_CANDIDATES:
        return (f"{BEST_OF} needs 2 to {MAX_CANDIDATES} comma-separated policies, "
                f"got {spec!r}")
    if len(set(names)) != len(names):
        return f"{BEST_OF} lists a policy twice in {spec!r}"
    for name in names:
        if name.startswith("constant:"):
            return f"{BEST_OF} cannot list constant ratios (got {spec!r})"
        problem = policy_problem(name)
        if problem is not None:
            return f"{BEST_OF} candidate {name!r}: {problem}"
    return None


def check_seeds(episodes: int) -> list[int]:
    """Demand seeds of the check's episodes."""
    return [CHECK_SEED0 + i for i in range(episodes)]


@dataclass(frozen=True)
class TeacherCheck:
    """Outcome of the check: per candidate its TTT per check seed (veh·s) and the choice."""

    seeds: tuple[int, ...]
    ttt: Mapping[str, tuple[float, ...]]
    chosen: str

    @property
    def episodes(self) -> int:
        """SUMO episodes the check ran."""
        return len(self.seeds) * len(self.ttt)

    def mean_hours(self, name: str) -> float:
        """Mean TTT of candidate ``name`` over the check seeds, veh·h."""
        return float(np.mean(self.ttt[name]) / 3600.0)

    def as_dict(self) -> dict:
        """The report in ``teacher.json`` (TTT in veh·h)."""
        return {"seeds": [self.seeds[0], self.seeds[-1]], "chosen": self.chosen,
                "mean_ttt_hours": {name: self.mean_hours(name) for name in self.ttt},
                "ttt_hours": {name: [t / 3600.0 for t in values]
                              for name, values in self.ttt.items()}}


def check_teachers(env: RoutingEnv, policies: Mapping[str, RoutingPolicy], seeds: list[int],
                   keys: Mapping[str, str] | None = None) -> TeacherCheck:
    """Run every candidate exactly on ``seeds`` in ``env`` (with ``keys``, per candidate its
    :func:`candidate_cache_key`: a cached candidate is not run); choose the lowest mean TTT
    (ties: the first in ``policies``' order)."""
    if not seeds:
        raise ValueError("the teacher check needs at least one episode")
    ttt = {}
    for name, policy in policies.items():
        def run(missing: list[int], policy: RoutingPolicy = policy) -> dict[int, float]:
            return {seed: run_episode(env, policy, seed, seeds.index(seed)).ttt
                    for seed in missing}
        per_seed = (run(seeds) if keys is None
                    else cached_ttt_per_seed(keys[name], seeds, run, TEACHER_CHECKS))
        ttt[name] = tuple(per_seed[seed] for seed in seeds)
    chosen = min(ttt, key=lambda name: float(np.mean(ttt[name])))  # min keeps the first tie
    return TeacherCheck(tuple(seeds), ttt, chosen)


def candidate_context(name: str, context: AssignmentContext) -> dict[str, Any]:
    """The assignment settings candidate ``name`` depends on: all of ``context`` but the CTM
    mismatch and the SO solver, which only the policies solved on the mismatched CTM (pre-DSO,
    DSO) use."""
    settings = context.key_settings(uses_so_solver(name))
    mismatched = SOLVED_POLICIES[name][2] if name in SOLVED_POLICIES else name == "dso"
    if not mismatched:
        del settings["mismatch"], settings["mismatch_seed"]
    return settings


def candidate_cache_key(scenario: Scenario, env_config: EnvConfig, name: str,
                        context: AssignmentContext) -> str:
    """Cache key of one candidate's TTT per check seed (an entry of
    :func:`~transrl_sumo.policies.ue_reference.cached_ttt_per_seed`): everything they depend
    on (the reward does not)."""
    fingerprint = scenario_fingerprint if uses_physics_model(name) else truth_fingerprint
    payload = {"scenario": fingerprint(scenario), "beta": env_config.beta,
               "incidents": list(env_config.incidents), "sumo": asdict(env_config.sumo),
               "candidate": name, "context": candidate_context(name, context),
               "solver": SOLVER_VERSION}
    return cache_key(TEACHER_CHECKS, payload)
