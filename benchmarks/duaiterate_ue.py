"""External cross-check: dynamic user equilibrium on ``two-route`` with SUMO's ``duaIterate.py``.

Procedure:

1. The scenario (default ``two-route``) is resolved by :mod:`transrl_sumo.scenario`, which builds
   the net file; the deterministic *mean* demand is turned into vehicles exactly as the
   simulator does: per interval t, ``n_t = round(C_t) - round(C_{t-1})`` with
   ``C_t = sum_{s<=t} q_s * interval / 3600``, vehicle i of interval t departs at
   ``t*interval + floor(i*interval/n_t)``. The counts are cross-checked against
   :func:`transrl_sumo.demand.realise_demand`.
2. Before running anything, all loop-free edge paths origin -> destination of the net are
   enumerated with sumolib; the script refuses to run unless they are exactly the scenario's
   paths (on ``two-route``: two), so free route choice by duarouter is the same as choice among
   the scenario's paths.
3. One ``<trip from=origin to=dest depart=.. departLane="best" departSpeed="max"/>`` per vehicle
   is written and ``duaIterate.py`` runs in a temporary directory:
   ``-n NET -t trips.xml -l ITER -e horizon+clearance -a interval --time-to-teleport=-1``
   (Gawron route choice with the tool's defaults, fixed random seed), passing
   ``sumo--step-length 1 sumo--seed S sumo--duration-log.statistics true
   sumo--statistic-output stat.xml`` to sumo (written per iteration as ``NNN/stat.xml``).
   Edge travel times are aggregated per ``interval`` (300 s) for the router.
4. Per iteration: TTT = ``totalTravelTime + totalDepartDelay`` of ``vehicleTripStatistics``
   (i.e. including insertion delay). For the final iteration also the route-1 share per
   departure interval (from the route file that iteration simulated), the mean experienced
   trip time per route and interval (tripinfo ``duration + departDelay``) and a relative UE
   gap (see :func:`route_summary`).

Prints one JSON object.

    python benchmarks/duaiterate_ue.py [--iterations 30] [--seed 0] [--mesosim] [--keep DIR]
"""

from __future__ import annotations

import argparse
import gzip
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import sumolib

from transrl_sumo.demand import realise_demand
from transrl_sumo.scenario import resolve_scenario
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.sumo_home import sumo_home

Path_ = tuple[str, ...]


def vehicle_counts(demand: tuple[float, ...], interval: int) -> list[int]:
    """Cumulative rounding (Python ``round``) of expected vehicles per interval."""
    counts: list[int] = []
    cumulative, previous = 0.0, 0
    for rate in demand:
        cumulative += rate * interval / 3600.0
        rounded = round(cumulative)
        counts.append(rounded - previous)
        previous = rounded
    return counts


def departures(counts: list[int], interval: int) -> list[tuple[int, int, int]]:
    """(depart second, interval index, index within interval) of every vehicle, in time order."""
    return [(t * interval + (i * interval) // n, t, i)
            for t, n in enumerate(counts) for i in range(n)]


def all_simple_paths(net_file: Path, origin: str, destination: str) -> set[Path_]:
    """Every loop-free edge sequence from ``origin`` to ``destination`` (depth-first)."""
    net = sumolib.net.readNet(str(net_file))
    found: set[Path_] = set()
    stack: list[Path_] = [(origin,)]
    while stack:
        path = stack.pop()
        if path[-1] == destination:
            found.add(path)
            continue
        for successor in net.getEdge(path[-1]).getOutgoing():
            sid = successor.getID()
            if sid not in path:
                stack.append(path + (sid,))
    return found


def write_trips(path: Path, origin: str, destination: str,
                schedule: list[tuple[int, int, int]]) -> None:
    """One trip per vehicle, ids ``v_<interval>_<index>``."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<routes>"]
    for depart, t, i in schedule:
        lines.append(f'    <trip id="v_{t:02d}_{i:03d}" from="{origin}" to="{destination}" '
                     f'depart="{depart}" departLane="best" departSpeed="max"/>')
    lines.append("</routes>")
    path.write_text("\n".join(lines) + "\n")


def run_dua(workdir: Path, net_file: Path, trips: Path, iterations: int, end: int,
            aggregation: int, seed: int, mesosim: bool) -> None:
    """Run duaIterate.py in ``workdir`` (iterations 0 .. iterations-1)."""
    home = sumo_home()
    # "--time-to-teleport=-1": a bare "-1" is taken as an option (duaIterate has -7)
    cmd = [sys.executable, str(home / "tools" / "assign" / "duaIterate.py"),
           "-n", str(net_file), "-t", str(trips), "-l", str(iterations), "-e", str(end),
           "-a", str(aggregation), "--time-to-teleport=-1"]
    if mesosim:
        cmd.append("--mesosim")
    cmd += ["sumo--step-length", "1", "sumo--seed", str(seed),
            "sumo--duration-log.statistics", "true", "sumo--statistic-output", "stat.xml"]
    env = dict(os.environ, SUMO_HOME=str(home))
    done = subprocess.run(cmd, cwd=workdir, env=env, stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"duaIterate failed ({done.returncode}): {done.stderr[-2000:]}")


def read_statistics(stat_file: Path) -> dict[str, dict[str, float]]:
    """``vehicles``, ``teleports`` and ``vehicleTripStatistics`` of a statistic-output file."""
    root = ET.parse(stat_file).getroot()
    return {tag: {k: float(v) for k, v in root.find(tag).attrib.items()}
            for tag in ("vehicles", "teleports", "vehicleTripStatistics")}


def ttt_veh_s(stats: dict[str, dict[str, float]]) -> float:
    """Total travel time including insertion delay."""
    trip = stats["vehicleTripStatistics"]
    return trip["totalTravelTime"] + trip["totalDepartDelay"]


def vehicle_routes(route_file: Path, paths: tuple[Path_, ...]) -> dict[str, int]:
    """Vehicle id -> path index (0-based; -1 for a route not among ``paths``)."""
    opener = gzip.open if route_file.suffix == ".gz" else open
    with opener(route_file, "rb") as f:
        root = ET.parse(f).getroot()
    routes: dict[str, int] = {}
    for vehicle in root.iter("vehicle"):
        edges = tuple(vehicle.find("route").get("edges").split())
        routes[vehicle.get("id")] = paths.index(edges) if edges in paths else -1
    return routes


def trip_times(tripinfo_file: Path) -> dict[str, float]:
    """Vehicle id -> travel time including insertion delay (duration + departDelay)."""
    root = ET.parse(tripinfo_file).getroot()
    return {t.get("id"): float(t.get("duration")) + float(t.get("departDelay"))
            for t in root.iter("tripinfo")}


def interval_of(vehicle_id: str) -> int:
    """Departure interval encoded in the id ``v_<interval>_<index>``."""
    return int(vehicle_id.split("_")[1])


def route_summary(routes: dict[str, int], times: dict[str, float], n_paths: int,
                  intervals: int) -> dict:
    """Route-1 share and mean experienced time per route and interval; a UE gap.

    The gap is sum over vehicles of (own time - the best route's mean time of its interval)
    over the total time, using only intervals in which every path was used; 0 at an exact UE.
    """
    count = np.zeros((intervals, n_paths))
    time_sum = np.zeros((intervals, n_paths))
    for vid, path in routes.items():
        if path < 0:
            raise RuntimeError(f"vehicle {vid} took a route outside the scenario paths")
        count[interval_of(vid), path] += 1
        time_sum[interval_of(vid), path] += times[vid]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = time_sum / count
    both = (count > 0).all(axis=1)
    excess = (time_sum - count * np.nanmin(mean, axis=1, keepdims=True))[both].sum()
    return {
        "route1_share_per_interval": [round(float(x), 4) for x in count[:, 0] / count.sum(1)],
        "route_counts_per_interval": count.astype(int).T.tolist(),
        "mean_trip_time_s_per_interval": [[None if math.isnan(x) else round(float(x), 1)
                                           for x in row] for row in mean.T],
        "ue_relative_gap": round(float(excess / sum(times.values())), 4),
    }


def iteration_route_file(workdir: Path, step: int) -> Path:
    """The route file simulated in iteration ``step``."""
    matches = sorted((workdir / f"{step:03d}").glob(f"trips_{step:03d}.rou.xml*"))
    if not matches:
        raise FileNotFoundError(f"no route file of iteration {step} in {workdir}")
    return matches[0]


def run(scenario: Scenario, iterations: int, seed: int, mesosim: bool,
        keep: Path | None) -> dict:
    """Build the demand, run duaIterate and collect the results."""
    od = scenario.ods[0]
    interval, intervals = scenario.timing.interval, scenario.timing.intervals
    counts = vehicle_counts(od.demand, interval)
    reference = realise_demand(scenario, 0.0, None).counts[0].tolist()
    if counts != reference:
        raise RuntimeError(f"demand mismatch: {counts} vs realise_demand {reference}")
    net_file = Path(scenario.network.net_file)
    paths = tuple(tuple(p) for p in od.paths)
    simple = all_simple_paths(net_file, od.origin, od.destination)
    if simple != set(paths):
        raise RuntimeError(f"net has paths {sorted(simple)} != scenario paths {paths}")

    workdir = Path(tempfile.mkdtemp(prefix="dua_"))
    try:
        trips = workdir / "trips.xml"
        write_trips(trips, od.origin, od.destination, departures(counts, interval))
        start = time.perf_counter()
        run_dua(workdir, net_file, trips, iterations,
                end=interval * intervals + scenario.timing.clearance,
                aggregation=interval, seed=seed, mesosim=mesosim)
        seconds = time.perf_counter() - start
        per_iteration = [read_statistics(workdir / f"{s:03d}" / "stat.xml")
                         for s in range(iterations)]
        last = iterations - 1
        routes = vehicle_routes(iteration_route_file(workdir, last), paths)
        times = trip_times(workdir / f"{last:03d}" / f"tripinfo_{last:03d}.xml")
    finally:
        if keep is not None:
            shutil.copytree(workdir, keep, dirs_exist_ok=True)
        shutil.rmtree(workdir, ignore_errors=True)

    ttts = [ttt_veh_s(s) for s in per_iteration]
    final = per_iteration[-1]
    return {
        "scenario": scenario.name,
        "ttt_veh_s": round(ttts[-1], 2),
        "ttt_veh_h": round(ttts[-1] / 3600.0, 3),
        **route_summary(routes, times, len(paths), intervals),
        "route1_share_overall": round(sum(p == 0 for p in routes.values()) / len(routes), 4),
        "vehicles_per_interval": counts,
        "iterations": iterations,
        "seconds": round(seconds, 1),
        "seconds_per_iteration": round(seconds / iterations, 2),
        "ttt_veh_h_per_iteration": [round(x / 3600.0, 3) for x in ttts],
        "ttt_veh_h_last3": [round(x / 3600.0, 3) for x in ttts[-3:]],
        "final_statistics": final,
        "sumo_seed": seed,
        "mesosim": mesosim,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="two-route")
    parser.add_argument("--iterations", type=int, default=30, help="DUA iterations (>= 1)")
    parser.add_argument("--seed", type=int, default=0, help="sumo --seed in every iteration")
    parser.add_argument("--mesosim", action="store_true", help="mesoscopic simulation")
    parser.add_argument("--keep", type=Path, default=None, help="copy the work dir here")
    args = parser.parse_args()
    if args.iterations < 1:
        parser.error("--iterations must be >= 1")
    result = run(resolve_scenario(args.scenario), args.iterations, args.seed,
                 args.mesosim, args.keep)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
