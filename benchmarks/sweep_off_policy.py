"""Sweep of the off-policy update ratio, tau and n-step length, on TRAINING seeds only.

Trains TransRL (the full ``transrl-sumo train`` pipeline: teacher, warm start, reward) for each
combination of ``updates_per_transition`` x ``tau`` x ``n_steps`` and scores it on

* ``train_ttt``: mean TTT of the last half of its training episodes (seeds ``seed`` ..), and
* ``val_ttt``: mean TTT of the final deterministic policy on the validation seeds
  ``--val-seed`` .. (default 500 ..: training-range seeds no run here trains on, disjoint from
  the evaluation seeds 1000 .. and the reward reference seeds).

Evaluation seeds are never used. One JSON line per run (veh·h), then a summary line.

    .venv/bin/python benchmarks/sweep_off_policy.py --network two-route --episodes 40 \
        --ratios 1 2 4 --taus 0.005 0.02 --n-steps 0 4 --out /tmp/sweep
"""

from __future__ import annotations

import argparse
import itertools
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from unittest import mock

import pandas as pd

from transrl_sumo.policies.rollout import run_episode
from transrl_sumo.rl import training
from transrl_sumo.rl.baselines import AlgorithmChoice, OffPolicyHyperparameters
from transrl_sumo.rl.learned import LearnedPolicy, policy_from_spec
from transrl_sumo.rl.training import TrainConfig, train
from transrl_sumo.rl.transrl.transrl import DEFAULT_ALPHA
from transrl_sumo.scenario.registry import resolve_scenario, scenario_directory
from transrl_sumo.sumo.env import EnvConfig, RoutingEnv


def run_one(network: str, config: TrainConfig, patch: Callable[[AlgorithmChoice], AlgorithmChoice],
            out: Path, val_seeds: list[int]) -> dict:
    """Train with the algorithm choice rewritten by ``patch`` (e.g. other hyperparameters),
    then validate the final deterministic policy on ``val_seeds``. veh·h; ``train_ttt`` is the
    last half of the training episodes, ``train_thirds`` the means of the three thirds."""
    original = training._choice

    def choice(cfg: TrainConfig) -> AlgorithmChoice:
        return patch(original(cfg))

    started = time.perf_counter()
    with mock.patch.object(training, "_choice", choice):
        episodes = train(network, config, out, resume=True)
    wall = time.perf_counter() - started
    scenario = resolve_scenario(scenario_directory(network))
    policy = LearnedPolicy(out / "model.zip", scenario)
    env = RoutingEnv(scenario, EnvConfig(beta=config.beta))
    try:
        val = [run_episode(env, policy, seed).ttt for seed in val_seeds]
    finally:
        env.close()
    ttt = episodes["ttt"].to_numpy() / 3600
    third = len(ttt) // 3
    return {"seed": config.seed,
            "train_ttt": float(ttt[len(ttt) // 2:].mean()),
            "train_thirds": [round(float(part.mean()), 2) for part in
                             (ttt[:third], ttt[third:2 * third], ttt[2 * third:])],
            "val_ttt": float(pd.Series(val).mean()) / 3600,
            "val_sd": float(pd.Series(val).std(ddof=1)) / 3600, "wall_s": round(wall, 1),
            "val_per_seed": [round(v / 3600, 3) for v in val]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--network", default="two-route")
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--beta", type=float, default=0.1)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--ratios", type=float, nargs="+", default=[1.0, 2.0, 4.0])
    parser.add_argument("--taus", type=float, nargs="+", default=[0.005, 0.02])
    parser.add_argument("--n-steps", type=int, nargs="+", default=[0],
                        help="0 = Monte-Carlo (the episode)")
    parser.add_argument("--alphas", type=float, nargs="+", default=[DEFAULT_ALPHA],
                        help="TransRL KL temperatures")
    parser.add_argument("--sigma", type=float, default=TrainConfig.sigma)
    parser.add_argument("--sigma-kind", choices=("variance", "sd"), default=TrainConfig.sigma_kind)
    parser.add_argument("--val-seed", type=int, default=500)
    parser.add_argument("--val-episodes", type=int, default=10)
    parser.add_argument("--out", type=Path, default=Path("/tmp/sweep_off_policy"))
    parser.add_argument("--references", action="store_true",
                        help="also pre-DSO, UE and the first run's initial model")
    args = parser.parse_args()
    val_seeds = list(range(args.val_seed, args.val_seed + args.val_episodes))
    assert max(val_seeds) < 1000, "validation seeds must stay below the evaluation seeds"
    rows = []
    for seed, alpha, ratio, tau, n in itertools.product(args.seeds, args.alphas, args.ratios,
                                                        args.taus, args.n_steps):
        hp = replace(OffPolicyHyperparameters(), updates_per_transition=ratio, tau=tau,
                     n_steps=n or None)
        config = TrainConfig(algo="transrl", episodes=args.episodes, beta=args.beta, seed=seed,
                             alpha=alpha, sigma=args.sigma, sigma_kind=args.sigma_kind,
                             ue_check=False)
        out = args.out / f"s{seed}-a{alpha:g}-r{ratio:g}-t{tau:g}-n{n}"
        labels = {"alpha": alpha, "ratio": ratio, "tau": tau, "n_steps": n or "MC"}
        row = labels | run_one(args.network, config,
                               lambda choice, hp=hp: replace(choice, off_policy=hp), out,
                               val_seeds)
        rows.append(row)
        print(json.dumps(row), flush=True)
    groups = pd.DataFrame(rows).groupby(["alpha", "ratio", "tau", "n_steps"])
    table = groups[["train_ttt", "val_ttt"]]
    print(json.dumps({"summary": table.mean().reset_index().to_dict("records")}))
    if args.references:
        first = args.out / f"s{args.seeds[0]}-a{args.alphas[0]:g}-r{args.ratios[0]:g}-" \
            f"t{args.taus[0]:g}-n{args.n_steps[0]}"
        print(json.dumps(references(args.network, args.beta, first, val_seeds)))


def references(network: str, beta: float, run: Path, val_seeds: list[int]) -> dict:
    """TTT per validation seed (veh·h) of pre-DSO, UE and the run's warm-started initial
    model (before any RL update; ``initial_model.zip`` if the run wrote one)."""
    scenario = resolve_scenario(scenario_directory(network))
    policies = {name: policy_from_spec(name, scenario) for name in ("pre-dso", "ue")}
    if (run / "initial_model.zip").is_file():
        initial = run / "initial"  # LearnedPolicy wants config.json beside model.zip
        initial.mkdir(exist_ok=True)
        shutil.copyfile(run / "config.json", initial / "config.json")
        shutil.copyfile(run / "initial_model.zip", initial / "model.zip")
        policies["initial_model"] = LearnedPolicy(initial / "model.zip", scenario)
    env = RoutingEnv(scenario, EnvConfig(beta=beta))
    try:
        return {name: [round(run_episode(env, policy, seed).ttt / 3600, 3)
                       for seed in val_seeds] for name, policy in policies.items()}
    finally:
        env.close()


if __name__ == "__main__":
    main()
