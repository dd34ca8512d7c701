"""Command line: parse, call library functions, print. No logic lives here.

Errors caused by input (:class:`TransRLError`) print one line on stderr and exit with code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from transrl_sumo.errors import TransRLError


def _counter(total: int, label: str, unit: str):
    """(update(done), close()) of a tqdm bar on a terminal; no-ops otherwise."""
    bar = None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=total, desc=label, unit=unit, file=sys.stderr, leave=False)

    def update(done: int, **postfix: str) -> None:
        if bar is not None:
            bar.n = done
            if postfix:
                bar.set_postfix(**postfix, refresh=False)
            bar.refresh()

    def close() -> None:
        if bar is not None:
            bar.close()

    return update, close


def cmd_networks(args: argparse.Namespace) -> None:
    from transrl_sumo.scenario import bundled_networks

    for network in bundled_networks():
        print(f"{network.name:<12} {network.description}")


def _assignment_context(args: argparse.Namespace):
    from transrl_sumo.assignment import parse_mismatch
    from transrl_sumo.policies import AssignmentContext

    return AssignmentContext(mismatch=parse_mismatch(args.mismatch),
                             mismatch_seed=args.mismatch_seed)


def cmd_simulate(args: argparse.Namespace) -> None:
    from transrl_sumo.policies.rollout import run_episodes, summarise
    from transrl_sumo.rl.learned import policy_from_spec
    from transrl_sumo.scenario import resolve_scenario
    from transrl_sumo.sumo import EnvConfig, RoutingEnv, SumoOptions

    if args.episodes < 1:
        raise _usage("--episodes must be at least 1")
    scenario = resolve_scenario(args.network)
    policy = policy_from_spec(args.policy, scenario, _assignment_context(args))
    sumo = SumoOptions.from_string(args.sumo_args, gui=args.gui)
    env = RoutingEnv(scenario, EnvConfig(beta=args.beta, incidents=tuple(args.incident),
                                         sumo=sumo))
    update, close = _counter(args.episodes, f"simulate {scenario.name}", "ep")
    seeds = [args.seed + i for i in range(args.episodes)]
    results = []
    try:
        for result in run_episodes(env, policy, seeds):
            results.append(result)
            update(len(results))
            if args.json:
                print(json.dumps(result.as_dict()), flush=True)
            else:
                print(f"episode {result.episode:>3}  seed {result.seed:>6}  "
                      f"TTT {result.ttt / 3600:10.1f} veh·h  arrived {result.arrived}/"
                      f"{result.vehicles}  pending {result.pending_at_end}  "
                      f"teleports {result.teleports}  ({result.wall_seconds:.2f} s)", flush=True)
    finally:
        close()
        env.close()
    if not args.json:
        summary = summarise(results)
        print(f"{policy.name} on {scenario.name}, beta={args.beta:g}: mean TTT "
              f"{summary.mean_ttt / 3600:.1f} veh·h, SD {summary.sd_ttt / 3600:.1f} veh·h "
              f"over {summary.episodes} episode(s)")


def cmd_solve(args: argparse.Namespace) -> None:
    from pathlib import Path

    from transrl_sumo.assignment import (
        AssignmentSpec,
        convergence_table,
        parse_mismatch,
        ratios_table,
        solve_assignment,
    )
    from transrl_sumo.io import atomic_write_text
    from transrl_sumo.scenario import resolve_scenario

    scenario = resolve_scenario(args.network)
    demand_seed = _demand_seed(args.demand)
    spec = AssignmentSpec(method="due" if args.method == "ue" else "so", model=args.model,
                          mismatch=parse_mismatch(args.mismatch), mismatch_seed=args.seed,
                          demand_seed=demand_seed, beta=args.beta,
                          max_iterations=args.max_iter, dt=args.dt)
    update, close = _counter(args.max_iter, f"solve {args.method} on {args.model}", "it")

    def progress(record) -> None:
        update(record.iteration + 1, gap=f"{record.gap:.4f}", ttt_h=f"{record.ttt / 3600:.1f}")

    try:
        result = solve_assignment(scenario, spec, use_cache=not args.no_cache,
                                  on_iteration=progress)
    finally:
        close()
    out = Path(args.out)
    atomic_write_text(out / "ratios.csv", ratios_table(scenario, result.ratios))
    atomic_write_text(out / "convergence.csv", convergence_table(result.history))
    summary = {"network": scenario.name, "method": args.method, "model": args.model,
               "ttt_model": result.ttt, "gap": result.gap, "iterations": len(result.history),
               "best_iteration": result.best_iteration, "seconds": result.seconds,
               "from_cache": result.from_cache, "out": str(out)}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{args.method} on {args.model} ({scenario.name}): TTT {result.ttt / 3600:.2f} "
              f"veh·h, relative gap {result.gap:.4g}, {len(result.history)} iterations "
              f"(best {result.best_iteration}), {result.seconds:.1f} s"
              f"{' (cached)' if result.from_cache else ''}; wrote {out}/ratios.csv, "
              "convergence.csv")


def cmd_train(args: argparse.Namespace) -> None:
    from transrl_sumo.assignment import parse_mismatch
    from transrl_sumo.rl.training import TrainConfig, train

    alpha = args.alpha if args.alpha == "auto" else _float(args.alpha, "--alpha")
    config = TrainConfig(algo=args.algo, episodes=args.episodes, sigma=args.sigma, alpha=alpha,
                         beta=args.beta, seed=args.seed, n_envs=args.n_envs,
                         mismatch=parse_mismatch(args.mismatch),
                         checkpoint_episodes=args.checkpoint_every,
                         ue_check=not args.no_ue_check, sumo_iterations=args.ue_iterations)
    update, close = _counter(args.episodes, f"train {config.label}", "ep")
    try:
        episodes = train(args.network, config, args.out, resume=args.resume, progress=update)
    finally:
        close()
    summary = {"label": config.label, "episodes": len(episodes), "out": args.out,
               "mean_ttt_last_10": float(episodes["ttt"].tail(10).mean()),
               "mean_wall_seconds_per_episode": float(episodes["wall_seconds"].mean())}
    if "worse_than_ue" in episodes:
        summary["share_worse_than_ue"] = float(episodes["worse_than_ue"].mean())
    print(json.dumps(summary))


def cmd_evaluate(args: argparse.Namespace) -> None:
    from transrl_sumo.evaluation.evaluate import EvaluationConfig, evaluate

    policies = tuple(p.strip() for p in args.policies.split(",") if p.strip())
    if not policies:
        raise _usage("--policies needs at least one policy")
    if args.episodes < 1 or args.workers < 1:
        raise _usage("--episodes and --workers must be at least 1")
    config = EvaluationConfig(policies=policies, episodes=args.episodes, seed=args.seed,
                              beta=args.beta, incidents=tuple(args.incident),
                              workers=args.workers, context=_assignment_context(args))
    update, close = _counter(len(policies) * args.episodes, "evaluate", "ep")
    try:
        evaluate(args.network, config, args.out, progress=update)
    finally:
        close()
    from pathlib import Path

    print((Path(args.out) / "summary.md").read_text())


def cmd_reproduce(args: argparse.Namespace) -> None:
    from transrl_sumo.reproduce import reproduce

    report = reproduce(args.network, args.budget, args.out, workers=args.workers,
                       log=lambda message: print(message, file=sys.stderr, flush=True))
    print(report.read_text())


def _float(text: str, option: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise _usage(f"{option} must be a number or 'auto', got {text!r}") from None


def _demand_seed(text: str) -> int | None:
    if text == "mean":
        return None
    if text.startswith("episode:"):
        try:
            return int(text.removeprefix("episode:"))
        except ValueError:
            pass
    raise _usage(f"--demand must be 'mean' or 'episode:SEED', got {text!r}")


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
    _add_mismatch(simulate, "CTM mismatch for pre-dso and dso")
    simulate.set_defaults(func=cmd_simulate)

    solve = commands.add_parser("solve", help="solve DUE or SO on the CTM or in SUMO")
    solve.add_argument("network", help="bundled network name or scenario directory")
    solve.add_argument("--method", choices=["so", "ue"], required=True)
    solve.add_argument("--model", choices=["ctm", "sumo"], default="ctm")
    solve.add_argument("--mismatch", default=None, metavar="LOW:HIGH",
                       help="perturb CTM speeds and capacities by 1 +- U[LOW, HIGH]")
    solve.add_argument("--seed", type=int, default=0,
                       help="seed of the mismatch (CTM) or of SUMO (default 0)")
    solve.add_argument("--demand", default="mean", metavar="mean|episode:SEED",
                       help="mean demand, or the demand of episode SEED (with --beta)")
    solve.add_argument("--beta", type=float, default=0.1)
    solve.add_argument("--max-iter", type=int, default=100)
    solve.add_argument("--dt", type=float, default=5.0, help="CTM time step, s")
    solve.add_argument("--no-cache", action="store_true", help="do not reuse a cached solve")
    solve.add_argument("--out", required=True, help="directory for ratios.csv, convergence.csv")
    solve.add_argument("--json", action="store_true", help="print one JSON summary")
    solve.set_defaults(func=cmd_solve)

    train = commands.add_parser("train", help="train TransRL, SAC or PPO on a network")
    train.add_argument("network", help="bundled network name or scenario directory")
    train.add_argument("--algo", choices=["transrl", "sac", "ppo"], required=True)
    train.add_argument("--episodes", type=int, required=True)
    train.add_argument("--sigma", type=float, default=0.1,
                       help="TransRL unreliability parameter (teacher covariance diagonal)")
    train.add_argument("--alpha", default="0.1", help="TransRL KL temperature or 'auto'")
    train.add_argument("--beta", type=float, default=0.1)
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--n-envs", type=int, default=2, help="parallel SUMO workers")
    train.add_argument("--mismatch", default=None, metavar="LOW:HIGH",
                       help="CTM mismatch of the teacher's pre-DSO model")
    train.add_argument("--checkpoint-every", type=int, default=10, metavar="EPISODES")
    train.add_argument("--ue-iterations", type=int, default=30,
                       help="MSA iterations of the SUMO UE used for the reliability check")
    train.add_argument("--no-ue-check", action="store_true",
                       help="skip comparing training episodes with UE")
    train.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    train.add_argument("--out", required=True)
    train.set_defaults(func=cmd_train)

    evaluate = commands.add_parser("evaluate", help="compare policies on common random demand")
    evaluate.add_argument("network", help="bundled network name or scenario directory")
    evaluate.add_argument("--policies", required=True,
                          help="comma-separated, e.g. ue,pre-dso,dso,runs/transrl/model.zip")
    evaluate.add_argument("--episodes", type=int, default=100)
    evaluate.add_argument("--seed", type=int, default=1000, help="seed of the first episode")
    evaluate.add_argument("--beta", type=float, default=0.1)
    evaluate.add_argument("--incident", action="append", default=[], metavar="NAME")
    evaluate.add_argument("--workers", type=int, default=2)
    _add_mismatch(evaluate, "CTM mismatch for pre-dso and dso")
    evaluate.add_argument("--out", required=True)
    evaluate.set_defaults(func=cmd_evaluate)

    reproduce = commands.add_parser("reproduce", help="run the whole study for a network")
    reproduce.add_argument("network", choices=["two-route", "corridor"])
    reproduce.add_argument("--budget", choices=["smoke", "small", "paper"], default="small")
    reproduce.add_argument("--workers", type=int, default=2)
    reproduce.add_argument("--out", default=None, help="default: runs/reproduce-NETWORK-BUDGET")
    reproduce.set_defaults(func=cmd_reproduce)
    return parser


def _add_mismatch(parser: argparse.ArgumentParser, text: str) -> None:
    parser.add_argument("--mismatch", default=None, metavar="LOW:HIGH", help=text)
    parser.add_argument("--mismatch-seed", type=int, default=0)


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
