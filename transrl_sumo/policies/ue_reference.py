"""UE (no control) TTT per episode seed: the reference a training episode is compared with.

UE's TTT for a seed does not depend on any learner, and runs with the same seed see the same
training seeds, so results are kept in the ``ue_episodes`` kind of :mod:`transrl_sumo.cache`,
shared by all runs and processes (keyed by scenario content and simulated mode, beta, the
incidents applied in SUMO if any, the UE solve and the solver version), and each seed is
simulated once. Parallel runs merge their seeds into one entry under
its lock; a damaged entry is recomputed (one warning line).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any

from transrl_sumo.assignment import SOLVER_VERSION
from transrl_sumo.cache import cache_key, read_json, update_json
from transrl_sumo.policies import AssignmentContext, make_policy
from transrl_sumo.policies.rollout import run_episode
from transrl_sumo.scenario.fingerprint import truth_fingerprint
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.sumo.env import EnvConfig, RoutingEnv

#: Cache kind of UE TTT per seed.
UE_EPISODES = "ue_episodes"


def ue_ttt_per_seed(scenario: Scenario, seeds: Iterable[int], beta: float,
                    sumo_iterations: int, incidents: tuple[str, ...] = ()) -> dict[int, float]:
    """TTT (veh·s) of the SUMO-UE policy on each episode seed (simulating only unknown seeds),
    with ``incidents`` applied in SUMO (the UE ratios are solved without them)."""
    return cached_ttt_per_seed(
        ue_cache_key(scenario, beta, sumo_iterations, incidents), seeds,
        lambda missing: _simulate_ue(scenario, missing, beta, sumo_iterations, incidents))


def ue_cache_key(scenario: Scenario, beta: float, sumo_iterations: int,
                 incidents: tuple[str, ...] = ()) -> str:
    """Cache key of the UE TTT entry of a scenario (what SUMO simulates: UE uses no CTM, so a
    re-calibration keeps it), demand variation, UE solve and incidents (none adds nothing: the
    keys without incidents stay what they were)."""
    content = {"scenario": truth_fingerprint(scenario), "beta": beta,
               "sumo_iterations": sumo_iterations, "solver": SOLVER_VERSION}
    if incidents:
        content["incidents"] = list(incidents)
    return cache_key(UE_EPISODES, content)


def cached_ttt_per_seed(key: str, seeds: Iterable[int],
                        simulate: Callable[[list[int]], dict[int, float]],
                        kind: str = UE_EPISODES) -> dict[int, float]:
    """TTT (veh·s) per seed from the entry ``key`` of ``kind`` (UE's by default; the
    teacher's check keeps its candidates' the same way); ``simulate`` the rest.

    ``simulate(missing)`` returns the TTT of each missing seed; it runs outside the entry's
    lock, and its results are merged into the entry under the lock (keeping seeds that other
    processes added meanwhile).
    """
    seeds = [int(s) for s in seeds]
    known = read_json(kind, key, _decode) or {}
    missing = [s for s in dict.fromkeys(seeds) if s not in known]
    if missing:
        fresh = simulate(missing)
        known = update_json(kind, key,
                            lambda current: _encode({**(current or {}), **fresh}), _decode)
    return {s: known[s] for s in seeds}


def _simulate_ue(scenario: Scenario, seeds: list[int], beta: float, sumo_iterations: int,
                 incidents: tuple[str, ...] = ()) -> dict[int, float]:
    ue = make_policy("ue", scenario, AssignmentContext(sumo_iterations=sumo_iterations))
    env = RoutingEnv(scenario, EnvConfig(beta=beta, incidents=incidents))
    try:
        return {seed: run_episode(env, ue, seed).ttt for seed in seeds}
    finally:
        env.close()


def _encode(ttt: dict[int, float]) -> dict[str, float]:
    return {str(seed): float(value) for seed, value in sorted(ttt.items())}


def _decode(data: Any) -> dict[int, float]:
    """``{"seed": ttt}`` -> ``{seed: ttt}``; ValueError unless every TTT is a finite number >= 0."""
    if not isinstance(data, dict):
        raise ValueError("expected an object of seed -> TTT")
    decoded = {}
    for seed, value in data.items():
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value) or value < 0:
            raise ValueError(f"seed {seed}: TTT {value!r} is not a finite number >= 0")
        decoded[int(seed)] = float(value)
    return decoded
