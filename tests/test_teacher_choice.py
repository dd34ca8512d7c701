"""The teacher chosen by a check in SUMO (rl/teacher_choice.py, ``best-of:...``): the
specification's rules, the check's TTT against plain episodes on the same seeds, ties, and a
prepared teacher that imitates the winner, listed second, on two-route (real SUMO)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.conftest import TINY
from transrl_sumo.policies import AssignmentContext, make_policy
from transrl_sumo.policies.rollout import run_episode
from transrl_sumo.rl.teacher import TeacherConfig
from transrl_sumo.rl.teacher_choice import (
    CHECK_SEED0,
    candidate_cache_key,
    check_seeds,
    check_teachers,
    teacher_candidates,
)
from transrl_sumo.rl.training import TrainConfig
from transrl_sumo.rl.warm_start import prepare_teacher, teacher_context, teacher_report
from transrl_sumo.scenario import load_scenario, resolve_scenario
from transrl_sumo.settings import SettingError
from transrl_sumo.sumo import EnvConfig, RoutingEnv


class _Refusing:
    """A policy that fails the test when an episode runs it."""

    name = "refusing"

    def reset(self, scenario, info) -> None:
        pytest.fail("a cached candidate was run again")

    def ratios(self, interval, observation):
        pytest.fail("a cached candidate was run again")


def test_candidates_and_their_rules() -> None:
    assert teacher_candidates("pre-dso") == ("pre-dso",)
    assert teacher_candidates("best-of:pre-dso, ue") == ("pre-dso", "ue")
    config = TrainConfig(teacher_policy="best-of:pre-dso,ue")
    assert config.label == "transrl(sigma=0.01,teacher=best-of:pre-dso+ue)"
    assert TrainConfig().label == "transrl(sigma=0.01)"  # the default names no teacher
    for spec, text in [("best-of:pre-dso", "needs 2 to 8"), ("best-of:ue,ue", "twice"),
                       ("best-of:ue,constant:1,0", "constant"),
                       ("best-of:pre-dso,magic", "candidate 'magic'")]:
        with pytest.raises(SettingError, match=text):
            TrainConfig(teacher_policy=spec)
    assert check_seeds(3) == [CHECK_SEED0, CHECK_SEED0 + 1, CHECK_SEED0 + 2]
    # disjoint from the imitation seeds (1.9e9 + fewer than 1000) and the teacher rollouts'
    assert 1_900_000_000 + 1000 <= CHECK_SEED0 and CHECK_SEED0 + 1000 <= 1_950_000_000


def test_a_tie_goes_to_the_candidate_listed_first() -> None:
    scenario = load_scenario(TINY)
    shortest = make_policy("shortest", scenario)
    env = RoutingEnv(scenario, EnvConfig(beta=0.1))
    try:
        check = check_teachers(env, {"b": shortest, "a": shortest}, check_seeds(2))
    finally:
        env.close()
    assert check.ttt["a"] == check.ttt["b"] and check.chosen == "b"
    assert check.episodes == 4
    with pytest.raises(ValueError, match="at least one episode"):
        check_teachers(env, {"a": shortest}, [])


def test_the_prepared_teacher_imitates_the_candidate_that_won_the_check() -> None:
    """two-route, beta 0.1: everyone on the shortest path (listed first) against pre-DSO; the
    check's TTT are those of plain episodes on the same seeds, pre-DSO wins and is imitated."""
    scenario = resolve_scenario("two-route")
    config = TrainConfig(teacher_policy="best-of:shortest,pre-dso", warm_start="off",
                         teacher=TeacherConfig(rollouts=1, perturbed_rollouts=0,
                                               check_episodes=2))
    env_config = EnvConfig(beta=0.1)
    prepared = prepare_teacher(scenario, config, env_config)
    check = prepared.check
    assert check is not None and check.seeds == (CHECK_SEED0, CHECK_SEED0 + 1)
    pre_dso = make_policy("pre-dso", scenario, AssignmentContext())
    env = RoutingEnv(scenario, env_config)
    try:
        plain = [run_episode(env, pre_dso, seed).ttt for seed in check.seeds]
        labels = [env.action_map.to_action(pre_dso.ratios(k, None))
                  for k in range(scenario.timing.intervals)]
        shortest = [env.action_map.to_action(make_policy("shortest", scenario).ratios(k, None))
                    for k in range(scenario.timing.intervals)]
    finally:
        env.close()
    assert check.ttt["pre-dso"] == tuple(plain)
    assert np.mean(check.ttt["pre-dso"]) < 0.9 * np.mean(check.ttt["shortest"])
    assert check.chosen == prepared.source == "pre-dso"
    steps = len(labels)
    np.testing.assert_allclose(prepared.imitation.actions[:steps], np.array(labels), atol=1e-6)
    assert np.abs(prepared.imitation.actions[:steps] - np.array(shortest)).max() > 0.1
    report = teacher_report(prepared, config, None)
    assert report["source_policy"] == "pre-dso"
    assert report["check"]["chosen"] == "pre-dso"
    assert report["check"]["mean_ttt_hours"]["pre-dso"] == pytest.approx(np.mean(plain) / 3600)
    # another training seed of the same comparison reuses the check: no SUMO episode
    env = RoutingEnv(scenario, env_config)
    try:
        context = teacher_context(config)
        keys = {name: candidate_cache_key(env.scenario, env_config, name, context)
                for name in check.ttt}
        refusing = {name: _Refusing() for name in check.ttt}  # fails if it is ever run
        assert check_teachers(env, refusing, list(check.seeds), keys) == check
        other = candidate_cache_key(env.scenario, EnvConfig(beta=0.2), "pre-dso", context)
        assert other != keys["pre-dso"]  # another demand variation is another check
        # another mismatch draw changes pre-DSO's key, not the shortest path's
        drawn = replace(context, mismatch=(0.1, 0.2), mismatch_seed=1)
        assert candidate_cache_key(env.scenario, env_config, "shortest", drawn) \
            == keys["shortest"]
        assert candidate_cache_key(env.scenario, env_config, "pre-dso", drawn) \
            != keys["pre-dso"]
    finally:
        env.close()
