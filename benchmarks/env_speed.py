"""Speed of the SUMO environment against the raw ``sumo`` binary, and 1 vs 2 workers.

For each network: one episode through :class:`RoutingEnv` (constant ratios, seed S) is
timed; its vehicles and routes are exported to a route file and the ``sumo`` binary replays the
same departures, routes, detectors and options (``--seed S``); the overhead is the ratio of
wall times (median of ``--repeats``), the binary's time including its start-up and network
parse, as a user would run it; ``overhead_ratio_vs_simulation_clock`` compares with SUMO's own
clock of the simulation loop alone (``performance/clockDuration`` of --statistic-output).
Throughput: episodes per second with a ``SubprocVecEnv`` of 1 and of 2 workers (lockstep,
different seeds per worker, as in training), next to the ceiling of the machine itself: the
speed-up of two identical raw ``sumo`` runs side by side. Prints one JSON object.

    python benchmarks/env_speed.py [--networks two-route corridor] [--repeats 5] [--episodes 8]
                                   [--sumo-mode micro|meso]

``--sumo-mode`` simulates in that model instead of the scenario's (the env and the replay alike;
the worker throughput is then not measured, its workers would load the scenario's own mode).
"""

from __future__ import annotations

import argparse
import functools
import json
import statistics
import subprocess
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from transrl_sumo.scenario import resolve_scenario
from transrl_sumo.sumo import EnvConfig, RoutingEnv
from transrl_sumo.sumo.options import simulation_options
from transrl_sumo.sumo_home import sumo_binary


def _episode(env: RoutingEnv, action: np.ndarray, seed: int) -> dict:
    env.reset(seed=seed)
    done = False
    while not done:
        _, _, done, _, info = env.step(action)
    return info


def env_vs_raw(name: str, repeats: int, seed: int, mode: str | None = None) -> dict:
    scenario = resolve_scenario(name).with_mode(mode)
    env = RoutingEnv(scenario, EnvConfig(beta=0.1))
    action = np.full(env.action_space.shape, 0.5, dtype=np.float32)
    env_times, raw_times = [], []
    with tempfile.TemporaryDirectory() as tmp:
        routes, stats = Path(tmp) / "episode.rou.xml", Path(tmp) / "stats.xml"
        for _ in range(repeats):
            started = time.perf_counter()
            info = _episode(env, action, seed)
            env_times.append(time.perf_counter() - started)
        env.session.write_route_file(routes)
        command = [sumo_binary("sumo"), "--net-file", str(scenario.network.net_file),
                   "--route-files", str(routes), "--begin", "0", "--step-length", "1",
                   "--end", str(scenario.timing.cutoff), "--seed", str(seed),
                   *simulation_options(scenario.simulation), *env.config.sumo.command_tail(),
                   "--statistic-output", str(stats), "--tripinfo-output", "NUL"]
        if env.session.detector_file is not None:
            command += ["--additional-files", str(env.session.detector_file)]
        for _ in range(repeats):
            started = time.perf_counter()
            subprocess.run(command, check=True, capture_output=True)
            raw_times.append(time.perf_counter() - started)
        # the machine's own ceiling: two identical raw runs side by side
        started = time.perf_counter()
        pair = [subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                for _ in range(2)]
        for process in pair:
            process.wait()
        raw_pair_s = time.perf_counter() - started
        root = ET.parse(stats).getroot()
        raw_clock = float(root.find("performance").get("clockDuration"))
        trips = root.find("vehicleTripStatistics")
        raw_ttt = float(trips.get("totalTravelTime")) + float(trips.get("totalDepartDelay"))
    env.close()
    env_s, raw_s = statistics.median(env_times), statistics.median(raw_times)
    return {"network": name, "mode": scenario.simulation.mode, "vehicles": info["vehicles"],
            "simulated_s": info["end_time"],
            "env_episode_s": round(env_s, 4), "raw_sumo_episode_s": round(raw_s, 4),
            "overhead_ratio": round(env_s / raw_s, 3),
            "raw_sumo_simulation_clock_s": raw_clock,
            "overhead_ratio_vs_simulation_clock": round(env_s / raw_clock, 3)
            if raw_clock > 0 else None,
            "raw_sumo_2_concurrent_speedup": round(2 * raw_s / raw_pair_s, 3),
            "env_ttt": info["ttt"],
            "raw_sumo_ttt": raw_ttt, "simulated_s_per_wall_s": round(info["end_time"] / env_s)}


def throughput(name: str, workers: int, episodes: int) -> float:
    """Episodes per wall second with a SubprocVecEnv of ``workers`` processes."""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    factory = functools.partial(RoutingEnv, name, EnvConfig(beta=0.1))
    vec = SubprocVecEnv([factory] * workers, start_method="forkserver")
    steps = resolve_scenario(name).timing.intervals
    action = np.full((workers, *vec.action_space.shape), 0.5, dtype=np.float32)
    vec.seed(0)
    vec.reset()
    vec.step(action)  # warm-up: worker start, imports, first network parse
    started = time.perf_counter()
    rounds = max(1, episodes // workers)
    for _ in range(rounds * steps):
        vec.step(action)
    elapsed = time.perf_counter() - started
    vec.close()
    return rounds * workers / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--networks", nargs="+", default=["two-route", "corridor"])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sumo-mode", choices=("micro", "meso"), default=None)
    args = parser.parse_args()
    results = []
    for name in args.networks:
        row = env_vs_raw(name, args.repeats, args.seed, args.sumo_mode)
        if args.sumo_mode is not None:
            results.append(row)
            continue
        one = throughput(name, 1, args.episodes)
        two = throughput(name, 2, args.episodes)
        row.update({"episodes_per_s_1_worker": round(one, 3),
                    "episodes_per_s_2_workers": round(two, 3),
                    "speedup_2_workers": round(two / one, 3)})
        results.append(row)
    print(json.dumps({"benchmark": "env_speed", "results": results}, indent=2))


if __name__ == "__main__":
    main()
