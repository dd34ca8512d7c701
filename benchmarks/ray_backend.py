"""The Ray backend against the local one: per-step overhead of the vector env, and how a sweep
of training runs scales with the CPUs of a local Ray.

* ``step``: a 2-worker vector env on NETWORK (two-route), seeded random actions, whole episodes;
  seconds per lockstep step of SB3's ``SubprocVecEnv`` (the local backend before 2026-12-24),
  the local backend's :class:`~transrl_sumo.backends.process_workers.ProcessVecEnv` and the
  :class:`~transrl_sumo.backends.ray_workers.RayVecEnv`, run by run in turn (``--repeats``;
  medians, and the paired ratios' medians: the machine is noisy).
* ``sweep``: ``--runs`` SAC runs (``--episodes`` each, 2 env actors, no UE check) trained as one
  sweep of Ray tasks (:func:`~transrl_sumo.reproduce.train_on_ray`) on a fresh local Ray of 1
  and of 2 CPUs, each Ray started inside ``taskset`` on as many cores (so that 1 CPU is one
  core, not a scheduling label on a 2-core machine), in turn (``--repeats``); training
  episodes per second, medians and the paired ratio 2 CPUs / 1 CPU. The shared caches (the
  reward baseline) are filled once before.

    python benchmarks/ray_backend.py [--network two-route] [--repeats 3] [--steps 48]
                                     [--runs 4] [--episodes 6] [--only step|sweep]

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from transrl_sumo.backends.config import Backend


def _steps_per_second(kind: str, network: str, steps: int) -> float:
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from transrl_sumo.rl.vec_env import _worker_env, make_vec_env
    from transrl_sumo.sumo.env import EnvConfig

    config = EnvConfig(beta=0.1)
    if kind == "sb3-subproc":
        factory = functools.partial(_worker_env, network, config, 0, 2)
        vec = SubprocVecEnv([functools.partial(factory, i, 0) for i in range(2)],
                            start_method="forkserver")
    else:
        vec = make_vec_env(network, 2, config, seed=0,
                           backend=Backend(kind="ray" if kind == "ray" else "local"))
    try:
        rng = np.random.default_rng(0)
        vec.reset()
        started = time.perf_counter()
        for _ in range(steps):
            vec.step(rng.random((2, *vec.action_space.shape)).astype(np.float32))
        return (time.perf_counter() - started) / steps
    finally:
        vec.close()


def step_overhead(network: str, repeats: int, steps: int) -> dict:
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             configure_logging=False)
    kinds = ("sb3-subproc", "local", "ray")
    times: dict[str, list[float]] = {k: [] for k in kinds}
    try:
        for _ in range(repeats):
            for kind in kinds:
                times[kind].append(_steps_per_second(kind, network, steps))
    finally:
        ray.shutdown()
    ratio = [r / loc for r, loc in zip(times["ray"], times["local"], strict=True)]
    local_vs_sb3 = [loc / s for loc, s in zip(times["local"], times["sb3-subproc"], strict=True)]
    return {"network": network, "steps": steps, "repeats": repeats,
            "seconds_per_step": {k: [round(t, 5) for t in v] for k, v in times.items()},
            "median_seconds_per_step": {k: round(statistics.median(v), 5)
                                        for k, v in times.items()},
            "ray_over_local_median": round(statistics.median(ratio), 4),
            "ray_overhead_percent": round(100 * (statistics.median(ratio) - 1), 2),
            "local_over_sb3_subproc_median": round(statistics.median(local_vs_sb3), 4)}


def _sweep_once(network: str, runs: int, episodes: int, cpus: int, out: Path) -> dict:
    """One sweep on a fresh local Ray of ``cpus`` CPUs (this process is inside taskset)."""
    import ray

    from transrl_sumo.reproduce import StudyRun, train_on_ray
    from transrl_sumo.rl.training import TrainConfig

    ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False,
             configure_logging=False)
    try:
        study = [StudyRun("sac", TrainConfig(algo="sac", episodes=episodes, seed=100 * k,
                                             n_envs=2, ue_check=False, beta=0.1),
                          out / f"run-{k}", None) for k in range(runs)]
        started = time.perf_counter()
        train_on_ray(network, study, Backend(kind="ray"))
        wall = time.perf_counter() - started
    finally:
        ray.shutdown()
    return {"cpus": cpus, "wall_s": round(wall, 2),
            "episodes_per_s": round(runs * episodes / wall, 4)}


def sweep_scaling(network: str, repeats: int, runs: int, episodes: int) -> dict:
    from transrl_sumo.policies.reward_reference import reward_reference
    from transrl_sumo.scenario import resolve_scenario

    reward_reference(resolve_scenario(network), 0.1, ())  # the shared cache, filled once
    results: dict[int, list[dict]] = {1: [], 2: []}
    for _ in range(repeats):
        for cpus in (1, 2):
            with tempfile.TemporaryDirectory() as tmp:
                cores = ",".join(str(c) for c in range(cpus))
                command = ["taskset", "-c", cores, sys.executable, __file__, "--sweep-once",
                           "--network", network, "--runs", str(runs), "--episodes",
                           str(episodes), "--cpus", str(cpus), "--out", tmp]
                done = subprocess.run(command, check=True, capture_output=True, text=True,
                                      env=dict(os.environ))
                results[cpus].append(json.loads(done.stdout.strip().splitlines()[-1]))
    speed = {c: [r["episodes_per_s"] for r in rs] for c, rs in results.items()}
    ratios = [two / one for one, two in zip(speed[1], speed[2], strict=True)]
    return {"network": network, "runs": runs, "episodes_per_run": episodes,
            "repeats": repeats, "sweeps": results,
            "median_episodes_per_s": {c: statistics.median(v) for c, v in speed.items()},
            "speedup_2_over_1_cpu_median": round(statistics.median(ratios), 3),
            "speedups": [round(r, 3) for r in ratios]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--network", default="two-route")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--steps", type=int, default=48)
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--only", choices=("step", "sweep"))
    parser.add_argument("--sweep-once", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--cpus", type=int, default=1, help=argparse.SUPPRESS)
    parser.add_argument("--out", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.sweep_once:
        print(json.dumps(_sweep_once(args.network, args.runs, args.episodes, args.cpus,
                                     Path(args.out))))
        return
    result: dict = {}
    if args.only in (None, "step"):
        result["step"] = step_overhead(args.network, args.repeats, args.steps)
    if args.only in (None, "sweep"):
        result["sweep"] = sweep_scaling(args.network, args.repeats, args.runs, args.episodes)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
