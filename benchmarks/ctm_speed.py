"""Speed and solution quality of our path-based CTM against UXsim (C++ engine) on the same networks.

Three comparisons, one JSON object on stdout:

1. **Network loading, ours.** One :func:`transrl_sumo.ctm.load` of the mean demand with a fixed
   path split (two-route (0.85, 0.15); corridor O11 (0.8, 0.2, 0), O12 (0.5, 0.5, 0, 0)) on the
   network built once by :func:`build_ctm` (dt = ``--dt``). Median of ``--repeats`` after a warm-up
   call. ``ctm_first_call``: the first load in this process (numba compiles, or loads its
   on-disk cache if present) and in a fresh interpreter with an empty ``NUMBA_CACHE_DIR``
   (true JIT compilation); the kernel is shared, so only the first network pays it.
2. **Network loading, UXsim.** The same links (length, free-flow speed, lanes, capacity and jam
   density from :func:`link_fundamental_diagram`), the same vehicles per OD and interval and the
   same split: every platoon gets its path via ``Vehicle.enforce_route``. UXsim is run with its
   fastest engine, ``World(cpp=True)``. Its time step is ``DELTAT = reaction_time * deltan``
   (defaults 1 s * 5 veh = 5 s, the same as our dt); vehicles travel in platoons of ``deltan``.
   UXsim's link model is Newell's simplified car-following model with a triangular fundamental
   diagram whose capacity follows from ``reaction_time`` (per lane) and the jam density; we cap
   it at our capacity with ``capacity_out`` and ``capacity_in`` (the backward wave speed then
   differs from ours, see ``caveats`` in the output). A UXsim loading must build a fresh World,
   so we time ``build`` (World, nodes, links, platoons with routes), ``simulate``
   (``exec_simulation``) and ``ttt`` (analyzer) separately; the headline ratio is
   UXsim build+simulate+ttt over our ``load`` (what one assignment iteration pays on each
   side), the simulation-only ratio is reported next to it.
3. **Dynamic traffic assignment.** Our MSA DUE and SO (:func:`transrl_sumo.dta.solve`) against
   UXsim's day-to-day ``SolverDUE`` and ``SolverDSO_D2D`` (C++ engine, our path sets as
   ``route_sets``) on both networks, and on the analytic two-route network of ``tests/test_dta.py``
   whose closed-form SO TTT is 300 000 veh·s (UE 455 000 veh·s): relative errors of both.

TTT is in veh·s. Ours counts origin queues and vehicles still travelling at the cut-off (up to
it); UXsim's analyzer counts completed trips only (departure = scheduled time, so origin waiting
is included); ``ttt_all_vehicles`` adds unfinished platoons up to the cut-off for a like-for-like
number.

    python benchmarks/ctm_speed.py [--repeats 15] [--skip-uxsim-dta] [--ux-deltan 1]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from transrl_sumo.ctm import CTMConfig, build_ctm, load
from transrl_sumo.ctm.network import link_fundamental_diagram
from transrl_sumo.demand import realise_demand
from transrl_sumo.dta import CTMLoader, SolverConfig, solve
from transrl_sumo.scenario import resolve_scenario
from transrl_sumo.scenario.model import (
    Scenario,
)
from transrl_sumo.scenario.synthetic import (
    ANALYTIC_DEMAND,
    ANALYTIC_TTT_SO,
    ANALYTIC_TTT_UE,
    analytic_two_route,
)

#: Fixed path split per bundled network (per OD, in scenario order).
FIXED_SPLITS: dict[str, list[list[float]]] = {
    "two-route": [[0.85, 0.15]],
    "corridor": [[0.8, 0.2, 0.0], [0.5, 0.5, 0.0, 0.0]],
}



@dataclass(frozen=True)
class UXsimSettings:
    """UXsim World settings: time step = reaction_time * deltan (s)."""

    deltan: int = 5
    reaction_time: float = 1.0
    seed: int = 0

    @property
    def dt(self) -> float:
        return self.reaction_time * self.deltan


# ---------------------------------------------------------------------------------- helpers


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--networks", nargs="+", default=["two-route", "corridor"],
                        choices=sorted(FIXED_SPLITS))
    parser.add_argument("--repeats", type=int, default=15, help="timed loadings per model")
    parser.add_argument("--dt", type=float, default=5.0, help="our CTM time step, s")
    parser.add_argument("--ux-deltan", type=int, default=5, help="UXsim platoon size, veh")
    parser.add_argument("--ux-reaction-time", type=float, default=1.0,
                        help="UXsim reaction time, s (its dt = reaction time * deltan)")
    parser.add_argument("--seed", type=int, default=0, help="UXsim world / solver seed")
    parser.add_argument("--dta-iterations", type=int, default=60,
                        help="MSA iterations (ours) on the bundled networks")
    parser.add_argument("--analytic-iterations", type=int, default=150,
                        help="MSA iterations (ours) on the analytic case")
    parser.add_argument("--ux-dta-iterations", type=int, default=100,
                        help="UXsim day-to-day iterations")
    parser.add_argument("--skip-uxsim-dta", action="store_true",
                        help="do not run UXsim's DUE / DSO solvers")
    parser.add_argument("--uxsim-dta-networks", nargs="+", default=None,
                        help="bundled networks for UXsim's solvers (default: --networks)")
    parser.add_argument("--skip-cold-compile", action="store_true",
                        help="do not measure numba compilation in a fresh interpreter")
    parser.add_argument("--first-call-probe", default=None, help=argparse.SUPPRESS)
    return parser.parse_args(argv)


@contextlib.contextmanager
def silenced() -> Iterator[None]:
    """Send stdout (Python and C level) to /dev/null: UXsim prints progress."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(io.StringIO()):
        os.dup2(devnull.fileno(), 1)
        try:
            yield
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)


def timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    started = time.perf_counter()
    out = fn()
    return time.perf_counter() - started, out


def fixed_ratios(scenario: Scenario, split: list[list[float]]) -> list[np.ndarray]:
    """Per OD: (intervals, n_paths) constant ratios."""
    intervals = scenario.timing.intervals
    return [np.tile(np.asarray(s, dtype=float), (intervals, 1)) for s in split]


def mean_vehicles(scenario: Scenario) -> np.ndarray:
    return realise_demand(scenario, 0.0, None).counts.astype(float)


def analytic_scenario() -> Scenario:
    """The closed-form two-route case (transrl_sumo.scenario.synthetic)."""
    return analytic_two_route()


def analytic_vehicles() -> np.ndarray:
    return np.array([[d * 300 / 3600 for d in ANALYTIC_DEMAND]])


def load_scenario(name: str) -> Scenario:
    return analytic_scenario() if name == "analytic-two-route" else resolve_scenario(name)


def rel_error(value: float, reference: float) -> float:
    return (value - reference) / reference


# ------------------------------------------------------------------------------- our CTM


def first_call_seconds(name: str, dt: float) -> float:
    """Time of the first load in this process (numba compiles or loads its cache here)."""
    scenario = load_scenario(name)
    network = build_ctm(scenario, CTMConfig(dt=dt))
    vehicles, ratios = mean_vehicles(scenario), fixed_ratios(scenario, FIXED_SPLITS[name])
    seconds, _ = timed(lambda: load(network, vehicles, ratios))
    return seconds


def cold_compile_seconds(name: str, dt: float) -> float | None:
    """First-call time in a fresh interpreter with an empty numba cache directory."""
    with tempfile.TemporaryDirectory(prefix="uxbench-numba-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        done = subprocess.run([sys.executable, __file__, "--first-call-probe", name,
                               "--dt", str(dt)], env=env, capture_output=True, text=True,
                              check=False, timeout=600)
    if done.returncode != 0:
        return None
    return float(json.loads(done.stdout)["first_call_s"])


def ctm_loading(name: str, dt: float, repeats: int) -> dict[str, Any]:
    scenario = resolve_scenario(name)
    build_s, network = timed(lambda: build_ctm(scenario, CTMConfig(dt=dt)))
    vehicles, ratios = mean_vehicles(scenario), fixed_ratios(scenario, FIXED_SPLITS[name])
    load(network, vehicles, ratios)  # warm-up
    times, result = [], None
    for _ in range(repeats):
        seconds, result = timed(lambda: load(network, vehicles, ratios))
        times.append(seconds)
    assert result is not None
    return {"dt_s": dt, "cells": int(network.n_cells), "paths": int(network.n_paths),
            "vehicles": float(vehicles.sum()), "build_s": build_s,
            "load_median_s": statistics.median(times), "load_min_s": min(times),
            "ttt": result.ttt, "in_system_at_cutoff": result.in_system_at_end}


def ctm_dta(scenario: Scenario, vehicles: np.ndarray, iterations: int,
            dt: float) -> dict[str, Any]:
    loader = CTMLoader(scenario, CTMConfig(dt=dt))
    out: dict[str, Any] = {}
    for method in ("due", "so"):
        sol = solve(loader, vehicles, SolverConfig(method=method, max_iterations=iterations))
        out[method] = {"ttt": sol.ttt, "seconds": sol.seconds, "iterations": len(sol.history),
                       "gap": sol.gap, "converged": sol.converged}
    return out


# -------------------------------------------------------------------------------- UXsim


def uxsim_world(scenario: Scenario, settings: UXsimSettings, logging: bool) -> Any:
    """An empty C++ World with the scenario's links (only those on some path)."""
    from uxsim import World

    edges = scenario.network.edges
    used = list(scenario.used_links)
    W = World(cpp=True, name=scenario.name, deltan=settings.deltan,
              reaction_time=settings.reaction_time, tmax=float(scenario.timing.cutoff),
              random_seed=settings.seed, print_mode=0, save_mode=0, show_mode=0,
              show_progress=0, vehicle_logging_timestep_interval=1 if logging else -1)
    nodes = sorted({edges[e].from_node for e in used} | {edges[e].to_node for e in used})
    for k, node in enumerate(nodes):
        W.addNode(node, float(k), 0.0)
    for e in used:
        fd = link_fundamental_diagram(scenario, e)
        W.addLink(e, edges[e].from_node, edges[e].to_node, length=edges[e].length,
                  free_flow_speed=fd.v, jam_density=fd.jam_density,
                  number_of_lanes=edges[e].lanes, merge_priority=fd.capacity,
                  capacity_out=fd.capacity, capacity_in=fd.capacity)
    return W


def platoon_steps(scenario: Scenario, per_interval: np.ndarray, settings: UXsimSettings
                  ) -> np.ndarray:
    """Departure step of every platoon: cumulative rounding of the (uniform within an interval)
    cumulative demand to whole platoons, so totals match ours within deltan / 2."""
    timing = scenario.timing
    steps = int(np.ceil(timing.horizon / settings.dt))
    knots = np.arange(timing.intervals + 1) * timing.interval
    cumulative = np.concatenate(([0.0], np.cumsum(per_interval)))
    grid = np.minimum(np.arange(steps + 1) * settings.dt, timing.horizon)
    platoons = np.floor(np.interp(grid, knots, cumulative) / settings.deltan + 0.5)
    return np.repeat(np.arange(steps), np.diff(platoons).astype(np.int64))


def add_platoon(W: Any, orig: str, dest: str, step: int, settings: UXsimSettings) -> Any:
    """One platoon departing at ``step`` (UXsim floors departure times to steps); returns it.

    ``addVehicle(t)`` asks the C++ engine for deltan / DELTAT veh/s over [t, t + DELTAT), i.e.
    steps int(t / DELTAT) .. int(t / DELTAT + 1) - 1: with t mid-step exactly one step, but
    (deltan / DELTAT) * DELTAT may round below deltan when DELTAT is not exact in binary (e.g.
    5.28 s) and create nothing; then ``adddemand`` of deltan + 0.5 vehicles over that step
    (slower) creates exactly one.
    """
    dt = settings.dt
    try:
        return W.addVehicle(orig, dest, (step + 0.5) * dt)
    except IndexError:
        W.adddemand(orig, dest, (step + 0.5) * dt, (step + 1.5) * dt,
                    flow=(settings.deltan + 0.5) / dt)
        return next(reversed(W.VEHICLES.values()))


def add_platoons(W: Any, scenario: Scenario, vehicles: np.ndarray,
                 ratios: list[np.ndarray] | None, settings: UXsimSettings) -> None:
    """Platoons per OD and path; with ``ratios`` each one follows its path (enforce_route),
    without, one stream per OD routed by UXsim (its DUO, or a DTA solver)."""
    edges = scenario.network.edges
    for i, od in enumerate(scenario.ods):
        orig, dest = edges[od.origin].from_node, edges[od.destination].to_node
        shares = [None] if ratios is None else range(od.n_paths)
        for p in shares:
            flow = vehicles[i] if p is None else vehicles[i] * ratios[i][:, p]
            for step in platoon_steps(scenario, flow, settings):
                veh = add_platoon(W, orig, dest, int(step), settings)
                if p is not None:
                    veh.enforce_route(list(od.paths[p]))


def uxsim_ttt(W: Any, cutoff: float) -> dict[str, float]:
    """Analyzer TTT (completed trips) and TTT of all platoons, unfinished up to the cut-off."""
    W.analyzer.basic_analysis()
    total = 0.0
    unfinished = 0
    for veh in W.VEHICLES.values():
        if veh.state == "end":
            total += veh.travel_time
        else:
            unfinished += 1
            total += cutoff - veh.departure_time_in_second
    return {"ttt": float(W.analyzer.total_travel_time), "ttt_all_vehicles": total * W.DELTAN,
            "vehicles": float(len(W.VEHICLES) * W.DELTAN),
            "unfinished_vehicles": float(unfinished * W.DELTAN)}


def uxsim_loading(name: str, settings: UXsimSettings, repeats: int) -> dict[str, Any]:
    scenario = resolve_scenario(name)
    vehicles, ratios = mean_vehicles(scenario), fixed_ratios(scenario, FIXED_SPLITS[name])

    def once() -> tuple[float, float, float, dict[str, float]]:
        with silenced():
            build_s, W = timed(lambda: uxsim_world(scenario, settings, logging=False))
            platoon_s, _ = timed(lambda: add_platoons(W, scenario, vehicles, ratios, settings))
            sim_s, _ = timed(W.exec_simulation)
            ttt_s, ttt = timed(lambda: uxsim_ttt(W, float(scenario.timing.cutoff)))
        return build_s + platoon_s, sim_s, ttt_s, ttt

    once()  # warm-up (imports, analyzer fonts)
    runs = [once() for _ in range(repeats)]
    totals = [b + s + t for b, s, t, _ in runs]
    return {"engine": "cpp", "dt_s": settings.dt, "deltan": settings.deltan,
            "reaction_time_s": settings.reaction_time,
            "build_median_s": statistics.median(r[0] for r in runs),
            "simulate_median_s": statistics.median(r[1] for r in runs),
            "ttt_median_s": statistics.median(r[2] for r in runs),
            "total_median_s": statistics.median(totals), **runs[-1][3]}


def uxsim_dta(scenario: Scenario, vehicles: np.ndarray, settings: UXsimSettings,
              iterations: int) -> dict[str, Any]:
    """UXsim's C++ day-to-day DUE and DSO with our path sets as route sets."""
    from uxsim.DTAsolvers import SolverDSO_D2D, SolverDUE

    edges = scenario.network.edges
    route_sets = {(edges[od.origin].from_node, edges[od.destination].to_node):
                  [list(p) for p in od.paths] for od in scenario.ods}

    def world() -> Any:
        W = uxsim_world(scenario, settings, logging=True)
        add_platoons(W, scenario, vehicles, None, settings)
        return W

    out: dict[str, Any] = {}
    for key, cls in (("due", SolverDUE), ("dso", SolverDSO_D2D)):
        random.seed(settings.seed)  # the solvers draw route swaps from Python's `random`
        with silenced(), warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            solver = cls(world, cpp=True)
            seconds, _ = timed(lambda s=solver: s.solve(max_iter=iterations,
                                                        route_sets=route_sets,
                                                        print_progress=False))
        ttts = [float(t) for t in solver.ttts]
        quarter = max(1, iterations // 4)
        out[key] = {"ttt_last": ttts[-1], "ttt_mean_last_quarter": statistics.mean(
                        ttts[-quarter:]),
                    "ttt_best": min(ttts), "seconds": seconds, "iterations": len(ttts),
                    "time_gap_per_vehicle_last_quarter_s": statistics.mean(
                        float(g) for g in solver.t_gaps[-quarter:]),
                    "iterations_with_unfinished_trips": sum(
                        "have not finished" in str(w.message) for w in caught)}
    return out


# -------------------------------------------------------------------------------- report


def caveats(settings: UXsimSettings) -> list[str]:
    return [
        "UXsim is Newell's simplified car-following model (platoons of deltan vehicles), ours a "
        "path-based CTM with fluid flow; both have a triangular FD with the same v, capacity "
        "and jam density per link, but UXsim's backward wave speed is 1/(tau*kappa) with tau = "
        f"reaction_time/lanes = {settings.reaction_time:g}/lanes s: "
        f"{1000.0 / (133.3 * settings.reaction_time):.1f} m/s at 133.3 veh/km/lane vs ours "
        "Q/(kj-kc) (~4-5 m/s); the capacity is imposed by capacity_out/capacity_in "
        "(UXsim's natural capacity is higher), applied per time step in whole platoons.",
        "Node model: ours is the general first-order node model with capacity-proportional "
        "priorities and FIFO diverges; UXsim picks merging platoons at random weighted by "
        "merge_priority (= capacity here), and nodes have no own capacity.",
        "Demand: ours is a uniform fluid inflow per 300-s interval; UXsim gets the same "
        f"cumulative curve rounded to whole platoons of {settings.deltan} vehicles (totals within "
        "deltan/2 per path), each platoon on its path via enforce_route.",
        "TTT: ours includes origin queues and counts unfinished vehicles up to the cut-off; "
        "UXsim's analyzer TTT counts completed trips only (ttt_all_vehicles adds the rest).",
        "DTA: ours is MSA on path ratios per 300-s interval (DUE: travel time, SO: approximate "
        "marginal cost, best iterate by TTT), deterministic; UXsim's SolverDUE / SolverDSO_D2D "
        "are stochastic day-to-day route swapping per platoon (swap_prob 0.05), first day "
        "routed by UXsim's DUO, so we report its last, last-quarter mean and best TTT.",
        "Timing: a UXsim loading rebuilds its World (Python wrapper: nodes, links, one "
        "addVehicle + enforce_route per platoon) before the C++ simulation; ours reuses the "
        "network built once. Both are single-threaded.",
    ]


def run(args: argparse.Namespace) -> dict[str, Any]:
    settings = UXsimSettings(deltan=args.ux_deltan, reaction_time=args.ux_reaction_time,
                             seed=args.seed)
    import uxsim

    report: dict[str, Any] = {"uxsim_version": uxsim.__version__,
                              "repeats": args.repeats, "loading": {}, "dta": {}}
    first = args.networks[0]  # the kernel is shared: only the first call in a process compiles
    report["ctm_first_call"] = {
        "network": first, "in_process_s": first_call_seconds(first, args.dt),
        "cold_compile_s": None if args.skip_cold_compile else cold_compile_seconds(first,
                                                                                   args.dt)}
    for name in args.networks:
        ours = ctm_loading(name, args.dt, args.repeats)
        ux = uxsim_loading(name, settings, args.repeats)
        report["loading"][name] = {
            "ours": ours, "uxsim": ux,
            "ratio_uxsim_over_ours": ux["total_median_s"] / ours["load_median_s"],
            "ratio_uxsim_simulate_only_over_ours": ux["simulate_median_s"]
            / ours["load_median_s"],
            "ttt_rel_diff_uxsim_all_vs_ours": rel_error(ux["ttt_all_vehicles"], ours["ttt"]),
        }
    ux_dta_networks = args.uxsim_dta_networks or args.networks
    for name in [*args.networks, "analytic-two-route"]:
        scenario = load_scenario(name)
        analytic = name == "analytic-two-route"
        vehicles = analytic_vehicles() if analytic else mean_vehicles(scenario)
        iterations = args.analytic_iterations if analytic else args.dta_iterations
        entry: dict[str, Any] = {"ours": ctm_dta(scenario, vehicles, iterations, args.dt)}
        if not args.skip_uxsim_dta and (analytic or name in ux_dta_networks):
            entry["uxsim"] = uxsim_dta(scenario, vehicles, settings, args.ux_dta_iterations)
        if analytic:
            entry["closed_form"] = {"so": ANALYTIC_TTT_SO, "ue": ANALYTIC_TTT_UE}
            entry["rel_error_ours_so"] = rel_error(entry["ours"]["so"]["ttt"], ANALYTIC_TTT_SO)
            entry["rel_error_ours_due"] = rel_error(entry["ours"]["due"]["ttt"], ANALYTIC_TTT_UE)
            if "uxsim" in entry:
                ux = entry["uxsim"]
                entry["rel_error_uxsim_dso_best"] = rel_error(ux["dso"]["ttt_best"],
                                                              ANALYTIC_TTT_SO)
                entry["rel_error_uxsim_dso_last_quarter"] = rel_error(
                    ux["dso"]["ttt_mean_last_quarter"], ANALYTIC_TTT_SO)
                entry["rel_error_uxsim_due_last_quarter"] = rel_error(
                    ux["due"]["ttt_mean_last_quarter"], ANALYTIC_TTT_UE)
        report["dta"][name] = entry
    report["target_ratio"] = 3.0
    report["caveats"] = caveats(settings)
    return report


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    if args.first_call_probe:
        print(json.dumps({"first_call_s": first_call_seconds(args.first_call_probe, args.dt)}))
        return
    started = time.perf_counter()
    report = run(args)
    report["wall_s"] = time.perf_counter() - started
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
