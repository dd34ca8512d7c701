"""Parallel SUMO environments in subprocesses (libsumo allows one simulation per process)."""

from __future__ import annotations

import functools

import numpy as np
from stable_baselines3.common.vec_env import SubprocVecEnv

from tests.conftest import TINY
from transrl_sumo.sumo import EnvConfig, RoutingEnv


def test_subproc_vec_env_two_workers_run_independent_simulations() -> None:
    factory = functools.partial(RoutingEnv, str(TINY), EnvConfig(beta=0.1))
    vec = SubprocVecEnv([factory, factory], start_method="forkserver")
    try:
        vec.seed(21)
        obs = vec.reset()
        assert obs.shape == (2, 5)
        final = [None, None]
        for _ in range(4):
            obs, rewards, dones, infos = vec.step(np.array([[1.0], [0.0]], dtype=np.float32))
            for i, (done, info) in enumerate(zip(dones, infos, strict=True)):
                if done:
                    final[i] = info
        assert all(dones)
        # worker 0 sent everyone over 'a', worker 1 over 'b1': both completed, different TTTs
        assert all(f["arrived"] == f["vehicles"] > 0 for f in final)
        assert final[0]["ttt"] != final[1]["ttt"]
    finally:
        vec.close()
    # SB3's vec.seed(21) seeds worker i with 21 + i: the same episode in this process matches
    local = RoutingEnv(str(TINY), EnvConfig(beta=0.1))
    local.reset(seed=21)
    for _ in range(4):
        *_, info = local.step(np.array([1.0]))
    local.close()
    assert info["ttt"] == final[0]["ttt"]
