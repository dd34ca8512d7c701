"""A Ray cluster of several nodes on this machine (``ray.cluster_utils.Cluster``: a head and
worker nodes, each a raylet of its own): a node lost in the middle of an episode takes its env
actors with it, and the vector env replaces them on the nodes left without changing anything
the learner sees."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from tests.conftest import TINY
from transrl_sumo.backends.config import Backend
from transrl_sumo.rl.vec_env import make_vec_env
from transrl_sumo.sumo.env import EnvConfig

ray = pytest.importorskip("ray")
cluster_utils = pytest.importorskip("ray.cluster_utils")


@pytest.fixture(scope="module")
def cluster():
    """A head without CPUs and two worker nodes of one CPU each."""
    made = cluster_utils.Cluster(initialize_head=True,
                                 head_node_args={"num_cpus": 0, "include_dashboard": False})
    for _ in range(2):
        made.add_node(num_cpus=1)
    ray.init(address=made.address, log_to_driver=False, configure_logging=False)
    made.wait_for_nodes()
    yield made
    ray.shutdown()
    made.shutdown()


def _node_of(worker) -> str:
    return ray.get(worker.actor.__ray_call__.remote(
        lambda _: ray.get_runtime_context().get_node_id()))


def _rollout(cluster, lose_node_at: int | None = None) -> list[np.ndarray]:
    vec = make_vec_env(str(TINY), 2, EnvConfig(), seed=5, backend=Backend(kind="ray"))
    try:
        rng = np.random.default_rng(0)
        seen = [vec.reset().copy()]
        for step in range(20):
            if step == lose_node_at:
                node = _node_of(vec._workers[0])
                victim = next(n for n in cluster.worker_nodes if n.node_id == node)
                cluster.remove_node(victim)
                cluster.add_node(num_cpus=1)  # the cluster keeps its size
            actions = rng.random((2, *vec.action_space.shape)).astype(np.float32)
            observation, reward, done, _ = vec.step(actions)
            seen.append(np.concatenate([observation.ravel(), reward, done]))
        return seen
    finally:
        vec.close()


def test_a_node_lost_mid_episode_changes_nothing_the_learner_sees(
        cluster, caplog: pytest.LogCaptureFixture) -> None:
    reference = _rollout(cluster)
    with caplog.at_level(logging.WARNING, logger="transrl_sumo"):
        after_loss = _rollout(cluster, lose_node_at=10)  # episode 3, step 3
    for ours, theirs in zip(after_loss, reference, strict=True):
        np.testing.assert_array_equal(ours, theirs)
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warnings and all("replaced, its episode replayed (2 actions" in w for w in warnings)
