"""The teacher's check (``--teacher-policy best-of:...``) on a study's comparisons, alone.

Runs :func:`transrl_sumo.rl.warm_start.choose_teacher_policy` as a training run of the study
would (the study's CTM mismatch and SUMO UE iterations, the run's reward does not matter) for
each mismatch draw, and prints one JSON line per draw: the candidates' mean TTT on the check
seeds (veh·h), the choice, the wall time. The check is cached like the runs' (a repeated call
costs nothing); ``--no-cache`` points the cache at a fresh temporary directory.

    .venv/bin/python benchmarks/teacher_check.py corridor --draws 0 1 2
    .venv/bin/python benchmarks/teacher_check.py two-route --beta 0.2
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from dataclasses import replace

from transrl_sumo.reproduce import BUDGETS, CHECKED_TEACHER, MISMATCH
from transrl_sumo.rl.training import TrainConfig
from transrl_sumo.rl.warm_start import choose_teacher_policy
from transrl_sumo.scenario.registry import resolve_scenario
from transrl_sumo.sumo import EnvConfig, RoutingEnv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("network", choices=sorted(MISMATCH))
    parser.add_argument("--beta", type=float, default=0.1)
    parser.add_argument("--draws", type=int, nargs="+", default=[0])
    parser.add_argument("--teacher-policy", default=CHECKED_TEACHER)
    parser.add_argument("--episodes", type=int, default=None,
                        help="check episodes per candidate (default: TeacherConfig's)")
    parser.add_argument("--budget", default="small", choices=sorted(BUDGETS),
                        help="the study budget whose SUMO UE iterations the UE candidate uses")
    parser.add_argument("--no-cache", action="store_true")
    args = parser.parse_args()
    if args.no_cache:
        os.environ["TRANSRL_SUMO_CACHE"] = tempfile.mkdtemp(prefix="teacher-check-")
    scenario = resolve_scenario(args.network)
    budget = BUDGETS[args.budget]
    for draw in args.draws:
        config = TrainConfig(teacher_policy=args.teacher_policy, beta=args.beta,
                             mismatch=MISMATCH[args.network], mismatch_seed=draw,
                             sumo_iterations=budget.sumo_iterations)
        if args.episodes is not None:
            config = replace(config, teacher=replace(config.teacher,
                                                     check_episodes=args.episodes))
        env_config = EnvConfig(beta=args.beta)
        env = RoutingEnv(scenario, env_config)
        started = time.perf_counter()
        try:
            chosen, _, check = choose_teacher_policy(env, scenario, config, env_config)
        finally:
            env.close()
        report = check.as_dict() if check is not None else {"chosen": chosen}
        print(json.dumps({"network": args.network, "beta": args.beta, "draw": draw,
                          "mismatch": MISMATCH[args.network], **report,
                          "wall_seconds": round(time.perf_counter() - started, 1)}),
              flush=True)


if __name__ == "__main__":
    main()
