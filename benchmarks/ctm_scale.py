"""CTM on a large network (Anaheim): time and peak memory of one loading and of the pre-DSO solve.

One JSON object on stdout. Every measurement runs in a fresh interpreter (``--probe KIND``), so
its peak memory (``ru_maxrss``, whole process: Python, numpy, numba, the scenario) is its own;
``baseline_rss_mb`` is the same process before its first loading.

- ``sparse``: one :func:`transrl_sumo.ctm.load` of the mean demand with the initial MSA ratios
  (controlled ODs on their free-flow fastest path, the others on their baseline split), on the
  network built once at ``--dt``. Median of ``--repeats`` after one compiling / cache-loading
  step. The state is one slot per (cell, path through it); links shorter than v dt are one
  cell of length v dt (rule in :mod:`transrl_sumo.ctm.network`; ``short_links`` lists them with
  the free-flow time the rule adds, dt - length / v).
- ``dense`` (``--dense``): the same loading on the dense ``n[cell, path]`` kernel this package
  used before (``tests/ctm_dense_reference.py``, verbatim), same network, for the first
  ``--dense-steps`` steps only (the whole episode takes many minutes), against the sparse kernel
  over the same steps; ``identical`` says whether every output array is equal bit for bit.
- ``uxsim``: UXsim's C++ engine on the same links, vehicles and path split (the set-up of
  ``benchmarks/ctm_speed.py``: platoons of ``--ux-deltan`` vehicles, ``enforce_route``, dt =
  deltan * 1 s); build (World, links, platoons) + simulate + TTT, median of ``--repeats``.
- ``so``: the pre-DSO solve, :func:`transrl_sumo.dta.solve` with method ``so`` on the CTM
  (mean demand, the scenario's controlled ODs), at most ``--so-iterations`` MSA iterations.

    python benchmarks/ctm_scale.py SCENARIO_DIR [--dt 5] [--repeats 3] [--dense] [--skip-uxsim]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", help="scenario directory (e.g. written by import tntp)")
    parser.add_argument("--dt", type=float, default=5.0, help="CTM time step, s")
    parser.add_argument("--repeats", type=int, default=3, help="timed loadings per model")
    parser.add_argument("--dense", action="store_true", help="also time the dense kernel")
    parser.add_argument("--dense-steps", type=int, default=360,
                        help="steps of the dense comparison")
    parser.add_argument("--skip-uxsim", action="store_true", help="do not run UXsim")
    parser.add_argument("--skip-so", action="store_true", help="do not run the pre-DSO solve")
    parser.add_argument("--so-iterations", type=int, default=60, help="MSA iterations at most")
    parser.add_argument("--ux-deltan", type=int, default=5, help="UXsim platoon size, veh")
    parser.add_argument("--probe", choices=["sparse", "dense", "uxsim", "so"],
                        help=argparse.SUPPRESS)
    return parser.parse_args(argv)


def rss_mb() -> float:
    """Peak resident memory of this process so far, MiB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def inputs(args: argparse.Namespace) -> tuple[Any, np.ndarray, list[np.ndarray]]:
    """The scenario, its mean vehicles per OD and interval, and the initial MSA ratios."""
    from transrl_sumo.demand import realise_demand
    from transrl_sumo.dta.msa import free_flow_all_or_nothing
    from transrl_sumo.scenario import resolve_scenario

    scenario = resolve_scenario(args.scenario)
    vehicles = realise_demand(scenario, 0.0, None).counts.astype(float)
    return scenario, vehicles, free_flow_all_or_nothing(scenario)


def network_facts(network: Any) -> dict[str, Any]:
    edges = network.scenario.network.edges
    dt = network.config.dt
    short = {link: round(dt - edges[link].length / network.link_fd[network.link_ids.index(link)].v,
                         3) for link in network.short_links}
    return {"dt_s": dt, "links": network.n_links, "cells": network.n_cells,
            "paths": network.n_paths, "slots": network.n_slots,
            "dense_state_values": network.n_cells * network.n_paths,
            "short_links": len(short),
            "short_link_added_free_flow_s_max": max(short.values(), default=0.0),
            "short_links_added_free_flow_s": short}


def probe_sparse(args: argparse.Namespace) -> dict[str, Any]:
    from transrl_sumo.ctm import CTMConfig, build_ctm, load
    from transrl_sumo.ctm.kernel import run_ctm
    from transrl_sumo.ctm.loading import departures_per_step

    scenario, vehicles, ratios = inputs(args)
    started = time.perf_counter()
    network = build_ctm(scenario, CTMConfig(dt=args.dt))
    build_s = time.perf_counter() - started
    baseline = rss_mb()
    departures = departures_per_step(network, vehicles, ratios)
    started = time.perf_counter()
    run_ctm(network.arrays, departures, 1, False)  # compile, or load numba's cache
    first_step_s = time.perf_counter() - started
    times, result = [], None
    for _ in range(args.repeats):
        started = time.perf_counter()
        result = load(network, vehicles, ratios)
        times.append(time.perf_counter() - started)
    assert result is not None
    return {**network_facts(network), "vehicles": float(vehicles.sum()), "build_s": build_s,
            "compile_or_cache_s": first_step_s, "load_median_s": statistics.median(times),
            "load_min_s": min(times), "load_max_s": max(times), "steps": len(result.times) - 1,
            "ttt_veh_h": result.ttt / 3600, "in_system_at_cutoff": result.in_system_at_end,
            "baseline_rss_mb": baseline, "peak_rss_mb": rss_mb()}


def probe_dense(args: argparse.Namespace) -> dict[str, Any]:
    sys.path.insert(0, str(ROOT))
    from tests.ctm_dense_reference import dense_turn_out, run_ctm_dense
    from transrl_sumo.ctm import CTMConfig, build_ctm
    from transrl_sumo.ctm.kernel import run_ctm
    from transrl_sumo.ctm.loading import departures_per_step, only_paths_with_demand

    scenario, vehicles, ratios = inputs(args)
    network = build_ctm(scenario, CTMConfig(dt=args.dt))
    departures = departures_per_step(network, vehicles, ratios)
    turn_out = dense_turn_out(network.arrays)
    run_ctm_dense(network.arrays, turn_out, departures[:1], 1, False)  # compile / cache
    run_ctm(network.arrays, departures[:1], 1, False)
    baseline = rss_mb()
    steps = args.dense_steps
    started = time.perf_counter()
    dense = run_ctm_dense(network.arrays, turn_out, departures, steps, False)
    dense_s = time.perf_counter() - started
    peak = rss_mb()
    started = time.perf_counter()
    arrays = only_paths_with_demand(network.arrays, (departures > 0.0).any(axis=0))
    sparse = run_ctm(arrays, departures, steps, False)
    sparse_s = time.perf_counter() - started
    identical = all(np.array_equal(a, b) for a, b in zip(dense[:3], sparse[:3], strict=True))
    return {"dt_s": args.dt, "steps": steps, "dense_s": dense_s, "sparse_s": sparse_s,
            "ratio_dense_over_sparse": dense_s / sparse_s,
            "identical": bool(identical and dense[3] == sparse[3]),
            "dense_state_mb": 3 * network.n_cells * network.n_paths * 8 / 2**20,
            "baseline_rss_mb": baseline, "peak_rss_mb": peak}


def probe_uxsim(args: argparse.Namespace) -> dict[str, Any]:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import uxsim
    from ctm_speed import UXsimSettings, add_platoons, silenced, uxsim_ttt, uxsim_world

    scenario, vehicles, ratios = inputs(args)
    settings = UXsimSettings(deltan=args.ux_deltan)
    baseline = rss_mb()
    runs = []
    for _ in range(args.repeats):
        with silenced():
            started = time.perf_counter()
            world = uxsim_world(scenario, settings, logging=False)
            add_platoons(world, scenario, vehicles, ratios, settings)
            built = time.perf_counter()
            world.exec_simulation()
            simulated = time.perf_counter()
            ttt = uxsim_ttt(world, float(scenario.timing.cutoff))
            done = time.perf_counter()
        runs.append((built - started, simulated - built, done - started, ttt))
        del world
    return {"uxsim_version": uxsim.__version__, "engine": "cpp", "dt_s": settings.dt,
            "deltan": settings.deltan,
            "build_median_s": statistics.median(r[0] for r in runs),
            "simulate_median_s": statistics.median(r[1] for r in runs),
            "total_median_s": statistics.median(r[2] for r in runs),
            "ttt_all_vehicles_veh_h": runs[-1][3]["ttt_all_vehicles"] / 3600,
            "unfinished_vehicles": runs[-1][3]["unfinished_vehicles"],
            "baseline_rss_mb": baseline, "peak_rss_mb": rss_mb()}


def probe_so(args: argparse.Namespace) -> dict[str, Any]:
    from transrl_sumo.ctm import CTMConfig
    from transrl_sumo.dta import CTMLoader, SolverConfig, solve

    scenario, vehicles, _ = inputs(args)
    started = time.perf_counter()
    loader = CTMLoader(scenario, CTMConfig(dt=args.dt))
    solution = solve(loader, vehicles, SolverConfig(method="so",
                                                    max_iterations=args.so_iterations))
    seconds = time.perf_counter() - started
    history = solution.history
    return {"dt_s": args.dt, "controlled_ods": sum(od.controlled for od in scenario.ods),
            "seconds": seconds, "iterations": len(history),
            "seconds_per_iteration": solution.seconds / len(history),
            "ttt_first_veh_h": history[0].ttt / 3600, "ttt_best_veh_h": solution.ttt / 3600,
            "gap_best": solution.gap, "best_iteration": solution.best_iteration,
            "peak_rss_mb": rss_mb()}


PROBES = {"sparse": probe_sparse, "dense": probe_dense, "uxsim": probe_uxsim, "so": probe_so}


def run_probe(kind: str, argv: list[str]) -> dict[str, Any]:
    """Run one probe in a fresh interpreter and return its JSON."""
    done = subprocess.run([sys.executable, __file__, *argv, "--probe", kind],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1] if done.stderr else "failed"}
    return json.loads(done.stdout)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    if args.probe:
        print(json.dumps(PROBES[args.probe](args)))
        return
    kinds = ["sparse"] + (["dense"] if args.dense else []) + ([] if args.skip_uxsim
                                                             else ["uxsim"])
    kinds += [] if args.skip_so else ["so"]
    report: dict[str, Any] = {"scenario": args.scenario, "repeats": args.repeats}
    for kind in kinds:
        report[kind] = run_probe(kind, argv)
    sparse = report["sparse"]
    if "uxsim" in report and "load_median_s" in sparse and "total_median_s" in report["uxsim"]:
        report["ratio_uxsim_total_over_sparse"] = (report["uxsim"]["total_median_s"]
                                                   / sparse["load_median_s"])
        report["ratio_uxsim_simulate_over_sparse"] = (report["uxsim"]["simulate_median_s"]
                                                      / sparse["load_median_s"])
    report["targets"] = {"ratio_uxsim_over_ours": 3.0, "peak_gib": 4.0, "so_seconds": 60.0}
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
