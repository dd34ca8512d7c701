"""The stationary reward baseline Fbar of a run, estimated from reference rollouts.

The ``arrivals`` reward (:mod:`transrl_sumo.sumo.reward`) subtracts one baseline vector Fbar
(vehicles finished by every interval end, horizon and clearance) shared by all workers of a
run. It is estimated once, before learning, from :data:`REFERENCE_EPISODES` episodes of the
no-control **UE** policy (dynamic user equilibrium in SUMO, the default
:class:`~transrl_sumo.policies.AssignmentContext`: 30 MSA iterations) at the run's beta, on the
dedicated seeds :data:`REFERENCE_SEED0` + i, disjoint from training seeds (0, 1, ... by
default) and evaluation seeds (1000, ...), with the run's incidents applied in SUMO (the UE
ratios themselves are solved without them: incidents exist in the true system only). UE
depends on neither the learner, nor the mismatch draw, nor the teacher: one Fbar per
(scenario as simulated, beta, incidents).

The estimate of ``E[F_k] = E[S_k] - E[I_k]`` (``S_k`` vehicles scheduled before end ``k``,
``I_k`` in the system there) takes ``E[S_k]`` from the mean demand (its vehicles scheduled
before the end: exact in expectation but for the rounding of counts and the clipping of
negative draws) and ``E[I_k]`` as the rollouts' mean. Averaging ``F`` itself would leave the
demand draws' noise in Fbar: on two-route at beta 0.1 the last step's terms alone would be off
by about 13 x 48 / sqrt(8) = 220 vehicles (1.7 reward units). With this estimate a return above
0 means fewer vehicles in the system at the interval ends than UE's average (plus this
episode's demand noise).

Results live in the ``reward_baselines`` kind of :mod:`transrl_sumo.cache` (keyed by scenario
content and simulated mode, beta, incidents if any, reference policy, its assignment settings,
seeds, the solver and estimator versions); a damaged entry is recomputed with one warning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from transrl_sumo.assignment import SOLVER_VERSION
from transrl_sumo.cache import cache_key, read_json, write_json
from transrl_sumo.demand import mean_rates, vehicle_counts
from transrl_sumo.policies import (
    AssignmentContext,
    RoutingPolicy,
    make_policy,
    uses_physics_model,
    uses_so_solver,
)
from transrl_sumo.scenario.fingerprint import scenario_fingerprint, truth_fingerprint
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.sumo.env import EnvConfig, RoutingEnv
from transrl_sumo.sumo.reward import interval_ends, reward_scale

#: Cache kind of the estimated baselines.
REWARD_BASELINES = "reward_baselines"
#: The reference policy whose mean F is Fbar.
REFERENCE_POLICY = "ue"
#: Reference episodes per baseline.
REFERENCE_EPISODES = 8
#: Bump when the estimate changes: every cached baseline is then recomputed.
ESTIMATOR_VERSION = 2
#: First reference seed (seeds REFERENCE_SEED0 .. REFERENCE_SEED0 + REFERENCE_EPISODES - 1).
REFERENCE_SEED0 = 2_000_000_000


@dataclass(frozen=True)
class RewardReference:
    """The reward of a run: Fbar (veh per interval end), N (veh) and how Fbar was made.

    Attributes:
        baseline: Fbar, expected vehicles finished by each interval end (horizon and
            clearance) under the reference policy.
        scale: N (:func:`transrl_sumo.sumo.reward.reward_scale`).
        policy: the reference policy; seeds: its episode seeds; beta: demand variation.
    """

    baseline: tuple[float, ...]
    scale: float
    policy: str
    seeds: tuple[int, ...]
    beta: float

    def env_config(self, **settings: Any) -> EnvConfig:
        """An EnvConfig with this baseline (``settings``: the other fields, beta included)."""
        return EnvConfig(reward_baseline=self.baseline, **settings)

    def as_record(self) -> dict:
        """For a run's config.json (and back with :meth:`from_record`)."""
        return {"baseline": list(self.baseline), "scale": self.scale, "policy": self.policy,
                "seeds": list(self.seeds), "beta": self.beta}

    @classmethod
    def from_record(cls, record: dict) -> RewardReference:
        return cls(baseline=tuple(float(v) for v in record["baseline"]),
                   scale=float(record["scale"]), policy=str(record["policy"]),
                   seeds=tuple(int(s) for s in record["seeds"]), beta=float(record["beta"]))


def reference_seeds(episodes: int = REFERENCE_EPISODES) -> tuple[int, ...]:
    return tuple(REFERENCE_SEED0 + i for i in range(episodes))


def reward_reference(scenario: Scenario, beta: float,
                     incidents: tuple[str, ...] = ()) -> RewardReference:
    """Fbar and N of ``scenario`` at demand variation ``beta`` with ``incidents`` applied in
    SUMO (cached, see module docstring)."""
    seeds = reference_seeds()
    context = AssignmentContext()
    content = {
        "scenario": (scenario_fingerprint if uses_physics_model(REFERENCE_POLICY)
                     else truth_fingerprint)(scenario),
        "beta": beta, "policy": REFERENCE_POLICY,
        "context": context.key_settings(uses_so_solver(REFERENCE_POLICY)), "seeds": list(seeds),
        "solver": SOLVER_VERSION,
        "estimator": ESTIMATOR_VERSION}
    if incidents:  # none adds nothing: the keys of runs without incidents stay what they were
        content["incidents"] = list(incidents)
    key = cache_key(REWARD_BASELINES, content)
    ends = len(interval_ends(scenario.timing))
    baseline = read_json(REWARD_BASELINES, key, lambda data: _decode(data, ends))
    if baseline is None:
        baseline = estimate_baseline(scenario, beta, seeds, context, incidents)
        write_json(REWARD_BASELINES, key, list(baseline))
    return RewardReference(baseline=baseline, scale=reward_scale(scenario),
                           policy=REFERENCE_POLICY, seeds=seeds, beta=beta)


def estimate_baseline(scenario: Scenario, beta: float, seeds: tuple[int, ...],
                      context: AssignmentContext,
                      incidents: tuple[str, ...] = ()) -> tuple[float, ...]:
    """Fbar_k = the mean demand's vehicles scheduled before end k - the mean vehicles in the
    system at end k over the reference policy's episodes (module docstring)."""
    policy = make_policy(REFERENCE_POLICY, scenario, context)
    env = RoutingEnv(scenario, EnvConfig(beta=beta, incidents=incidents))
    try:
        in_system = [final_info(env, policy, seed)["in_system_per_interval_end"]
                     for seed in seeds]
    finally:
        env.close()
    baseline = mean_scheduled_per_interval_end(scenario) - np.mean(in_system, axis=0)
    return tuple(float(v) for v in baseline)


def mean_scheduled_per_interval_end(scenario: Scenario) -> np.ndarray:
    """Vehicles of the mean demand (every OD) scheduled before each interval end: all of
    interval k's vehicles depart before its end (:func:`~transrl_sumo.demand.departure_times`)."""
    timing = scenario.timing
    counts = vehicle_counts(mean_rates(scenario), timing.interval).sum(axis=0)
    scheduled = np.full(len(interval_ends(timing)), counts.sum(), dtype=float)
    scheduled[:timing.intervals] = np.cumsum(counts)
    return scheduled


def final_info(env: RoutingEnv, policy: RoutingPolicy, seed: int) -> dict[str, Any]:
    """The last step's info of one episode of ``policy`` (one that needs no ``observe_state``,
    as UE)."""
    observation, info = env.reset(seed=seed)
    policy.reset(env.scenario, info)
    for interval in range(env.scenario.timing.intervals):
        action = env.action_map.to_action(policy.ratios(interval, observation))
        observation, _, _, _, info = env.step(action)
    return info


def _decode(data: Any, ends: int) -> tuple[float, ...]:
    """A stored baseline; ValueError unless it is ``ends`` finite numbers."""
    if not isinstance(data, list) or len(data) != ends:
        raise ValueError(f"expected a list of {ends} numbers")
    values = tuple(float(v) for v in data)
    if not all(math.isfinite(v) for v in values):
        raise ValueError("not finite numbers")
    return values
