"""SO on the CTM by MSA (approximate marginal cost) and by projected gradient (exact marginal
cost), on a bundled network: CTM TTT, optimality measures and wall time of each, and
optionally pre-DSO's TTT in SUMO with each solution on common demand seeds.

Prints one JSON line per network: per solver the CTM TTT (veh·h), the relative gap (MSA: of
its approximate costs; gradient: of the exact ones) and the exact spread (s), iterations and
seconds; with ``--sumo-episodes N`` also the mean SUMO TTT (veh·h) of each open-loop solution
on seeds ``--seed``.. and the paired difference gradient - MSA with its standard error.

    .venv/bin/python benchmarks/so_solvers.py two-route corridor --iterations 300
    .venv/bin/python benchmarks/so_solvers.py two-route --sumo-episodes 20 --seed 980
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from transrl_sumo.ctm import CTMConfig
from transrl_sumo.ctm.gradient import ttt_gradient
from transrl_sumo.demand import realise_demand
from transrl_sumo.dta import CTMLoader, SolverConfig, solve
from transrl_sumo.dta.gradient_so import GradientConfig, cost_spread, marginal_costs, solve_gradient
from transrl_sumo.dta.msa import assigned_ods
from transrl_sumo.policies.assignment_policies import OpenLoopPolicy
from transrl_sumo.policies.rollout import run_episode
from transrl_sumo.scenario.registry import resolve_scenario
from transrl_sumo.sumo import EnvConfig, RoutingEnv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("networks", nargs="+")
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--mismatch", default=None, help="LOW:HIGH, as solve --mismatch")
    parser.add_argument("--mismatch-seed", type=int, default=0)
    parser.add_argument("--sumo-episodes", type=int, default=0)
    parser.add_argument("--seed", type=int, default=980, help="first demand seed in SUMO")
    parser.add_argument("--beta", type=float, default=0.1)
    args = parser.parse_args()
    mismatch = tuple(float(x) for x in args.mismatch.split(":")) if args.mismatch else None
    for name in args.networks:
        scenario = resolve_scenario(name)
        loader = CTMLoader(scenario, CTMConfig(mismatch=mismatch,
                                               mismatch_seed=args.mismatch_seed))
        vehicles = realise_demand(scenario, 0.0, None).counts.astype(float)
        assigned = assigned_ods(scenario)
        report: dict = {"network": name, "mismatch": args.mismatch,
                        "iterations": args.iterations}
        started = time.perf_counter()
        msa = solve(loader, vehicles, SolverConfig(method="so", max_iterations=args.iterations))
        msa_seconds = time.perf_counter() - started
        exact = ttt_gradient(loader.network, vehicles, msa.ratios)
        costs = marginal_costs(exact.ratios, vehicles)
        report["msa"] = {"ttt_h": msa.ttt / 3600, "gap_approximate": msa.gap,
                         "spread_exact_s": cost_spread(msa.ratios, costs, vehicles, assigned),
                         "best_iteration": msa.best_iteration, "seconds": round(msa_seconds, 2)}
        started = time.perf_counter()
        ratios, history, best, _ = solve_gradient(
            loader.network, vehicles, GradientConfig(max_iterations=args.iterations))
        report["gradient"] = {"ttt_h": history[best].ttt / 3600, "gap_exact": history[best].gap,
                              "spread_exact_s": history[best].spread, "best_iteration": best,
                              "seconds": round(time.perf_counter() - started, 2)}
        report["ctm_change_pct"] = 100 * (history[best].ttt / msa.ttt - 1)
        if args.sumo_episodes:
            report["sumo"] = _in_sumo(scenario, {"msa": msa.ratios, "gradient": ratios},
                                      args.seed, args.sumo_episodes, args.beta)
        print(json.dumps(report), flush=True)


def _in_sumo(scenario, solutions: dict[str, list[np.ndarray]], seed: int, episodes: int,
             beta: float) -> dict:
    """Mean SUMO TTT (veh·h) of each open-loop solution on seeds seed.., and the paired
    difference gradient - msa with its standard error."""
    env = RoutingEnv(scenario, EnvConfig(beta=beta))
    ttt = {}
    try:
        for label, ratios in solutions.items():
            policy = OpenLoopPolicy(f"pre-dso-{label}", scenario, ratios)
            ttt[label] = np.array([run_episode(env, policy, seed + i, i).ttt / 3600
                                   for i in range(episodes)])
    finally:
        env.close()
    diff = ttt["gradient"] - ttt["msa"]
    return {"seeds": [seed, seed + episodes - 1],
            **{f"{label}_h": float(v.mean()) for label, v in ttt.items()},
            "gradient_minus_msa_h": float(diff.mean()),
            "se_h": float(diff.std(ddof=1) / np.sqrt(episodes)) if episodes > 1 else None}


if __name__ == "__main__":
    main()
