"""Pilot for the evaluation count of ``reproduce --budget small``: the SD of paired differences.

Runs pre-DSO and the comparison policies on training-range demand seeds (never the evaluation
seeds 1000..), takes per seed d_s = TTT(policy) - TTT(pre-dso) in veh·h and reports its SD and
the number of evaluation episodes whose 95 % paired t-interval has a half-width of at most
``--target`` veh·h (:func:`transrl_sumo.evaluation.metrics.episodes_for_half_width`). Prints one
JSON object. The assignment settings are the small budget's (CTM 100, SUMO 20 MSA iterations).

    python benchmarks/evaluation_pilot.py [--network two-route] [--beta 0.1] [--seed 0]
        [--episodes 30] [--policies dso,dp,shortest,ue] [--mismatch-seeds 0]
        [--target 1.0] [--workers 2] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from transrl_sumo.evaluation.evaluate import EvaluationConfig, evaluate
from transrl_sumo.evaluation.metrics import (
    SECONDS_PER_HOUR,
    episodes_for_half_width,
    paired_differences,
)
from transrl_sumo.policies import AssignmentContext

#: the small budget's assignment settings and each network's CTM mismatch (transrl_sumo.reproduce)
CTM_ITERATIONS, SUMO_ITERATIONS = 100, 20
MISMATCH = {"two-route": None, "corridor": (0.10, 0.20)}


def pilot(network: str, beta: float, seed: int, episodes: int, policies: list[str],
          mismatch_seed: int, target: float, workers: int, out: Path) -> dict:
    context = AssignmentContext(mismatch=MISMATCH[network], mismatch_seed=mismatch_seed,
                                ctm_iterations=CTM_ITERATIONS, sumo_iterations=SUMO_ITERATIONS)
    config = EvaluationConfig(policies=("pre-dso", *policies), episodes=episodes, seed=seed,
                              beta=beta, workers=workers, context=context)
    started = time.perf_counter()
    rows = evaluate(network, config, out)
    seconds = time.perf_counter() - started
    result: dict = {"network": network, "beta": beta, "mismatch_seed": mismatch_seed,
                    "seeds": [seed, seed + episodes - 1], "target_half_width_veh_h": target,
                    "seconds": round(seconds, 1),
                    "wall_s_per_episode": round(float(rows["wall_seconds"].mean()), 3),
                    "mean_ttt_veh_h": {p: round(float(g["ttt"].mean()) / SECONDS_PER_HOUR, 2)
                                       for p, g in rows.groupby("policy", sort=False)},
                    "paired_vs_pre_dso": {}}
    for policy in policies:
        diffs = paired_differences(rows, policy, "pre-dso")
        result["paired_vs_pre_dso"][policy] = {
            "mean_veh_h": round(float(diffs.mean()), 3),
            "sd_veh_h": round(float(diffs.std(ddof=1)), 3),
            "episodes_for_target": episodes_for_half_width(diffs.to_numpy(), target)}
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--network", default="two-route", choices=tuple(MISMATCH))
    parser.add_argument("--beta", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0, help="first pilot seed (training range)")
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--policies", default="dso,dp,shortest,ue")
    parser.add_argument("--mismatch-seeds", default="0")
    parser.add_argument("--target", type=float, default=1.0, help="half-width, veh·h")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    if args.seed + args.episodes > EvaluationConfig.seed:
        parser.error(f"pilot seeds must stay below the evaluation seeds "
                     f"({EvaluationConfig.seed}..)")
    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for draw in (int(s) for s in args.mismatch_seeds.split(",")):
            out = (args.out or Path(tmp)) / f"pilot-{args.network}-{args.beta:g}-{draw}"
            out.mkdir(parents=True, exist_ok=True)
            results.append(pilot(args.network, args.beta, args.seed, args.episodes, policies,
                                 draw, args.target, args.workers, out))
    print(json.dumps(results if len(results) > 1 else results[0], indent=2))


if __name__ == "__main__":
    main()
