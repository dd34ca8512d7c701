"""How well the CTM (no mismatch) predicts SUMO's TTT for the same path ratios.

For each network and each set of ratios — the CTM's own DUE and SO solutions (the ratios the
model-based policies would apply), everyone on the free-flow shortest path, and a good constant
split — the mean demand is loaded on the CTM and simulated in SUMO (seeds 0..S-1, mean demand,
the same vehicles). Prints one JSON object with both TTTs (veh·h) and the relative error
``ctm / sumo - 1`` per case. Target: within 10 %.

    python benchmarks/model_fidelity.py [--networks two-route corridor] [--seeds 3] [--dt 5]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from transrl_sumo.ctm import CTMConfig
from transrl_sumo.demand import realise_demand
from transrl_sumo.dta import CTMLoader, SolverConfig, solve
from transrl_sumo.dta.msa import free_flow_all_or_nothing
from transrl_sumo.policies import OpenLoopPolicy
from transrl_sumo.policies.rollout import run_episode
from transrl_sumo.scenario import resolve_scenario
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.sumo import EnvConfig, RoutingEnv

#: A good constant split per bundled network (from the networks' READMEs).
GOOD_SPLITS = {"two-route": [[0.85, 0.15]], "corridor": [[0.8, 0.2, 0.0], [0.5, 0.5, 0.0, 0.0]]}


def constant(scenario: Scenario, per_od: list[list[float]]) -> list[np.ndarray]:
    return [np.tile(np.asarray(r, dtype=float), (scenario.timing.intervals, 1)) for r in per_od]


def sumo_ttt(scenario: Scenario, ratios: list[np.ndarray], seeds: int) -> list[float]:
    """TTT (veh·s) in SUMO for mean demand with per-interval ratios, one value per seed."""
    policy = OpenLoopPolicy("ratios", scenario, ratios)
    env = RoutingEnv(scenario, EnvConfig(beta=0.0))
    try:
        return [run_episode(env, policy, seed, mean_demand=True).ttt for seed in range(seeds)]
    finally:
        env.close()


def fidelity(name: str, seeds: int, dt: float) -> list[dict]:
    scenario = resolve_scenario(name)
    loader = CTMLoader(scenario, CTMConfig(dt=dt))
    vehicles = realise_demand(scenario, 0.0, None).counts.astype(float)
    cases = {"shortest": free_flow_all_or_nothing(scenario),
             "good-split": constant(scenario, GOOD_SPLITS[scenario.name])}
    for method in ("due", "so"):
        cases[f"ctm-{method}"] = solve(loader, vehicles,
                                       SolverConfig(method=method, max_iterations=100)).ratios
    rows = []
    for case, ratios in cases.items():
        started = time.perf_counter()
        model = loader.load(vehicles, ratios).ttt
        truth = sumo_ttt(scenario, ratios, seeds)
        mean_truth = float(np.mean(truth))
        rows.append({"network": name, "ratios": case, "ctm_ttt_veh_h": round(model / 3600, 2),
                     "sumo_ttt_veh_h": round(mean_truth / 3600, 2),
                     "sumo_ttt_veh_h_per_seed": [round(t / 3600, 2) for t in truth],
                     "relative_error": round(model / mean_truth - 1, 4),
                     "seconds": round(time.perf_counter() - started, 1)})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--networks", nargs="+", default=["two-route", "corridor"])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--dt", type=float, default=5.0)
    args = parser.parse_args()
    rows = [row for name in args.networks for row in fidelity(name, args.seeds, args.dt)]
    print(json.dumps({"benchmark": "model_fidelity", "dt": args.dt, "results": rows}, indent=2))


if __name__ == "__main__":
    main()
