"""Cost of en-route guidance against departure assignment, per episode.

For each network and SUMO model: episodes through :class:`RoutingEnv` (constant stick
actions 0.5, beta 0.1, one seed) in departure and in en-route guidance; median wall time of
``--repeats``. The en-route episodes also time the guidance itself (watching the decision
edges with ``edge.getLastStepVehicleIDs`` every step, choosing paths, ``setRoute``): the
session's per-step hook is wrapped with a clock. The two modes route vehicles differently, so
their whole-episode times also differ by the traffic; the hook's own time is the overhead of
the mechanism. Prints one JSON object.

    python benchmarks/guidance_overhead.py [--networks corridor] [--modes micro meso]
                                           [--repeats 3] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

# one whole episode at constant actions, shared with the environment-speed benchmark
from env_speed import _episode  # the script's own folder is on sys.path

from transrl_sumo.scenario import resolve_scenario
from transrl_sumo.sumo import EnvConfig, RoutingEnv


def _timed_hook(env: RoutingEnv, clock: list[float]) -> None:
    """Wrap the session's en-route hook so that ``clock[0]`` accumulates its time, s."""
    session = env.session
    guide = session._guide

    def timed(sim, second: int) -> None:
        started = time.perf_counter()
        guide(sim, second)
        clock[0] += time.perf_counter() - started

    session._guide = timed


def measure(name: str, mode: str, guidance: str, repeats: int, seed: int) -> dict:
    scenario = resolve_scenario(name).with_mode(mode).with_guidance(guidance)
    env = RoutingEnv(scenario, EnvConfig(beta=0.1))
    action = np.full(env.action_space.shape, 0.5, dtype=np.float32)
    walls, hooks = [], []
    for _ in range(repeats):
        clock = [0.0]
        if guidance == "en-route":
            _timed_hook(env, clock)
        started = time.perf_counter()
        info = _episode(env, action, seed)
        walls.append(time.perf_counter() - started)
        hooks.append(clock[0])
    env.close()
    result = {"network": name, "mode": mode, "guidance": guidance,
              "vehicles": int(info["vehicles"]), "ttt_veh_s": float(info["ttt"]),
              "steps": int(info["end_time"]),
              "episode_s_median": statistics.median(walls), "episode_s": walls}
    if guidance == "en-route":
        decisions = len(env.session.guidance.decisions)
        result.update(guidance_hook_s_median=statistics.median(hooks), guided=decisions,
                      guidance_us_per_step=statistics.median(hooks) / info["end_time"] * 1e6)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--networks", nargs="+", default=["corridor"])
    parser.add_argument("--modes", nargs="+", default=["micro", "meso"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rows = []
    for name in args.networks:
        for mode in args.modes:
            runs = {g: measure(name, mode, g, args.repeats, args.seed)
                    for g in ("departure", "en-route")}
            en_route, departure = runs["en-route"], runs["departure"]
            rows += [departure, en_route]
            en_route["episode_ratio_vs_departure"] = (en_route["episode_s_median"]
                                                      / departure["episode_s_median"])
            en_route["hook_share_of_episode"] = (en_route["guidance_hook_s_median"]
                                                 / en_route["episode_s_median"])
    print(json.dumps({"repeats": args.repeats, "seed": args.seed, "runs": rows}, indent=1))


if __name__ == "__main__":
    main()
