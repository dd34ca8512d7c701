"""Sweep of PPO's learning rate and initial spread, on TRAINING seeds only.

Trains PPO (the full ``transrl-sumo train`` pipeline: the study's reward, gamma = 1, the
box-centred policy) for each ``learning_rate`` x ``log_std_init`` (the log SD of the pre-map
Gaussian z; 0 is SB3's default) and scores it as :mod:`sweep_off_policy` does: ``train_thirds``
(mean training TTT of the first, middle and last third of the episodes: does the curve fall?)
and ``val_ttt`` (the final deterministic policy on the validation seeds ``--val-seed`` ..,
training-range seeds disjoint from the evaluation seeds 1000 ..). One JSON line per run
(veh·h), then a summary line.

    .venv/bin/python benchmarks/sweep_ppo.py --episodes 60 --seeds 0 100 200 \\
        --learning-rates 3e-4 1e-3 --log-std-inits 0 -1 --val-episodes 20
"""

from __future__ import annotations

import argparse
import itertools
import json
from dataclasses import replace
from pathlib import Path

import pandas as pd
from sweep_off_policy import run_one

from transrl_sumo.rl.baselines import PPOHyperparameters
from transrl_sumo.rl.training import TrainConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--network", default="two-route")
    parser.add_argument("--episodes", type=int, default=60)
    parser.add_argument("--beta", type=float, default=0.1)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--learning-rates", type=float, nargs="+", default=[3e-4, 1e-3])
    parser.add_argument("--log-std-inits", type=float, nargs="+", default=[0.0, -1.0])
    parser.add_argument("--val-seed", type=int, default=500)
    parser.add_argument("--val-episodes", type=int, default=20)
    parser.add_argument("--out", type=Path, default=Path("/tmp/sweep_ppo"))
    args = parser.parse_args()
    val_seeds = list(range(args.val_seed, args.val_seed + args.val_episodes))
    assert max(val_seeds) < 1000, "validation seeds must stay below the evaluation seeds"
    rows = []
    for seed, rate, log_std in itertools.product(args.seeds, args.learning_rates,
                                                 args.log_std_inits):
        hp = replace(PPOHyperparameters(), learning_rate=rate, log_std_init=log_std)
        config = TrainConfig(algo="ppo", episodes=args.episodes, beta=args.beta, seed=seed,
                             ue_check=False)
        out = args.out / f"s{seed}-lr{rate:g}-ls{log_std:g}"
        row = {"learning_rate": rate, "log_std_init": log_std} | run_one(
            args.network, config, lambda choice, hp=hp: replace(choice, ppo=hp), out, val_seeds)
        rows.append(row)
        print(json.dumps(row), flush=True)
    table = pd.DataFrame(rows)
    table[["first", "middle", "last"]] = pd.DataFrame(table["train_thirds"].tolist())
    summary = table.groupby(["learning_rate", "log_std_init"])[
        ["first", "middle", "last", "val_ttt"]].mean()
    print(json.dumps({"summary": summary.reset_index().to_dict("records")}))


if __name__ == "__main__":
    main()
