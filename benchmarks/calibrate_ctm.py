"""Calibrate the CTM's per-lane capacity (and check its free-flow speed) against SUMO.

The CTM's triangular fundamental diagram needs, per road type (speed limit class of
:data:`transrl_sumo.ctm.fundamental.ROAD_TYPE_DEFAULTS`), a per-lane capacity. What matters for
the CTM's bottlenecks is the *queue discharge flow*: the flow of a lane downstream of a standing
queue. For every representative speed limit (default: motorway 30 and 29 m/s, arterial 20 and
15 m/s, local 13.9 and 10 m/s) and every seed, tiny straight networks are built with netconvert
in a temporary directory and run with the ``sumo`` binary, with the project's vehicles and
options: SUMO's default passenger car (Krauss, tau 1 s, sigma 0.5, length 5 m, minGap 2.5 m,
default speedFactor distribution), ``--step-length 1``, ``--time-to-teleport -1``, vehicles
inserted with ``departLane="best" departSpeed="max"``. Four experiments:

``lane_drop`` (the recommended capacity)
    A 2-lane approach of 1500 m, a zipper node (as the networks' lane drops), then a 1-lane
    bottleneck of 1000 m at the same speed, loaded with 3600 veh/h (far above capacity). The
    queue stands pinned at the merge; an E1 loop 500 m into the bottleneck counts the
    discharge over a steady window (after the queue has formed until the end). Two upstream E1
    loops (100 m and 1000 m before the merge) confirm the queue is there through the window.
``jam_outflow`` (single-lane check, no merge)
    A 1-lane road of 3000 m + 1000 m with a traffic light at 3000 m, red for the first
    ``--red`` s and green afterwards, loaded with 3600 veh/h. After green, the jam's front
    travels upstream and the lane downstream carries the jam's outflow. An E1 loop 200 m past
    the light counts it from green + 120 s until the jam front reaches the entry (window end
    chosen from the upstream loop at 1000 m: the last interval with speed below half the limit).
``free_flow_capacity``
    A 1-lane road of 3000 m under demands from ``--ff-demands`` veh/h. A demand is sustained if
    the E1 loop at 2800 m sees a flow >= 97 % of the flow at 300 m and a mean speed >= 80 % of
    the limit over the window; the free-flow capacity is the largest flow at 2800 m among the
    sustained demands (an upper bound given by SUMO's insertion at ``departSpeed="max"``).
``free_flow_speed``
    The same road under 300 veh/h: mean travel time (tripinfo ``duration``) over
    ``routeLength / speed limit``, and the mean of the vehicles' speed factors.

Every number is the mean over the seeds (``--seeds``), the per-seed values are kept next to it.
Flows are veh/h/lane. The recommended capacity per road type is the mean lane-drop discharge
over the type's speed limits, rounded to 10 veh/h. Prints one JSON object.

    python benchmarks/calibrate_ctm.py [--speeds 30 29 20 15 13.9 10] [--seeds 1 2 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import tempfile
import xml.etree.ElementTree as ET
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from transrl_sumo.ctm.fundamental import road_type
from transrl_sumo.sumo_home import sumo_binary

#: Options every SUMO run gets (the project's vehicles and run options).
SUMO_OPTIONS: tuple[str, ...] = ("--step-length", "1", "--time-to-teleport", "-1",
                                 "--no-step-log", "true", "--no-warnings", "true",
                                 "--duration-log.disable", "true")
NETCONVERT_OPTIONS: tuple[str, ...] = ("--no-turnarounds", "true", "--no-warnings", "true")
PERIOD = 60  # s, E1 aggregation interval


@dataclass(frozen=True)
class Edge:
    """A straight edge between consecutive nodes."""

    id: str
    length: float
    lanes: int


@dataclass(frozen=True)
class Run:
    """One SUMO run: what to build, load and measure."""

    key: str
    speed: float
    seed: int
    edges: tuple[Edge, ...]
    middle_node_type: str
    demand: float  # veh/h
    end: int
    detectors: tuple[tuple[str, str, float], ...]  # (id, edge id, position) on every lane
    red: int = 0  # s of red at the first inner node (needs middle_node_type traffic_light)
    tripinfo: bool = False


# --------------------------------------------------------------------------- building


def write_network(directory: Path, run: Run) -> Path:
    """Plain-XML nodes and edges on a straight line, converted with netconvert."""
    x, nodes = 0.0, ['<node id="n0" x="0" y="0" type="priority"/>']
    for i, edge in enumerate(run.edges, start=1):
        x += edge.length
        kind = run.middle_node_type if i == 1 and len(run.edges) > 1 else "priority"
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
    """One flow over all edges, deterministic headway 3600 / demand."""
    route = " ".join(e.id for e in run.edges)
    path = directory / "routes.rou.xml"
    path.write_text(
        "<routes>\n"
        f'  <route id="r" edges="{route}"/>\n'
        f'  <flow id="f" route="r" begin="0" end="{run.end}" vehsPerHour="{run.demand}" '
        'departLane="best" departSpeed="max"/>\n'
        "</routes>\n")
    return path


def write_additional(directory: Path, run: Run) -> Path:
    """E1 loops on every lane of the detector edges, and the red-then-green signal if any."""
    lanes = {e.id: e.lanes for e in run.edges}
    lines = [f'  <inductionLoop id="{name}_{lane}" lane="{edge}_{lane}" pos="{pos}" '
             f'period="{PERIOD}" file="e1.xml"/>'
             for name, edge, pos in run.detectors for lane in range(lanes[edge])]
    if run.red:
        lines.append('  <tlLogic id="n1" type="static" programID="calib" offset="0">\n'
                     f'    <phase duration="{run.red}" state="r"/>\n'
                     f'    <phase duration="{10 * run.end}" state="G"/>\n'
                     '  </tlLogic>')
    path = directory / "det.add.xml"
    path.write_text("<additional>\n" + "\n".join(lines) + "\n</additional>\n")
    return path


def simulate(run: Run) -> dict:
    """Build, run and parse one run: E1 intervals per detector name, tripinfos if asked."""
    with tempfile.TemporaryDirectory(prefix="calib_ctm_") as tmp:
        directory = Path(tmp)
        net = write_network(directory, run)
        command = [sumo_binary("sumo"), "--net-file", str(net),
                   "--route-files", str(write_routes(directory, run)),
                   "--additional-files", str(write_additional(directory, run)),
                   "--begin", "0", "--end", str(run.end), "--seed", str(run.seed), *SUMO_OPTIONS]
        if run.tripinfo:
            command += ["--tripinfo-output", str(directory / "trips.xml")]
        subprocess.run(command, check=True, capture_output=True, text=True, cwd=directory)
        return {"e1": parse_e1(directory / "e1.xml"),
                "trips": parse_trips(directory / "trips.xml") if run.tripinfo else []}


# --------------------------------------------------------------------------- parsing


def parse_e1(path: Path) -> dict[str, list[tuple[float, int, float]]]:
    """Detector name -> [(interval begin, vehicles summed over lanes, mean speed)] by begin.

    The speed is the count-weighted mean over lanes, -1 when no vehicle passed.
    """
    cells: dict[str, dict[float, list[tuple[int, float]]]] = {}
    for interval in ET.parse(path).getroot().iter("interval"):
        name = interval.get("id").rsplit("_", 1)[0]
        cells.setdefault(name, {}).setdefault(float(interval.get("begin")), []).append(
            (int(interval.get("nVehContrib")), float(interval.get("speed"))))
    out: dict[str, list[tuple[float, int, float]]] = {}
    for name, by_begin in cells.items():
        rows = []
        for begin in sorted(by_begin):
            count = sum(n for n, _ in by_begin[begin])
            speed = (sum(n * v for n, v in by_begin[begin]) / count) if count else -1.0
            rows.append((begin, count, speed))
        out[name] = rows
    return out


def parse_trips(path: Path) -> list[dict[str, float]]:
    return [{key: float(trip.get(key)) for key in ("depart", "duration", "routeLength",
                                                    "speedFactor")}
            for trip in ET.parse(path).getroot().iter("tripinfo")]


def window(rows: list[tuple[float, int, float]], start: float, stop: float
           ) -> tuple[float, float]:
    """(flow veh/h, count-weighted mean speed) over intervals with start <= begin < stop."""
    chosen = [(n, v) for begin, n, v in rows if start <= begin < stop]
    count = sum(n for n, _ in chosen)
    hours = len(chosen) * PERIOD / 3600
    speed = sum(n * v for n, v in chosen) / count if count else -1.0
    return (count / hours if hours else float("nan")), speed


# --------------------------------------------------------------------------- experiments


def lane_drop_run(speed: float, seed: int, end: int) -> Run:
    return Run("lane_drop", speed, seed, (Edge("up", 1500, 2), Edge("bn", 1000, 1)), "zipper",
               3600, end, (("down", "bn", 500), ("q100", "up", 1400), ("q1000", "up", 500)))


def lane_drop_result(run: Run, sim: dict, warmup: int) -> dict:
    e1 = sim["e1"]
    flow, _ = window(e1["down"], warmup, run.end)
    _, speed_near = window(e1["q100"], warmup, run.end)
    _, speed_far = window(e1["q1000"], warmup, run.end)
    return {"discharge": flow, "queue_speed_100m": speed_near, "queue_speed_1000m": speed_far,
            "queue_held": max(speed_near, speed_far) < 0.5 * run.speed}


def jam_outflow_run(speed: float, seed: int, red: int, end: int) -> Run:
    return Run("jam_outflow", speed, seed, (Edge("up", 3000, 1), Edge("down", 1000, 1)),
               "traffic_light", 3600, end, (("down", "down", 200), ("q1000", "up", 2000)), red=red)


def jam_outflow_result(run: Run, sim: dict) -> dict:
    e1 = sim["e1"]
    jammed = [begin for begin, n, v in e1["q1000"] if begin >= run.red and 0 <= v < 0.5 * run.speed]
    start = run.red + 2 * PERIOD
    stop = (max(jammed) + PERIOD) if jammed else start
    flow, _ = window(e1["down"], start, stop)
    return {"discharge": flow, "window_s": [start, stop]}


def free_flow_run(speed: float, seed: int, demand: float, end: int, trips: bool = False) -> Run:
    key = "free_flow_speed" if trips else "free_flow_capacity"
    return Run(key, speed, seed, (Edge("road", 3000, 1),), "priority", demand, end,
               (("near", "road", 300), ("far", "road", 2800)), tripinfo=trips)


def free_flow_capacity_result(run: Run, sim: dict, warmup: int) -> dict:
    near, _ = window(sim["e1"]["near"], warmup, run.end)
    far, speed = window(sim["e1"]["far"], warmup, run.end)
    return {"demand": run.demand, "flow": far, "speed": speed,
            "sustained": far >= 0.97 * near and speed >= 0.8 * run.speed}


def free_flow_speed_result(run: Run, sim: dict, warmup: int) -> dict:
    trips = [t for t in sim["trips"] if t["depart"] >= warmup]
    ratios = [t["duration"] / (t["routeLength"] / run.speed) for t in trips]
    return {"travel_time_ratio": statistics.fmean(ratios),
            "speed_factor": statistics.fmean(t["speedFactor"] for t in trips),
            "vehicles": len(trips)}


# --------------------------------------------------------------------------- summary


def mean_of(rows: list[dict], key: str) -> float:
    return round(statistics.fmean(r[key] for r in rows), 4 if key.endswith(("ratio", "factor"))
                 else 1)


def summarize_speed(speed: float, results: dict[str, list[dict]]) -> dict:
    """Means over seeds for one speed limit; ``results`` maps experiment -> per-seed dicts."""
    drop, jam, ffs = results["lane_drop"], results["jam_outflow"], results["free_flow_speed"]
    per_seed_capacity = []
    for rows in results["free_flow_capacity"]:  # one list of demand results per seed
        sustained = [r["flow"] for r in rows if r["sustained"]]
        per_seed_capacity.append(max(sustained) if sustained else float("nan"))
    return {
        "road_type": road_type(speed).name,
        "lane_drop_discharge": mean_of(drop, "discharge"),
        "lane_drop_discharge_per_seed": [round(r["discharge"], 1) for r in drop],
        "lane_drop_queue_held": all(r["queue_held"] for r in drop),
        "lane_drop_queue_speed_100m_1000m": [mean_of(drop, "queue_speed_100m"),
                                             mean_of(drop, "queue_speed_1000m")],
        "jam_outflow": mean_of(jam, "discharge"),
        "jam_outflow_per_seed": [round(r["discharge"], 1) for r in jam],
        "jam_outflow_window_s": [r["window_s"] for r in jam],
        "free_flow_capacity": round(statistics.fmean(per_seed_capacity), 1),
        "free_flow_capacity_per_seed": [round(c, 1) for c in per_seed_capacity],
        "free_flow_sweep_seed0": [{k: (round(v, 1) if isinstance(v, float) else v)
                                   for k, v in r.items()}
                                  for r in results["free_flow_capacity"][0]],
        "travel_time_ratio": mean_of(ffs, "travel_time_ratio"),
        "speed_factor_mean": mean_of(ffs, "speed_factor"),
    }


def recommend(per_speed: dict[str, dict]) -> dict[str, dict]:
    """Per road type: mean lane-drop discharge (rounded to 10) and the other means."""
    by_type: dict[str, list[dict]] = {}
    for row in per_speed.values():
        by_type.setdefault(row["road_type"], []).append(row)
    return {name: {"capacity": round(statistics.fmean(r["lane_drop_discharge"] for r in rows), -1),
                   "jam_outflow": round(statistics.fmean(r["jam_outflow"] for r in rows), -1),
                   "free_flow_capacity": round(
                       statistics.fmean(r["free_flow_capacity"] for r in rows), -1),
                   "travel_time_ratio": round(
                       statistics.fmean(r["travel_time_ratio"] for r in rows), 3)}
            for name, rows in by_type.items()}


def calibrate(args: argparse.Namespace) -> dict:
    end, warmup = args.duration, args.warmup
    jobs: list[tuple[Run, str, int]] = []  # (run, experiment, index within a seed's sweep)
    for speed in args.speeds:
        for seed in args.seeds:
            jobs.append((lane_drop_run(speed, seed, end), "lane_drop", 0))
            jobs.append((jam_outflow_run(speed, seed, args.red, end), "jam_outflow", 0))
            jobs.append((free_flow_run(speed, seed, 300, end, trips=True), "free_flow_speed", 0))
            for i, demand in enumerate(args.ff_demands):
                jobs.append((free_flow_run(speed, seed, demand, end), "free_flow_capacity", i))
    with ThreadPoolExecutor(max_workers=args.workers) as pool:
        sims = list(pool.map(lambda job: simulate(job[0]), jobs))

    results: dict[float, dict[str, list]] = {
        s: {"lane_drop": [], "jam_outflow": [], "free_flow_speed": [], "free_flow_capacity": []}
        for s in args.speeds}
    sweeps: dict[tuple[float, int], list[dict]] = {}
    for (run, experiment, _), sim in zip(jobs, sims):
        bucket = results[run.speed]
        if experiment == "lane_drop":
            bucket[experiment].append(lane_drop_result(run, sim, warmup))
        elif experiment == "jam_outflow":
            bucket[experiment].append(jam_outflow_result(run, sim))
        elif experiment == "free_flow_speed":
            bucket[experiment].append(free_flow_speed_result(run, sim, warmup))
        else:
            sweeps.setdefault((run.speed, run.seed), []).append(
                free_flow_capacity_result(run, sim, warmup))
    for (speed, _), rows in sweeps.items():
        results[speed]["free_flow_capacity"].append(rows)

    per_speed = {f"{s:g}": summarize_speed(s, results[s]) for s in args.speeds}
    return {"setup": {"sumo_options": list(SUMO_OPTIONS), "duration_s": end, "warmup_s": warmup,
                      "seeds": args.seeds, "red_s": args.red, "ff_demands": args.ff_demands,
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
                        help="s discarded before the lane-drop / free-flow windows")
    parser.add_argument("--red", type=int, default=300, help="red s of the jam-outflow signal")
    parser.add_argument("--ff-demands", type=float, nargs="+",
                        default=[1800, 2100, 2400, 2700, 3000, 3600],
                        help="demands veh/h of the free-flow capacity sweep")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    return parser.parse_args()


def main() -> None:
    print(json.dumps(calibrate(parse_args()), indent=2))


if __name__ == "__main__":
    main()
