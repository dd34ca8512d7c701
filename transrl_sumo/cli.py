"""Command line: parse, call library functions, print. No logic lives here.

Errors caused by input (:class:`TransRLError`) print one line on stderr and exit with code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from transrl_sumo.errors import TransRLError


def _progress(total: int, label: str):
    """A tqdm bar on stderr when it is a terminal, else None."""
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=label, unit="ep", file=sys.stderr, leave=False)


def cmd_networks(args: argparse.Namespace) -> None:
    from transrl_sumo.scenario import bundled_networks

    for network in bundled_networks():
        print(f"{network.name:<12} {network.description}")


def cmd_simulate(args: argparse.Namespace) -> None:
    from transrl_sumo.evaluation.runner import run_episodes, summarise
    from transrl_sumo.policies import make_policy
    from transrl_sumo.scenario import resolve_scenario
    from transrl_sumo.sumo import EnvConfig, RoutingEnv, SumoOptions

    if args.episodes < 1:
        raise _usage("--episodes must be at least 1")
    scenario = resolve_scenario(args.network)
    policy = make_policy(args.policy, scenario)
    sumo = SumoOptions.from_string(args.sumo_args, gui=args.gui)
    env = RoutingEnv(scenario, EnvConfig(beta=args.beta, incidents=tuple(args.incident),
                                         sumo=sumo))
    bar = _progress(args.episodes, f"simulate {scenario.name}")
    seeds = [args.seed + i for i in range(args.episodes)]
    results = []
    try:
        for result in run_episodes(env, policy, seeds):
            results.append(result)
            if bar is not None:
                bar.update(1)
            if args.json:
                print(json.dumps(result.as_dict()), flush=True)
            else:
                print(f"episode {result.episode:>3}  seed {result.seed:>6}  "
                      f"TTT {result.ttt / 3600:10.1f} veh·h  arrived {result.arrived}/"
                      f"{result.vehicles}  pending {result.pending_at_end}  "
                      f"teleports {result.teleports}  ({result.wall_seconds:.2f} s)", flush=True)
    finally:
        if bar is not None:
            bar.close()
        env.close()
    if not args.json:
        summary = summarise(results)
        print(f"{policy.name} on {scenario.name}, beta={args.beta:g}: mean TTT "
              f"{summary.mean_ttt / 3600:.1f} veh·h, SD {summary.sd_ttt / 3600:.1f} veh·h "
              f"over {summary.episodes} episode(s)")


def _usage(message: str) -> TransRLError:
    from transrl_sumo.errors import UsageError

    return UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="transrl-sumo",
        description="Real-time system-optimal routing under uncertainty on SUMO.")
    commands = parser.add_subparsers(dest="command", required=True)

    networks = commands.add_parser("networks", help="list bundled networks")
    networks.set_defaults(func=cmd_networks)

    simulate = commands.add_parser("simulate", help="run a policy in SUMO for some episodes")
    simulate.add_argument("network", help="bundled network name or scenario directory")
    simulate.add_argument("--policy", default="shortest",
                          help="shortest | constant:R1,R2,... (default: shortest)")
    simulate.add_argument("--episodes", type=int, default=1)
    simulate.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    simulate.add_argument("--beta", type=float, default=0.1,
                          help="demand coefficient of variation (default 0.1)")
    simulate.add_argument("--incident", action="append", default=[], metavar="NAME",
                          help="apply the scenario's incident NAME (repeatable)")
    simulate.add_argument("--json", action="store_true", help="one JSON object per episode")
    simulate.add_argument("--gui", action="store_true", help="run sumo-gui (needs a display)")
    simulate.add_argument("--sumo-args", default="", metavar="ARGS",
                          help='extra SUMO options, e.g. "--statistic-output s.xml"')
    simulate.set_defaults(func=cmd_simulate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except TransRLError as exc:
        print(f"transrl-sumo: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("transrl-sumo: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
