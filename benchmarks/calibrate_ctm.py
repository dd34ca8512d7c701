"""Calibrate the CTM's per-lane capacity (and check its free-flow speed) against SUMO.

The CTM's triangular fundamental diagram needs a per-lane capacity per road type (speed-limit
class of :data:`transrl_sumo.ctm.fundamental.ROAD_TYPE_DEFAULTS`). What matters for the CTM's
bottlenecks is the *queue discharge flow*: the flow of a lane downstream of a standing queue.
For every representative speed limit (default: motorway 30 and 29 m/s, arterial 20 and 15 m/s,
local 13.9 and 10 m/s) and every seed, tiny straight networks are built with netconvert in a
temporary directory and run with the ``sumo`` binary, with the project's vehicles and options:
SUMO's default passenger car (Krauss, tau 1 s, sigma 0.5, length 5 m, minGap 2.5 m, default
speedFactor distribution), ``--step-length 1``, ``--time-to-teleport -1``, vehicles inserted
with ``departLane="best" departSpeed="max"`` from a deterministic flow. Four experiments:

``lane_drop`` -> the recommended capacity
    A 2-lane approach of 1500 m, a zipper node (as in the networks' lane drops), then a 1-lane
    bottleneck of 1000 m at the same speed, loaded with 3600 veh/h (far above capacity). The
    queue stands pinned at the merge; an E1 loop 500 m into the bottleneck counts the discharge
    from ``--warmup`` to the end. E1 loops 100 m and 1000 m upstream of the merge confirm that
    the queue stands there all along (mean speed below 60 % of the limit: ``queue_held``). The
    same with 3 -> 2 lanes (5400 veh/h; as the corridor's 6_8) is ``lane_drop_3to2``, per lane.
``jam_outflow`` -> single lane, no merge
    A 1-lane road: 3000 m, a signal red for the first ``--red`` s and then green for good,
    1000 m; 3600 veh/h. The queue built during red discharges after green. A vehicle counts as
    queued if it stood (tripinfo ``waitingCount > 0``); the outflow is the number of vehicles
    passing an instant loop 200 m past the signal between the 11th and the last queued vehicle
    (start-up excluded), over that time. The entry loop (100 m) during red gives the
    ``insertion_capacity``: the most a 1-lane origin edge can feed with ``departSpeed="max"``.
``free_flow_capacity``
    A 1-lane road of 3000 m whose demand steps up by 100 veh/h every 150 s from 1500 veh/h. The
    largest 5-min flow at an E1 loop at 2800 m is the highest flow sustained before breakdown
    (which starts at the insertion point itself once the demand exceeds what SUMO can insert
    at ``departSpeed="max"``; on slow roads that limit, not the road, sets the value).
``free_flow_speed``
    A 2-lane road of 3000 m (overtaking possible) under 480 veh/h: mean travel time (tripinfo
    ``duration``) over ``routeLength / speed limit``; also that ratio per vehicle relative to its
    own desired speed (speed limit x speedFactor), i.e. the dawdling loss alone, and the mean
    speedFactor drawn.

Every number is the mean over the seeds (``--seeds``) with the per-seed values kept next to it.
Flows are veh/h/lane. The recommended capacity per road type is the mean lane-drop discharge over
the type's speed limits, rounded to 10 veh/h. Prints one JSON object.

    python benchmarks/calibrate_ctm.py [--speeds 30 29 20 15 13.9 10] [--seeds 1 2 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time
import xml.etree.ElementTree as ET
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from transrl_sumo.ctm.fundamental import ROAD_TYPE_DEFAULTS, road_type
from transrl_sumo.sumo_home import sumo_binary

#: Options every SUMO run gets (the project's vehicles and run options).
SUMO_OPTIONS: tuple[str, ...] = ("--step-length", "1", "--time-to-teleport", "-1",
                                 "--no-step-log", "true", "--no-warnings", "true",
                                 "--duration-log.disable", "true")
NETCONVERT_OPTIONS: tuple[str, ...] = ("--no-turnarounds", "true", "--no-warnings", "true")
PERIOD = 60  # s, E1 aggregation interval
START_UP = 10  # queued vehicles discarded at the head of the jam-outflow queue
RAMP = (1500.0, 100.0, 150)  # free-flow capacity: first demand veh/h, step veh/h, step s
EXPERIMENTS = ("lane_drop", "lane_drop_3to2", "jam_outflow", "free_flow_capacity",
               "free_flow_speed")


@dataclass(frozen=True)
class Edge:
    """A straight edge between consecutive nodes."""

    id: str
    length: float
    lanes: int


@dataclass(frozen=True)
class Run:
    """One SUMO run: what to build, load and record."""

    experiment: str
    speed: float
    seed: int
    edges: tuple[Edge, ...]
    demand: tuple[tuple[int, int, float], ...]  # (begin s, end s, veh/h) flows
    end: int
    loops: tuple[tuple[str, str, float], ...]  # E1 (name, edge, pos) on every lane of the edge
    inner_node: str = "priority"  # type of the node between the first two edges
    red: int = 0  # s of red at that node before permanent green (inner_node traffic_light)
    instant_loop: tuple[str, float] | None = None  # (edge, pos) of an instant loop on lane 0
    tripinfo: bool = False


# --------------------------------------------------------------------------- simulation


def write_network(directory: Path, run: Run) -> Path:
    """Plain-XML nodes and edges on a straight line, converted with netconvert."""
    x, nodes = 0.0, ['<node id="n0" x="0" y="0" type="priority"/>']
    for i, edge in enumerate(run.edges, start=1):
        x += edge.length
        kind = run.inner_node if i == 1 and len(run.edges) > 1 else "priority"
        nodes.append(f'<node id="n{i}" x="{x}" y="0" type="{kind}"/>')
    edges = [f'<edge id="{e.id}" from="n{i}" to="n{i + 1}" numLanes="{e.lanes}" '
             f'speed="{run.speed}"/>' for i, e in enumerate(run.edges)]
    (directory / "net.nod.xml").write_text("<nodes>\n" + "\n".join(nodes) + "\n</nodes>\n")
    (directory / "net.edg.xml").write_text("<edges>\n" + "\n".join(edges) + "\n</edges>\n")
    net = directory / "net.net.xml"
    subprocess.run([sumo_binary("netconvert"), "--node-files", str(directory / "net.nod.xml"),
                    "--edge-files", str(directory / "net.edg.xml"), "--output-file", str(net),
                    *NETCONVERT_OPTIONS], check=True, capture_output=True, text=True)
    return net


def write_routes(directory: Path, run: Run) -> Path:
    """Deterministic flows over all edges, inserted as the project inserts vehicles."""
    flows = [f'  <flow id="f{i}" route="r" begin="{b}" end="{e}" vehsPerHour="{q}" '
             'departLane="best" departSpeed="max"/>' for i, (b, e, q) in enumerate(run.demand)]
    path = directory / "routes.rou.xml"
    path.write_text(f'<routes>\n  <route id="r" edges="{" ".join(e.id for e in run.edges)}"/>\n'
                    + "\n".join(flows) + "\n</routes>\n")
    return path


def write_additional(directory: Path, run: Run) -> Path:
    """E1 loops, the instant loop and the red-then-green signal program, as needed."""
    lanes = {e.id: e.lanes for e in run.edges}
    lines = [f'  <inductionLoop id="{name}_{lane}" lane="{edge}_{lane}" pos="{pos}" '
             f'period="{PERIOD}" file="e1.xml"/>'
             for name, edge, pos in run.loops for lane in range(lanes[edge])]
    if run.instant_loop:
        edge, pos = run.instant_loop
        lines.append(f'  <instantInductionLoop id="inst" lane="{edge}_0" pos="{pos}" '
                     'file="instant.xml"/>')
    if run.red:
        lines.append('  <tlLogic id="n1" type="static" programID="calib" offset="0">\n'
                     f'    <phase duration="{run.red}" state="r"/>\n'
                     f'    <phase duration="{10 * run.end}" state="G"/>\n  </tlLogic>')
    path = directory / "det.add.xml"
    path.write_text("<additional>\n" + "\n".join(lines) + "\n</additional>\n")
    return path


def simulate(run: Run) -> dict:
    """Build and run one case; returns the parsed E1, instant-loop and tripinfo records."""
    with tempfile.TemporaryDirectory(prefix="calib_ctm_") as tmp:
        directory = Path(tmp)
        command = [sumo_binary("sumo"), "--net-file", str(write_network(directory, run)),
                   "--route-files", str(write_routes(directory, run)),
                   "--additional-files", str(write_additional(directory, run)),
                   "--begin", "0", "--end", str(run.end), "--seed", str(run.seed), *SUMO_OPTIONS]
        if run.tripinfo:
            command += ["--tripinfo-output", "trips.xml"]
        subprocess.run(command, check=True, capture_output=True, text=True, cwd=directory)
        return {"e1": parse_e1(directory / "e1.xml") if run.loops else {},
                "instant": parse_instant(directory / "instant.xml") if run.instant_loop else [],
                "trips": parse_trips(directory / "trips.xml") if run.tripinfo else []}


# --------------------------------------------------------------------------- parsing


def parse_e1(path: Path) -> dict[str, list[tuple[float, int, float]]]:
    """Loop name -> [(interval begin, vehicles summed over lanes, mean speed)] by begin.

    The speed is the count-weighted mean over lanes, -1 when no vehicle passed.
    """
    cells: dict[str, dict[float, list[tuple[int, float]]]] = {}
    for interval in ET.parse(path).getroot().iter("interval"):
        name = interval.get("id").rsplit("_", 1)[0]
        cells.setdefault(name, {}).setdefault(float(interval.get("begin")), []).append(
            (int(interval.get("nVehContrib")), float(interval.get("speed"))))
    out: dict[str, list[tuple[float, int, float]]] = {}
    for name, by_begin in cells.items():
        out[name] = []
        for begin in sorted(by_begin):
            count = sum(n for n, _ in by_begin[begin])
            speed = sum(n * v for n, v in by_begin[begin]) / count if count else -1.0
            out[name].append((begin, count, speed))
    return out


def parse_instant(path: Path) -> list[tuple[float, str]]:
    """(time, vehicle id) of every vehicle entering the instant loop, by time."""
    return sorted((float(e.get("time")), e.get("vehID"))
                  for e in ET.parse(path).getroot().iter("instantOut") if e.get("state") == "enter")


def parse_trips(path: Path) -> dict[str, dict[str, float]]:
    keys = ("depart", "duration", "routeLength", "speedFactor", "waitingCount")
    return {trip.get("id"): {key: float(trip.get(key)) for key in keys}
            for trip in ET.parse(path).getroot().iter("tripinfo")}


def window(rows: list[tuple[float, int, float]], start: float, stop: float
           ) -> tuple[float, float]:
    """(flow veh/h, count-weighted mean speed) over the intervals with start <= begin < stop."""
    chosen = [(n, v) for begin, n, v in rows if start <= begin < stop]
    count = sum(n for n, _ in chosen)
    hours = len(chosen) * PERIOD / 3600
    speed = sum(n * v for n, v in chosen) / count if count else -1.0
    return (count / hours if hours else float("nan")), speed


# --------------------------------------------------------------------------- experiments


def lane_drop_run(speed: float, seed: int, end: int, up: int = 2, down: int = 1) -> Run:
    experiment = "lane_drop" if (up, down) == (2, 1) else f"lane_drop_{up}to{down}"
    return Run(experiment, speed, seed, (Edge("up", 1500, up), Edge("bn", 1000, down)),
               ((0, end, 1800.0 * up),), end,
               (("down", "bn", 500), ("q100", "up", 1400), ("q1000", "up", 500)),
               inner_node="zipper")


def lane_drop_result(run: Run, sim: dict, warmup: int) -> dict:
    e1 = sim["e1"]
    flow = window(e1["down"], warmup, run.end)[0] / run.edges[1].lanes
    speeds = [window(e1[name], warmup, run.end)[1] for name in ("q100", "q1000")]
    return {"discharge": flow, "queue_speeds": speeds,
            "queue_held": max(speeds) < 0.6 * run.speed}


def jam_outflow_run(speed: float, seed: int, red: int, end: int) -> Run:
    return Run("jam_outflow", speed, seed, (Edge("up", 3000, 1), Edge("down", 1000, 1)),
               ((0, end, 3600.0),), end, (("entry", "up", 100),), inner_node="traffic_light",
               red=red, instant_loop=("down", 200), tripinfo=True)


def jam_outflow_result(run: Run, sim: dict) -> dict:
    trips, passes = sim["trips"], sim["instant"]
    queued = [t for t, veh in passes if veh in trips and trips[veh]["waitingCount"] > 0]
    first, last = queued[START_UP], min(queued[-1], run.end - 2 * PERIOD)
    count = sum(1 for t, _ in passes if first < t <= last)
    entry, _ = window(sim["e1"]["entry"], PERIOD, run.red)
    return {"outflow": count / (last - first) * 3600, "queued": len(queued),
            "window_s": [first, last], "insertion_capacity": entry}


def free_flow_capacity_run(speed: float, seed: int, end: int) -> Run:
    first, step, seconds = RAMP
    demand = tuple((i * seconds, (i + 1) * seconds, first + i * step)
                   for i in range(end // seconds))
    return Run("free_flow_capacity", speed, seed, (Edge("road", 3000, 1),), demand, end,
               (("far", "road", 2800),))


def free_flow_capacity_result(run: Run, sim: dict) -> dict:
    """Largest 5-min (sliding by 1 min) flow at 2800 m, and when its window began."""
    width = 300 // PERIOD
    counts = [n for _, n, _ in sim["e1"]["far"]]
    flows = [sum(counts[i:i + width]) * 3600 / 300 for i in range(len(counts) - width + 1)]
    best = max(range(len(flows)), key=flows.__getitem__)
    return {"capacity": flows[best], "at_s": best * PERIOD}


def free_flow_speed_run(speed: float, seed: int, end: int) -> Run:
    return Run("free_flow_speed", speed, seed, (Edge("road", 3000, 2),), ((0, end, 480.0),),
               end, (), tripinfo=True)


def free_flow_speed_result(run: Run, sim: dict) -> dict:
    trips = [t for t in sim["trips"].values() if PERIOD <= t["depart"] <= run.end - 300]
    ratios = [t["duration"] / (t["routeLength"] / run.speed) for t in trips]
    return {"travel_time_ratio": statistics.fmean(ratios),
            "dawdle_ratio": statistics.fmean(r * t["speedFactor"]
                                             for r, t in zip(ratios, trips, strict=True)),
            "speed_factor": statistics.fmean(t["speedFactor"] for t in trips),
            "vehicles": len(trips)}


# --------------------------------------------------------------------------- summary


def mean(values: list[float], digits: int = 1) -> float:
    return round(statistics.fmean(values), digits)


def summarize_speed(speed: float, results: dict[str, list[dict]]) -> dict:
    """Means over seeds for one speed limit; ``results`` maps experiment -> per-seed dicts."""
    drop, jam = results["lane_drop"], results["jam_outflow"]
    ffc, ffs = results["free_flow_capacity"], results["free_flow_speed"]
    insertion = mean([r["insertion_capacity"] for r in jam])
    capacity = mean([r["capacity"] for r in ffc])
    return {
        "road_type": road_type(speed).name,
        "lane_drop_discharge": mean([r["discharge"] for r in drop]),
        "lane_drop_per_seed": [round(r["discharge"], 1) for r in drop],
        "lane_drop_queue_held": all(r["queue_held"] for r in drop),
        "lane_drop_queue_speed_100m_1000m": [mean([r["queue_speeds"][i] for r in drop])
                                             for i in (0, 1)],
        "lane_drop_3to2_discharge": mean([r["discharge"] for r in results["lane_drop_3to2"]]),
        "lane_drop_3to2_queue_held": all(r["queue_held"] for r in results["lane_drop_3to2"]),
        "lane_drop_3to2_queue_speed_100m_1000m": [
            mean([r["queue_speeds"][i] for r in results["lane_drop_3to2"]]) for i in (0, 1)],
        "jam_outflow": mean([r["outflow"] for r in jam]),
        "jam_outflow_per_seed": [round(r["outflow"], 1) for r in jam],
        "jam_outflow_queued_vehicles": [r["queued"] for r in jam],
        "insertion_capacity": insertion,
        "free_flow_capacity": capacity,
        "free_flow_capacity_per_seed": [round(r["capacity"], 1) for r in ffc],
        "free_flow_capacity_window_start_s": [r["at_s"] for r in ffc],
        "travel_time_ratio": mean([r["travel_time_ratio"] for r in ffs], 4),
        "dawdle_ratio": mean([r["dawdle_ratio"] for r in ffs], 4),
        "speed_factor_mean": mean([r["speed_factor"] for r in ffs], 4),
        "free_flow_vehicles": sum(r["vehicles"] for r in ffs),
    }


def recommend(per_speed: dict[str, dict]) -> dict[str, dict]:
    """Per road type: the lane-drop discharge (rounded to 10) and the other means."""
    by_type: dict[str, list[dict]] = {}
    for row in per_speed.values():
        by_type.setdefault(row["road_type"], []).append(row)
    current = {d.name: d.capacity for d in ROAD_TYPE_DEFAULTS}
    keys = ("lane_drop_3to2_discharge", "jam_outflow", "insertion_capacity",
            "free_flow_capacity")
    return {name: {"capacity": round(statistics.fmean(r["lane_drop_discharge"] for r in rows), -1),
                   "current_default": current[name],
                   **{k: round(statistics.fmean(r[k] for r in rows), -1) for k in keys},
                   "travel_time_ratio": mean([r["travel_time_ratio"] for r in rows], 3)}
            for name, rows in by_type.items()}


def jobs_for(args: argparse.Namespace) -> list[Run]:
    runs = []
    for speed in args.speeds:
        for seed in args.seeds:
            runs += [lane_drop_run(speed, seed, args.duration),
                     lane_drop_run(speed, seed, args.duration, up=3, down=2),
                     jam_outflow_run(speed, seed, args.red, args.duration),
                     free_flow_capacity_run(speed, seed, args.duration),
                     free_flow_speed_run(speed, seed, args.duration)]
    return runs


def calibrate(args: argparse.Namespace) -> dict:
    started = time.perf_counter()
    runs = jobs_for(args)
    with ThreadPoolExecutor(max_workers=args.workers) as pool:
        sims = list(pool.map(simulate, runs))
    results = {s: {e: [] for e in EXPERIMENTS} for s in args.speeds}
    for run, sim in zip(runs, sims, strict=True):
        if run.experiment.startswith("lane_drop"):
            row = lane_drop_result(run, sim, args.warmup)
        elif run.experiment == "jam_outflow":
            row = jam_outflow_result(run, sim)
        elif run.experiment == "free_flow_capacity":
            row = free_flow_capacity_result(run, sim)
        else:
            row = free_flow_speed_result(run, sim)
        results[run.speed][run.experiment].append(row)
    per_speed = {f"{s:g}": summarize_speed(s, results[s]) for s in args.speeds}
    return {"setup": {"sumo_options": list(SUMO_OPTIONS), "duration_s": args.duration,
                      "warmup_s": args.warmup, "red_s": args.red, "seeds": args.seeds,
                      "runs": len(runs), "wall_s": round(time.perf_counter() - started, 1),
                      "unit": "veh/h/lane"},
            "per_speed": per_speed,
            "recommended": recommend(per_speed)}


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--speeds", type=float, nargs="+",
                        default=[30.0, 29.0, 20.0, 15.0, 13.9, 10.0], help="speed limits, m/s")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--duration", type=int, default=1800, help="simulated s per run")
    parser.add_argument("--warmup", type=int, default=600,
                        help="s discarded before the lane-drop window")
    parser.add_argument("--red", type=int, default=600, help="red s of the jam-outflow signal")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    return parser.parse_args()


def main() -> None:
    print(json.dumps(calibrate(parse_args()), indent=2))


if __name__ == "__main__":
    main()
