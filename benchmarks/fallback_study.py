"""The safety fallback during training: share of overridden steps and training episodes worse
than UE, with and without it (TransRL, training seeds only).

Trains one TransRL run per ``--distances`` entry (``off`` = no fallback) through
``transrl-sumo train``'s pipeline with the UE comparison on, and prints one JSON line per run:
the share of overridden steps, the share of training episodes worse than UE on the same seed,
and the mean training TTT (veh·h).

    .venv/bin/python benchmarks/fallback_study.py --network two-route --episodes 60 \
        --distances off 0.2 0.1 --out /tmp/fallback_study
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from transrl_sumo.rl.training import TrainConfig, train
from transrl_sumo.scenario.registry import resolve_scenario, scenario_directory


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--network", default="two-route")
    parser.add_argument("--episodes", type=int, default=60)
    parser.add_argument("--beta", type=float, default=0.1)
    parser.add_argument("--sigma", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--distances", nargs="+", default=["off", "0.2", "0.1"])
    parser.add_argument("--out", type=Path, default=Path("/tmp/fallback_study"))
    args = parser.parse_args()
    steps = resolve_scenario(scenario_directory(args.network)).timing.intervals
    for text in args.distances:
        distance = None if text == "off" else float(text)
        config = TrainConfig(algo="transrl", episodes=args.episodes, beta=args.beta,
                             sigma=args.sigma, seed=args.seed, fallback_distance=distance)
        episodes = train(args.network, config, args.out / f"fallback-{text}", resume=True)
        print(json.dumps({
            "run": config.label, "episodes": len(episodes),
            "overridden_share": float(episodes["overridden_steps"].sum())
            / (len(episodes) * steps),
            "worse_than_ue_share": float(episodes["worse_than_ue"].mean()),
            "train_ttt": float(episodes["ttt"].mean()) / 3600,
            "ue_ttt": float(episodes["ue_ttt"].mean()) / 3600}), flush=True)


if __name__ == "__main__":
    main()
