"""Command line: parse, call library functions, print. No logic lives here.

Options are built from the configuration dataclasses (:mod:`transrl_sumo.settings`): the flag
from the field's name (or the command's table below), help, bounds and text parser from the
field. argparse gets no default: an option not given is not passed, so the dataclass default
applies, and a default lives only in its dataclass. Every option is validated (by the
dataclasses) and the output directory checked before any simulation or training starts.

Errors caused by input (:class:`TransRLError`, argparse's own) print ONE line on stderr,
``transrl-sumo: error: ...``, and exit with code 2; an error on a field the command exposes
names the flag (``--sigma must be ...``). ``--verbose`` adds the traceback and any detail.
Warnings the library logs (``logging.getLogger(__name__).warning``) print as one line each,
``transrl-sumo: warning: ...``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys
import traceback
from collections.abc import Callable, Iterable, Iterator, Sequence

from transrl_sumo.cli_options import (
    ArgumentParser,
    CommandLineError,
    Option,
    add_settings,
    config,
    given,
)
from transrl_sumo.errors import TransRLError
from transrl_sumo.settings import SettingError

PROG = "transrl-sumo"
NETWORK_HELP = "bundled network name or scenario directory"


# -- commands -----------------------------------------------------------------------------------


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


def _sweep_counter(label: str, unit: str):
    """(update(done, total), close()): a :func:`_counter` made when the total is first known."""
    bar: list = []

    def update(done: int, total: int) -> None:
        if bar and bar[0][2] != total:  # a new study (anaheim: one per incident)
            bar.pop()[1]()
        if not bar:
            bar.append((*_counter(total, label, unit), total))
        bar[0][0](done)

    def close() -> None:
        if bar:
            bar[0][1]()

    return update, close


def _backend_options(parser: argparse.ArgumentParser) -> list[Option]:
    from transrl_sumo.backends.config import Backend

    return add_settings(parser, Backend, ["kind", "address"],
                        flags={"kind": "--backend", "address": "--ray-address"})


def _backend(args: argparse.Namespace):
    from transrl_sumo.backends.config import Backend

    return config(args, Backend)


def options_networks(parser: argparse.ArgumentParser) -> list[Option]:
    return []


def cmd_networks(args: argparse.Namespace) -> None:
    from transrl_sumo.scenario import bundled_networks

    for network in bundled_networks():
        print(f"{network.name:<12} {network.description}")


def options_simulate(parser: argparse.ArgumentParser) -> list[Option]:
    from transrl_sumo.policies import AssignmentContext
    from transrl_sumo.policies.rollout import SimulateConfig
    from transrl_sumo.sumo.env import EnvConfig

    parser.add_argument("network", help=NETWORK_HELP)
    options = add_settings(parser, SimulateConfig,
                           ["policy", "episodes", "seed", "sumo_mode", "guidance"])
    options += add_settings(parser, EnvConfig, ["beta", "incidents"],
                            flags={"incidents": "--incident"})
    parser.add_argument("--json", action="store_true", help="one JSON object per episode")
    parser.add_argument("--gui", action="store_true", help="run sumo-gui (needs a display)")
    parser.add_argument("--sumo-args", default="", metavar="ARGS",
                        help='extra SUMO options, e.g. "--statistic-output s.xml"')
    return options + add_settings(parser, AssignmentContext,
                                  ["mismatch", "mismatch_seed", "so_solver"])


def cmd_simulate(args: argparse.Namespace) -> None:
    from transrl_sumo.policies import AssignmentContext
    from transrl_sumo.policies.rollout import SimulateConfig, run_episodes, summarise
    from transrl_sumo.rl.learned import policy_from_spec
    from transrl_sumo.scenario import resolve_scenario
    from transrl_sumo.sumo import EnvConfig, RoutingEnv, SumoOptions
    from transrl_sumo.sumo.env import simulated_scenario

    run = config(args, SimulateConfig)
    context = config(args, AssignmentContext)
    env_config = config(args, EnvConfig,
                        sumo=SumoOptions.from_string(args.sumo_args, gui=args.gui))
    scenario = simulated_scenario(resolve_scenario(args.network), run.sumo_mode, run.guidance)
    env_config.check_scenario(scenario)
    policy = policy_from_spec(run.policy, scenario, context)
    env = RoutingEnv(scenario, env_config)
    update, close = _counter(run.episodes, f"simulate {scenario.name}", "ep")
    seeds = run.seeds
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
        print(f"{policy.name} on {scenario.name}, beta={env_config.beta:g}: mean TTT "
              f"{summary.mean_ttt / 3600:.1f} veh·h, SD {summary.sd_ttt / 3600:.1f} veh·h "
              f"over {summary.episodes} episode(s)")


def options_solve(parser: argparse.ArgumentParser) -> list[Option]:
    from transrl_sumo.assignment import AssignmentSpec

    parser.add_argument("network", help=NETWORK_HELP)
    options = add_settings(
        parser, AssignmentSpec,
        ["method", "model", "mismatch", "mismatch_seed", "demand_seed", "beta",
         "max_iterations", "dt", "solver"],
        flags={"mismatch_seed": "--seed", "demand_seed": "--demand",
               "max_iterations": "--max-iter"}, required=["method"])
    parser.add_argument("--no-cache", action="store_true", help="do not reuse a cached solve")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="directory for ratios.csv, convergence.csv")
    parser.add_argument("--json", action="store_true", help="print one JSON summary")
    return options


def cmd_solve(args: argparse.Namespace) -> None:
    from transrl_sumo.assignment import (
        AssignmentSpec,
        convergence_table,
        ratios_table,
        solve_assignment,
    )
    from transrl_sumo.io import atomic_write_text, output_directory
    from transrl_sumo.scenario import resolve_scenario

    spec = config(args, AssignmentSpec)
    scenario = resolve_scenario(args.network)  # before --out is created: a refused one leaves none
    method = "ue" if spec.method == "due" else spec.method

    def progress(record) -> None:
        update(record.iteration + 1, gap=f"{record.gap:.4f}", ttt_h=f"{record.ttt / 3600:.1f}")

    with output_directory(args.out, "--out") as out:  # removed again if the solve fails
        update, close = _counter(spec.max_iterations, f"solve {method} on {spec.model}", "it")
        try:
            result = solve_assignment(scenario, spec, use_cache=not args.no_cache,
                                      on_iteration=progress)
        finally:
            close()
        atomic_write_text(out / "ratios.csv", ratios_table(scenario, result.ratios))
        atomic_write_text(out / "convergence.csv", convergence_table(result.history))
    summary = {"network": scenario.name, "method": method, "model": spec.model,
               "solver": result.chosen, "ttt_model": result.ttt, "gap": result.gap,
               "spread": result.history[result.best_iteration].spread,
               "iterations": len(result.history),
               "best_iteration": result.best_iteration, "seconds": result.seconds,
               "from_cache": result.from_cache, "out": str(out)}
    if args.json:
        print(json.dumps(summary))
    else:
        spread = result.history[result.best_iteration].spread
        exact = (f" (exact marginal costs; spread {spread:.1f} s)" if spread is not None
                 else "")
        print(f"{method} on {spec.model} ({scenario.name}), {result.chosen}: TTT "
              f"{result.ttt / 3600:.2f} veh·h, relative gap {result.gap:.4g}{exact}, "
              f"{len(result.history)} iterations "
              f"(best {result.best_iteration}), {result.seconds:.1f} s"
              f"{' (cached)' if result.from_cache else ''}; wrote {out}/ratios.csv, "
              "convergence.csv")


def options_baseline(parser: argparse.ArgumentParser) -> list[Option]:
    from transrl_sumo.assignment import UEBaselineSpec

    parser.add_argument("network", help=NETWORK_HELP)
    options = add_settings(parser, UEBaselineSpec, ["model", "max_iterations", "seed", "dt"],
                           flags={"max_iterations": "--iterations"})
    parser.add_argument("--json", action="store_true", help="print one JSON summary")
    return options


def cmd_baseline(args: argparse.Namespace) -> None:
    from transrl_sumo.assignment import UEBaselineSpec, solve_ue_baseline, store_ue_baseline
    from transrl_sumo.scenario import resolve_scenario

    spec = config(args, UEBaselineSpec)
    scenario = resolve_scenario(args.network)
    update, close = _counter(spec.max_iterations, f"UE baseline on {spec.model}", "it")

    def progress(record) -> None:
        update(record.iteration + 1, gap=f"{record.gap:.4f}", ttt_h=f"{record.ttt / 3600:.1f}")

    try:
        stored = solve_ue_baseline(scenario, spec, on_iteration=progress)
    finally:
        close()
    path = store_ue_baseline(scenario, stored)
    summary = {"network": scenario.name, "model": spec.model, "gap": stored.gap,
               "ttt_model": stored.ttt, "iterations": stored.iterations,
               "best_iteration": stored.best_iteration, "seconds": stored.seconds,
               "ods": len(stored.ratios), "file": str(path)}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"UE baseline on {spec.model} ({scenario.name}, {len(stored.ratios)} ODs): TTT "
              f"{stored.ttt / 3600:.2f} veh·h, relative gap {stored.gap:.4g}, "
              f"{stored.iterations} iterations (best {stored.best_iteration}), "
              f"{stored.seconds:.1f} s; wrote {path}")


def options_train(parser: argparse.ArgumentParser) -> list[Option]:
    from transrl_sumo.rl.training import TrainConfig

    parser.add_argument("network", help=NETWORK_HELP)
    options = add_settings(
        parser, TrainConfig,
        ["algo", "episodes", "sigma", "sigma_kind", "alpha", "beta", "seed", "n_envs",
         "incidents", "sumo_mode", "guidance", "mismatch", "mismatch_seed", "teacher_policy",
         "so_solver", "warm_start", "fallback_distance", "checkpoint_episodes",
         "sumo_iterations", "ue_check"],
        flags={"checkpoint_episodes": "--checkpoint-every", "sumo_iterations": "--ue-iterations",
               "incidents": "--incident"},
        required=["algo", "episodes"])
    parser.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    parser.add_argument("--select-on-validation", type=int, metavar="N",
                        help="beyond the paper: afterwards roll out model.zip and the model "
                             "before RL (initial_model.zip) on the N validation seeds below "
                             "1000 and record the one with the lower mean TTT in "
                             "DIR/selection.json (warm-started runs only)")
    parser.add_argument("--out", required=True, metavar="DIR", help="directory of the run")
    return options + _backend_options(parser)


def cmd_train(args: argparse.Namespace) -> None:
    from pathlib import Path

    from transrl_sumo.evaluation.selection import check_run_selection, select_run
    from transrl_sumo.rl.training import TrainConfig, train

    train_config = config(args, TrainConfig)  # train checks --out after loading the scenario
    backend = _backend(args)
    validation = args.select_on_validation
    if validation is not None:  # refused before any training
        check_run_selection(train_config, validation, "--select-on-validation")
    update, close = _counter(train_config.episodes, f"train {train_config.label}", "ep")
    try:
        episodes = train(args.network, train_config, args.out, resume=args.resume,
                         progress=update, backend=backend)
    finally:
        close()
    summary = {"label": train_config.label, "episodes": len(episodes), "out": args.out,
               "mean_ttt_last_10": float(episodes["ttt"].tail(10).mean()),
               "mean_wall_seconds_per_episode": float(episodes["wall_seconds"].mean())}
    if "worse_than_ue" in episodes:
        summary["share_worse_than_ue"] = float(episodes["worse_than_ue"].mean())
    finished = json.loads((Path(args.out) / "finished.json").read_text())
    summary["sumo_episodes"] = finished.get("sumo_episodes")  # warm-up, teacher rollouts too
    if validation is not None:
        summary["selection"] = select_run(args.network, train_config, args.out,
                                          validation, backend=backend).brief()
    print(json.dumps(summary))


def options_evaluate(parser: argparse.ArgumentParser) -> list[Option]:
    from transrl_sumo.evaluation.evaluate import EvaluationConfig
    from transrl_sumo.policies import AssignmentContext

    parser.add_argument("network", help=NETWORK_HELP)
    options = add_settings(parser, EvaluationConfig,
                           ["policies", "episodes", "seed", "beta", "incidents", "sumo_mode",
                            "guidance", "workers"],
                           flags={"incidents": "--incident"})
    options += add_settings(parser, AssignmentContext,
                            ["mismatch", "mismatch_seed", "sumo_iterations", "so_solver"],
                            flags={"sumo_iterations": "--ue-iterations"})
    parser.add_argument("--out", required=True, metavar="DIR", help="directory of the results")
    return options + _backend_options(parser)


def cmd_evaluate(args: argparse.Namespace) -> None:
    from pathlib import Path

    from transrl_sumo.evaluation.evaluate import EvaluationConfig, check_inputs, evaluate
    from transrl_sumo.policies import AssignmentContext

    context = config(args, AssignmentContext)
    eval_config = config(args, EvaluationConfig, context=context)
    backend = _backend(args)
    out = check_inputs(args.network, eval_config, args.out, "--out",  # no folder if refused
                       backend=backend)
    update, close = _counter(len(eval_config.policies) * eval_config.episodes, "evaluate", "ep")
    try:
        evaluate(args.network, eval_config, out, progress=update, backend=backend)
    finally:
        close()
    print((Path(out) / "summary.md").read_text())


def options_reproduce(parser: argparse.ArgumentParser) -> list[Option]:
    from transrl_sumo.evaluation.evaluate import EvaluationConfig
    from transrl_sumo.reproduce import BUDGETS, MISMATCH

    parser.add_argument("network", choices=tuple(MISMATCH))
    parser.add_argument("--budget", choices=tuple(BUDGETS), default="small")
    options = add_settings(parser, EvaluationConfig, ["workers"])
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="default: runs/reproduce-NETWORK-BUDGET")
    return options + _backend_options(parser)


def cmd_reproduce(args: argparse.Namespace) -> None:
    from transrl_sumo.evaluation.evaluate import EvaluationConfig
    from transrl_sumo.reproduce import reproduce

    update, close = _sweep_counter("study", "ep")
    try:
        report = reproduce(args.network, args.budget, args.out, **given(args, EvaluationConfig),
                           log=lambda message: print(message, file=sys.stderr, flush=True),
                           out_label="--out", backend=_backend(args), progress=update)
    finally:
        close()
    print(report.read_text())


def options_import(parser: argparse.ArgumentParser) -> list[Option]:
    """One sub-command per format of the importers' registry (its sources, its own options and
    every ImportConfig option)."""
    from transrl_sumo.importers.config import ImportConfig
    from transrl_sumo.importers.registry import FORMATS
    from transrl_sumo.settings import settings_of

    formats = parser.add_subparsers(dest="format", required=True, metavar="FORMAT")
    options: list[Option] = []
    for name, entry in FORMATS.items():
        command = formats.add_parser(name, help=entry.help, description=entry.help)
        command.add_argument("--verbose", action="store_true", default=argparse.SUPPRESS,
                             help=argparse.SUPPRESS)
        for source in entry.sources:
            command.add_argument(f"source:{source}", metavar=source, help="source path")
        if entry.options is not None:
            options += add_settings(command, entry.options, list(settings_of(entry.options)))
        options += add_settings(command, ImportConfig, list(settings_of(ImportConfig)))
        command.add_argument("--out", required=True, metavar="DIR",
                             help="scenario directory to write (replaced if an import wrote it)")
    return options


def cmd_import(args: argparse.Namespace) -> None:
    from transrl_sumo.importers.config import ImportConfig
    from transrl_sumo.importers.pipeline import import_network
    from transrl_sumo.importers.registry import FORMATS

    entry = FORMATS[args.format]
    options = None if entry.options is None else config(args, entry.options)
    sources = tuple(getattr(args, f"source:{source}") for source in entry.sources)
    result = import_network(args.format, sources, options, config(args, ImportConfig), args.out)
    plan = result.plan
    print(f"imported {plan.name}: {len(plan.nodes)} nodes, {len(plan.links)} edges, "
          f"{len(plan.ods)} ODs ({len(plan.controlled)} controlled), {result.paths} paths, "
          f"{len(plan.observed)} observed links, {plan.vehicles:.0f} vehicles; wrote "
          f"{result.out} ({result.seconds:.1f} s)")


def options_calibrate(parser: argparse.ArgumentParser) -> list[Option]:
    from transrl_sumo.calibration import CalibrationConfig

    parser.add_argument("network", help=NETWORK_HELP)
    parser.add_argument("--seeds", type=int, nargs="+", dest="CalibrationConfig.seeds",
                        default=argparse.SUPPRESS, metavar="N",
                        help="SUMO seeds to average over, e.g. --seeds 1 2 3 (default: "
                        f"{CalibrationConfig.seeds})")
    options = [Option(CalibrationConfig, "seeds", "--seeds")]
    options += add_settings(parser, CalibrationConfig,
                            ["window", "light_flow", "light_span", "workers"])
    parser.add_argument("--out", default=None, metavar="FILE",
                        help="file to write (default: calibration.toml beside scenario.toml, "
                        "or the cache if that directory is read-only; only those are loaded "
                        "with the scenario)")
    parser.add_argument("--json", action="store_true", help="print one JSON summary")
    return options


def cmd_calibrate(args: argparse.Namespace) -> None:
    from transrl_sumo.calibration import CalibrationConfig, plan_calibration, run_calibration

    plan = plan_calibration(args.network, config(args, CalibrationConfig), args.out, "--out")
    update, close = _counter(plan.runs, f"calibrate {plan.scenario.name}", "run")
    try:
        report = run_calibration(plan, progress=update)
    finally:
        close()
    summary = {"network": plan.scenario.name, "file": str(report.file), "runs": report.runs,
               "probe_groups": report.groups, "movements": len(report.movements),
               "movements_saturated": report.saturated,
               "merge_weights": sum(1 for m in report.merges.values() if m.written),
               "links_free_flow_speed": sum(1 for e in report.links.values()
                                            if e.free_flow_speed is not None),
               "seconds": round(report.seconds, 1)}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"calibrated {summary['network']}: {summary['movements_saturated']} of "
              f"{summary['movements']} movement capacities, "
              f"{summary['merge_weights']} merge weights, "
              f"{summary['links_free_flow_speed']} free-flow speeds from "
              f"{report.runs} SUMO runs ({report.groups} probe groups per seed), "
              f"{report.seconds:.1f} s; wrote {report.file}")


def options_estimate_demand(parser: argparse.ArgumentParser) -> list[Option]:
    from transrl_sumo.estimation.dode import DODEConfig

    parser.add_argument("network", help=NETWORK_HELP)
    parser.add_argument("--counts", required=True, metavar="FILE",
                        help="observed counts, CSV link,begin,end,count (s, veh)")
    parser.add_argument("--speeds", default=None, metavar="FILE",
                        help="observed space-mean link speeds, CSV link,begin,end,speed (s, m/s; "
                        "e.g. from `transrl-sumo edge-speeds`)")
    parser.add_argument("--prior", default=None, metavar="FILE",
                        help="prior demand, CSV od,interval,demand_veh_h (default: the "
                        "scenario's demand)")
    options = add_settings(parser, DODEConfig, ["max_iterations", "regularisation",
                                                "speed_weight"],
                           flags={"max_iterations": "--iterations"})
    parser.add_argument("--dt", type=float, default=5.0, help="CTM time step, s (default: 5)")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="new directory: scenario/, demand.csv, counts.csv, loss.csv, "
                        "counts_scatter.png, summary.json (with --speeds also speeds.csv, "
                        "speeds_scatter.png)")
    parser.add_argument("--json", action="store_true", help="print one JSON summary")
    return options


def cmd_estimate_demand(args: argparse.Namespace) -> None:
    from transrl_sumo.estimation.dode import DODEConfig
    from transrl_sumo.estimation.run import run_estimation

    dode = config(args, DODEConfig)
    update, close = _counter(dode.max_iterations, f"estimate demand of {args.network}", "it")
    try:
        report = run_estimation(args.network, args.counts, args.out, args.prior, dode,
                                dt=args.dt, on_iteration=lambda h: update(
                                    h.iteration + 1, loss=f"{h.loss:.4g}"),
                                speeds_file=args.speeds)
    finally:
        close()
    if args.json:
        print(json.dumps(report.summary()))
    else:
        speeds = (f"; speeds R² {report.speeds_r2_prior:.3f} -> {report.speeds_r2_estimate:.3f}"
                  f" ({report.speeds})" if report.speeds else "")
        print(f"estimated demand from {report.counts} counts in {report.iterations} iterations "
              f"({report.seconds:.1f} s): counts R² {report.r2_prior:.3f} (prior) -> "
              f"{report.r2_estimate:.3f}{speeds}; wrote {report.out}/scenario, demand.csv, "
              "counts.csv, counts_scatter.png")


def options_detector_counts(parser: argparse.ArgumentParser) -> list[Option]:
    parser.add_argument("network", help=NETWORK_HELP)
    parser.add_argument("--output", required=True, metavar="FILE",
                        help="SUMO induction-loop (E1) output XML")
    parser.add_argument("--additional", required=True, metavar="FILE",
                        help="the SUMO additional file defining those loops (id -> lane)")
    parser.add_argument("--out", required=True, metavar="FILE", help="counts CSV to write")
    return []


def cmd_detector_counts(args: argparse.Namespace) -> None:
    from transrl_sumo.estimation.counts import counts_from_detectors, detector_lanes, write_counts
    from transrl_sumo.scenario import resolve_scenario

    scenario = resolve_scenario(args.network)
    counts = counts_from_detectors(args.output, detector_lanes(args.additional), scenario)
    write_counts(args.out, counts)
    print(f"wrote {len(counts)} counts on {len({c.link for c in counts})} links to {args.out}")


def options_edge_speeds(parser: argparse.ArgumentParser) -> list[Option]:
    parser.add_argument("network", help=NETWORK_HELP)
    parser.add_argument("--edgedata", required=True, metavar="FILE",
                        help="SUMO edge data XML (--edgedata-output, or an <edgeData> mean-data "
                        "definition with a period; micro or meso)")
    parser.add_argument("--out", required=True, metavar="FILE", help="speeds CSV to write")
    return []


def cmd_edge_speeds(args: argparse.Namespace) -> None:
    from transrl_sumo.estimation.counts import speeds_from_edgedata, write_speeds
    from transrl_sumo.scenario import resolve_scenario

    speeds = speeds_from_edgedata(args.edgedata, resolve_scenario(args.network))
    write_speeds(args.out, speeds)
    print(f"wrote {len(speeds)} speeds on {len({v.link for v in speeds})} links to {args.out}")


#: command -> (help, add its options, run it)
COMMANDS: dict[str, tuple[str, Callable[[argparse.ArgumentParser], list[Option]],
                          Callable[[argparse.Namespace], None]]] = {
    "networks": ("list bundled networks", options_networks, cmd_networks),
    "simulate": ("run a policy in SUMO for some episodes", options_simulate, cmd_simulate),
    "solve": ("solve DUE or SO on the CTM or in SUMO", options_solve, cmd_solve),
    "estimate-demand": ("estimate OD demand per interval from link counts (DODE on the CTM)",
                        options_estimate_demand, cmd_estimate_demand),
    "detector-counts": ("turn SUMO induction-loop output into a counts CSV",
                        options_detector_counts, cmd_detector_counts),
    "edge-speeds": ("turn SUMO edge data into a speeds CSV", options_edge_speeds,
                    cmd_edge_speeds),
    "baseline": ("solve and store the user-equilibrium baseline of every OD (uncontrolled "
                 "ODs follow it)", options_baseline, cmd_baseline),
    "train": ("train TransRL, SAC or PPO on a network", options_train, cmd_train),
    "evaluate": ("compare policies on common random demand", options_evaluate, cmd_evaluate),
    "reproduce": ("run the whole study for a network", options_reproduce, cmd_reproduce),
    "calibrate": ("measure the CTM's parameters in SUMO (free-flow speeds, turn capacities) "
                  "into calibration.toml", options_calibrate, cmd_calibrate),
    "import": ("import a network (OSM, SUMO, TNTP, MAC-POSTS) as a scenario directory",
               options_import,
               cmd_import),
}


def build_parser(commands: Iterable[str] | None = None) -> ArgumentParser:
    """The parser; only ``commands`` get their options (all by default). Options need the
    configuration classes, some of which import torch, so :func:`main` builds only the one
    command it runs."""
    wanted = set(COMMANDS if commands is None else commands)
    parser = ArgumentParser(prog=PROG, description="Real-time system-optimal routing under "
                            "uncertainty on SUMO.")
    parser.add_argument("--verbose", action="store_true",
                        help="on an error, show the traceback and the detail behind it")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for name, (text, add_options, run) in COMMANDS.items():
        command = subparsers.add_parser(name, help=text, description=text)
        command.add_argument("--verbose", action="store_true", default=argparse.SUPPRESS,
                             help=argparse.SUPPRESS)
        options = add_options(command) if name in wanted else []
        command.set_defaults(func=run, _options=options)
    return parser


# -- errors and warnings on stderr, one line each ----------------------------------------------


class LogLines(logging.Handler):
    """Library log records on stderr, one line each: ``transrl-sumo: warning: ...``. With
    ``verbose``, INFO records too, and further message lines and tracebacks."""

    def __init__(self, verbose: bool = False) -> None:
        super().__init__(logging.INFO if verbose else logging.WARNING)
        self.verbose = verbose

    def emit(self, record: logging.LogRecord) -> None:
        try:
            first, *rest = record.getMessage().splitlines() or [""]
            print(f"{PROG}: {record.levelname.lower()}: {first}", file=sys.stderr, flush=True)
            if self.verbose:
                for line in rest:
                    print(f"    {line}", file=sys.stderr)
                if record.exc_info:
                    traceback.print_exception(*record.exc_info, file=sys.stderr)
        except Exception:  # logging must never break the command
            self.handleError(record)


@contextlib.contextmanager
def _log_lines(verbose: bool) -> Iterator[None]:
    """Route the package's log records to :class:`LogLines` while a command runs."""
    logger = logging.getLogger("transrl_sumo")
    handler = LogLines(verbose)
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(handler.level)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)


def _flag_message(exc: SettingError, options: Sequence[Option]) -> str:
    """The error under the flag the user typed, if the command exposes that field."""
    for option in options:
        if option.owner is exc.owner and option.name == exc.field:
            return f"{option.flag} {exc.typed_problem}"
    return str(exc)


def _fail(message: str, exc: BaseException, verbose: bool) -> int:
    """Print ``transrl-sumo: error: <first line>`` (traceback and detail with --verbose)."""
    if verbose:
        traceback.print_exception(exc, file=sys.stderr)
    first, *rest = message.splitlines() or [""]
    if rest and not verbose:
        first += " (details with --verbose)"
    print(f"{PROG}: error: {first}", file=sys.stderr)
    if verbose:
        for line in rest:
            print(f"    {line}", file=sys.stderr)
    return 2


def _command_in(argv: Sequence[str]) -> str | None:
    """The command word of ``argv`` (the global options take no value)."""
    return next((a for a in argv if not a.startswith("-")), None)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (0, 2 for bad input, 130 interrupted)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        command = _command_in(argv)
        args = build_parser([command] if command in COMMANDS else []).parse_args(argv)
    except CommandLineError as exc:
        return _fail(str(exc), exc, False)
    except SystemExit as exc:  # --help
        return exc.code if isinstance(exc.code, int) else 0
    with _log_lines(args.verbose):
        try:
            args.func(args)
        except SettingError as exc:
            return _fail(_flag_message(exc, args._options), exc, args.verbose)
        except TransRLError as exc:
            return _fail(str(exc), exc, args.verbose)
        except KeyboardInterrupt:
            print(f"{PROG}: interrupted", file=sys.stderr)
            return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
