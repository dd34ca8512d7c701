"""UE (no control) TTT per episode seed: the reference a training episode is compared with.

UE's TTT for a seed does not depend on any learner, and runs with the same seed see the same
training seeds, so results are kept in a cache shared by all runs (keyed by scenario content,
beta and the UE solve) and each seed is simulated once.
"""

from __future__ import annotations

import json
from collections.abc import Iterable

from transrl_sumo.io import atomic_write_text
from transrl_sumo.policies import AssignmentContext, make_policy
from transrl_sumo.policies.rollout import run_episode
from transrl_sumo.scenario.build import cache_root
from transrl_sumo.scenario.fingerprint import scenario_fingerprint
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.sumo.env import EnvConfig, RoutingEnv


def ue_ttt_per_seed(scenario: Scenario, seeds: Iterable[int], beta: float,
                    sumo_iterations: int) -> dict[int, float]:
    """TTT (veh·s) of the SUMO-UE policy on each episode seed (simulating only unknown seeds)."""
    key = f"{scenario_fingerprint(scenario)}-beta{beta:g}-ue{sumo_iterations}"
    cache_file = cache_root() / "ue_episodes" / f"{key}.json"
    known = json.loads(cache_file.read_text()) if cache_file.exists() else {}
    seeds = [int(s) for s in seeds]
    missing = [s for s in dict.fromkeys(seeds) if str(s) not in known]
    if missing:
        ue = make_policy("ue", scenario, AssignmentContext(sumo_iterations=sumo_iterations))
        env = RoutingEnv(scenario, EnvConfig(beta=beta))
        try:
            for seed in missing:
                known[str(seed)] = run_episode(env, ue, seed).ttt
        finally:
            env.close()
        atomic_write_text(cache_file, json.dumps(known))
    return {s: float(known[str(s)]) for s in seeds}
