"""Full episodes of the bundled ``anaheim`` scenario: wall time, TTT, arrivals, teleports.

For each SUMO mode, policy and incident (none, A, B) one episode (1 h of demand + up to 1 h of
clearance) is run through :class:`RoutingEnv` with seed S and demand coefficient of variation
beta. Micro runs the scenario with every OD's demand multiplied by ``--micro-scale`` (at the
scenario's own demand micro takes far longer than an episode should). Prints one JSON object
per line, one per episode:

    python benchmarks/anaheim_episode.py [--modes meso micro] [--policies shortest ue]
        [--incidents none A B] [--micro-scale 0.2] [--seed 0] [--beta 0.1]

``ue`` is the no-control baseline (a dynamic user equilibrium of the controlled ODs solved in
SUMO, cached: the first use runs its MSA iterations, each a full episode).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

from transrl_sumo.policies import AssignmentContext
from transrl_sumo.policies.rollout import run_episode
from transrl_sumo.rl.learned import policy_from_spec
from transrl_sumo.scenario import resolve_scenario
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.sumo import EnvConfig, RoutingEnv


def scaled(scenario: Scenario, factor: float) -> Scenario:
    """``scenario`` with every OD's mean demand (veh/h per interval) times ``factor``."""
    if factor == 1.0:
        return scenario
    ods = tuple(replace(od, demand=tuple(d * factor for d in od.demand)) for od in scenario.ods)
    return replace(scenario, ods=ods)


def episode(scenario: Scenario, policy_spec: str, incident: str, seed: int, beta: float) -> dict:
    incidents = () if incident == "none" else (incident,)
    policy = policy_from_spec(policy_spec, scenario, AssignmentContext())
    env = RoutingEnv(scenario, EnvConfig(beta=beta, incidents=incidents))
    try:
        started = time.perf_counter()
        result = run_episode(env, policy, seed)
        wall = time.perf_counter() - started
    finally:
        env.close()
    return {"mode": scenario.simulation.mode, "policy": policy_spec, "incident": incident,
            "seed": seed, "beta": beta, "wall_seconds": round(wall, 2),
            "ttt_veh_h": round(result.ttt / 3600, 1), "vehicles": result.vehicles,
            "arrived": result.arrived, "in_system_at_end": result.in_system_at_end,
            "pending_at_end": result.pending_at_end, "teleports": result.teleports,
            "end_time": result.end_time}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modes", nargs="+", default=["meso", "micro"],
                        choices=["meso", "micro"])
    parser.add_argument("--policies", nargs="+", default=["shortest", "ue"])
    parser.add_argument("--incidents", nargs="+", default=["none", "A", "B"])
    parser.add_argument("--micro-scale", type=float, default=0.2,
                        help="demand factor of the micro episodes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--beta", type=float, default=0.1)
    args = parser.parse_args()
    base = resolve_scenario("anaheim")
    for mode in args.modes:
        factor = args.micro_scale if mode == "micro" else 1.0
        scenario = scaled(base.with_mode(mode), factor)
        for policy in args.policies:
            for incident in args.incidents:
                row = episode(scenario, policy, incident, args.seed, args.beta)
                print(json.dumps({**row, "demand_factor": factor}), flush=True)


if __name__ == "__main__":
    main()
