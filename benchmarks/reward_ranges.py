"""Per-step ``arrivals`` rewards of fixed policies: do they lie in about [-10, 10]?

For each network, fixed policies (shortest, constant splits, pre-DSO, UE) run on a few seeds
with the run's stationary baseline Fbar (:func:`transrl_sumo.policies.reward_reference.
reward_reference`: UE on the dedicated reference seeds) and the scale N of
:func:`transrl_sumo.sumo.reward.reward_scale`. Printed as JSON, per network: N, the rule's
vehicle count V, and per policy the min / max per-step reward, the min / max of the last step
(which carries the clearance's terms), the mean undiscounted return and mean TTT (veh·h). Also
the largest |F_k - Fbar_k| summed into steps (veh), from which any other N can be judged, and
the min / max per-step reward under the rule N = V / intervals (``rule_min``, ``rule_max``;
the same as min / max when scenario.toml gives no ``scale``).

    .venv/bin/python benchmarks/reward_ranges.py --seeds 5 --beta 0.1
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from transrl_sumo.policies import make_policy
from transrl_sumo.policies.reward_reference import reward_reference
from transrl_sumo.scenario.registry import resolve_scenario
from transrl_sumo.sumo.env import RoutingEnv
from transrl_sumo.sumo.reward import mean_vehicles

POLICIES = {
    "two-route": ["shortest", "constant:1,0", "constant:0.85,0.15", "constant:0.5,0.5",
                  "constant:0,1", "pre-dso", "ue"],
    "corridor": ["shortest", "constant:1,0,0;1,0,0,0", "constant:0.6,0.2,0.2;0.4,0.2,0.2,0.2",
                 "constant:0,1,0;0,1,0,0", "constant:0.34,0.33,0.33;0.25,0.25,0.25,0.25",
                 "pre-dso", "ue"],
}


def run(env: RoutingEnv, policy, seed: int) -> tuple[list[float], dict]:
    observation, info = env.reset(seed=seed)
    policy.reset(env.scenario, info)
    rewards = []
    for interval in range(env.scenario.timing.intervals):
        action = env.action_map.to_action(policy.ratios(interval, observation))
        observation, reward, _, _, info = env.step(action)
        rewards.append(reward)
    return rewards, info


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--networks", nargs="+", default=list(POLICIES))
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--beta", type=float, default=0.1)
    args = parser.parse_args()
    out = {}
    for name in args.networks:
        scenario = resolve_scenario(name)
        reference = reward_reference(scenario, args.beta)
        rule = max(mean_vehicles(scenario) / scenario.timing.intervals, 1.0)
        env = RoutingEnv(scenario, reference.env_config(beta=args.beta))
        rows = {}
        for spec in POLICIES[name]:
            policy = make_policy(spec, scenario)
            steps, returns, ttt = [], [], []
            for seed in range(args.seeds):
                rewards, info = run(env, policy, seed)
                steps.append(rewards)
                returns.append(sum(rewards))
                ttt.append(info["ttt"] / 3600)
            steps = np.array(steps)
            ruled = steps * env.reward_scale / rule
            rows[spec] = {"min": float(steps.min()), "max": float(steps.max()),
                          "last_min": float(steps[:, -1].min()),
                          "last_max": float(steps[:, -1].max()),
                          "inner_absmax": float(np.abs(steps[:, :-1]).max()),
                          "max_abs_veh": float(np.abs(steps).max() * env.reward_scale),
                          "rule_min": float(ruled.min()), "rule_max": float(ruled.max()),
                          "mean_return": float(np.mean(returns)),
                          "mean_ttt_veh_h": float(np.mean(ttt))}
        env.close()
        out[name] = {"N": env.reward_scale, "N_rule": rule, "V": mean_vehicles(scenario),
                     "beta": args.beta, "seeds": args.seeds, "policies": rows}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
