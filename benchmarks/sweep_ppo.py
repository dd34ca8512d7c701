"""Sweep of PPO's hyperparameters, on TRAINING seeds only.

Trains PPO (the full ``transrl-sumo train`` pipeline: the study's reward, gamma = 1, the
box-centred policy) for each combination of ``learning_rate`` x ``log_std_init`` (the log SD
of the pre-map Gaussian z; 0 is SB3's default) x ``n_epochs`` x ``episodes_per_update`` (per
worker) x ``batch_size`` x ``ent_coef`` (every list but the first two defaults to the
:class:`PPOHyperparameters` value) and scores it as :mod:`sweep_off_policy` does:
``train_thirds`` (mean training TTT of the first, middle and last third of the episodes: does
the curve fall?) and ``val_ttt`` (the final deterministic policy on the validation seeds
``--val-seed`` .., training-range seeds disjoint from the evaluation seeds 1000 ..). One JSON
line per run (veh·h, with the swept values), then a summary line (means over the seeds).
A finished run directory under ``--out`` is reused (``train`` resumes it).

    .venv/bin/python benchmarks/sweep_ppo.py --episodes 60 --seeds 0 100 200 \\
        --learning-rates 3e-4 1e-3 --log-std-inits 0 -1 --n-epochs 10 30 --val-episodes 20
"""

from __future__ import annotations

import argparse
import itertools
import json
from dataclasses import replace
from pathlib import Path

import pandas as pd
from sweep_off_policy import run_one

from transrl_sumo.rl.baselines import PPO_DEFAULTS, PPOHyperparameters
from transrl_sumo.rl.training import TrainConfig

#: The swept PPOHyperparameters fields: (command-line option, value type, default list,
#: short label in the run directory's name).
AXES = {
    "learning_rate": ("--learning-rates", float, [3e-4, 1e-3], "lr"),
    "log_std_init": ("--log-std-inits", float, [0.0, -1.0], "ls"),
    "n_epochs": ("--n-epochs", int, [PPO_DEFAULTS.n_epochs], "ne"),
    "episodes_per_update": ("--episodes-per-update", int, [PPO_DEFAULTS.episodes_per_update],
                            "epu"),
    "batch_size": ("--batch-sizes", int, [PPO_DEFAULTS.batch_size], "bs"),
    "ent_coef": ("--ent-coefs", float, [PPO_DEFAULTS.ent_coef], "ent"),
}


def run_name(seed: int, values: dict[str, float]) -> str:
    """Run directory name, e.g. ``s0-lr0.001-ls0-ne10-epu2-bs24-ent0``."""
    return "-".join([f"s{seed}"] + [f"{AXES[key][3]}{value:g}" for key, value in values.items()])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--network", default="two-route")
    parser.add_argument("--episodes", type=int, default=60)
    parser.add_argument("--beta", type=float, default=0.1)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    for key, (option, kind, default, _) in AXES.items():
        parser.add_argument(option, dest=key, type=kind, nargs="+", default=default)
    parser.add_argument("--val-seed", type=int, default=500)
    parser.add_argument("--val-episodes", type=int, default=20)
    parser.add_argument("--out", type=Path, default=Path("/tmp/sweep_ppo"))
    args = parser.parse_args()
    val_seeds = list(range(args.val_seed, args.val_seed + args.val_episodes))
    assert max(val_seeds) < 1000, "validation seeds must stay below the evaluation seeds"
    grid = [dict(zip(AXES, combination, strict=True))
            for combination in itertools.product(*(getattr(args, key) for key in AXES))]
    rows = []
    for seed, values in itertools.product(args.seeds, grid):
        hp = replace(PPOHyperparameters(), **values)
        config = TrainConfig(algo="ppo", episodes=args.episodes, beta=args.beta, seed=seed,
                             ue_check=False)
        row = values | run_one(args.network, config, lambda choice, hp=hp: replace(choice, ppo=hp),
                               args.out / run_name(seed, values), val_seeds)
        rows.append(row)
        print(json.dumps(row), flush=True)
    table = pd.DataFrame(rows)
    table[["first", "middle", "last"]] = pd.DataFrame(table["train_thirds"].tolist())
    summary = table.groupby(list(AXES))[["first", "middle", "last", "val_ttt"]].mean()
    print(json.dumps({"summary": summary.reset_index().to_dict("records")}))


if __name__ == "__main__":
    main()
