"""The arrivals reward at interval ends (real SUMO, tiny network): returns measure TTT.

Hand accounting from SUMO's own tripinfo output: the vehicles scheduled before an interval end
follow the departure rule (``departure_times``), the vehicles finished by it are those whose
tripinfo arrival time is before it; in the system = scheduled - finished.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import tiny_toml
from tests.sumo_stats import trip_arrivals
from transrl_sumo.demand import departure_times
from transrl_sumo.policies import make_policy
from transrl_sumo.policies.reward_reference import (
    REFERENCE_SEED0,
    RewardReference,
    final_info,
    reward_reference,
)
from transrl_sumo.scenario import load_scenario
from transrl_sumo.settings import SettingError
from transrl_sumo.sumo import EnvConfig, RoutingEnv, SumoOptions
from transrl_sumo.sumo.reward import interval_ends, reward_scale, step_rewards

SEED = 1
#: Clearance 90 s at 60 s intervals: 2 clearance ends (300 s and the cut-off 330 s). On seed 1
#: everyone on the one-lane route 'a' clears by 296 s, the 50/50 split is cut off at 330 s.
SHORT_CLEARANCE = "clearance = 90"


def _episode(scenario, ratio: float, tmp_path, reward: str = "arrivals",
             baseline: tuple[float, ...] | None = None, seed: int = SEED):
    """Rewards, final info and hand-counted (scheduled, finished) per interval end of one
    episode with path-0 ratio ``ratio``."""
    trips = tmp_path / f"trips-{ratio}-{reward}.xml"
    config = EnvConfig(beta=0.1, reward=reward, reward_baseline=baseline,
                       sumo=SumoOptions(extra_args=("--tripinfo-output", str(trips))))
    env = RoutingEnv(scenario, config)
    env.reset(seed=seed)
    rewards, done = [], False
    while not done:
        _, r, done, _, info = env.step(np.array([ratio], dtype=np.float32))
        rewards.append(r)
    env.close()
    ends = interval_ends(scenario.timing)
    arrivals = np.array([a for _, a in trip_arrivals(trips).values()])
    scheduled = np.concatenate([departure_times(int(n), k * 60, 60)
                                for k, n in enumerate(info["demand_counts"][0])])
    hand_scheduled = np.array([(scheduled < e).sum() for e in ends])
    hand_finished = np.array([(arrivals < e).sum() for e in ends])
    return np.array(rewards), info, hand_scheduled, hand_finished, env.reward_scale


def _baseline(scenario) -> tuple[float, ...]:
    """An arbitrary Fbar (any stationary baseline cancels in a difference of returns)."""
    return tuple(np.linspace(3.0, 70.0, len(interval_ends(scenario.timing))))


def _check_identity(scenario, ratios: tuple[float, float], tmp_path) -> list[dict]:
    """Return x N = sum_k (S_k - Fbar_k) - sum_k I_k for both policies, hence the difference
    of returns x N = - difference of sum_k I_k; returns both final infos."""
    baseline = np.array(_baseline(scenario))
    runs = [_episode(scenario, r, tmp_path, baseline=tuple(baseline)) for r in ratios]
    for rewards, info, scheduled, finished, scale in runs:
        assert len(rewards) == scenario.timing.intervals  # never extra steps
        np.testing.assert_array_equal(info["finished_per_interval_end"], finished)
        np.testing.assert_array_equal(info["in_system_per_interval_end"], scheduled - finished)
        assert rewards.sum() * scale == pytest.approx(
            (scheduled - baseline).sum() - (scheduled - finished).sum(), abs=1e-9)
    (ra, ia, sa, _, scale), (rb, ib, sb, _, _) = runs
    np.testing.assert_array_equal(sa, sb)  # same seed: the same scheduled departures
    in_a, in_b = ia["in_system_per_interval_end"].sum(), ib["in_system_per_interval_end"].sum()
    assert (ra.sum() - rb.sum()) * scale == pytest.approx(-(in_a - in_b), abs=1e-9)
    assert in_a != in_b and np.sign(ra.sum() - rb.sum()) == -np.sign(ia["ttt"] - ib["ttt"])
    return [ia, ib]


def test_return_difference_is_vehicles_in_system_both_clear_early(make_scenario,
                                                                  tmp_path) -> None:
    scenario = load_scenario(make_scenario())
    infos = _check_identity(scenario, (1.0, 0.5), tmp_path)
    cutoff = scenario.timing.cutoff
    for info in infos:  # both empty the network long before the cut-off (840 s)
        assert info["end_time"] < cutoff - 400 and not info["cutoff_reached"]
        late = interval_ends(scenario.timing) > info["end_time"]
        assert late.sum() >= 7  # the terms added at termination
        assert (info["finished_per_interval_end"][late] == info["vehicles"]).all()


def test_return_difference_when_one_policy_hits_the_cutoff(make_scenario, tmp_path) -> None:
    scenario = load_scenario(make_scenario(tiny_toml(clearance=SHORT_CLEARANCE)))
    np.testing.assert_array_equal(interval_ends(scenario.timing), [60, 120, 180, 240, 300, 330])
    early, cut = _check_identity(scenario, (1.0, 0.5), tmp_path)
    assert early["end_time"] < 300 and not early["cutoff_reached"]
    assert cut["end_time"] == 330 and cut["cutoff_reached"]
    assert cut["in_system_per_interval_end"][-1] > 0


def test_reward_ordering_matches_ttt_ordering(make_scenario) -> None:
    scenario = load_scenario(make_scenario())
    env = RoutingEnv(scenario, EnvConfig(beta=0.1))
    returns, ttt = [], []
    for ratio in (0.0, 0.3, 0.6, 1.0):
        env.reset(seed=SEED)
        total, done = 0.0, False
        while not done:
            _, r, done, _, info = env.step(np.array([ratio], dtype=np.float32))
            total += r
        returns.append(total)
        ttt.append(info["ttt"])
    env.close()
    assert len(set(ttt)) == 4
    assert list(np.argsort(returns)) == list(np.argsort(-np.array(ttt)))


def test_rewards_per_step_fold_the_clearance_into_the_last_step(make_scenario,
                                                               tmp_path) -> None:
    scenario = load_scenario(make_scenario())
    baseline = np.array(_baseline(scenario))
    rewards, info, _, finished, scale = _episode(scenario, 0.5, tmp_path,
                                                 baseline=tuple(baseline))
    assert scale == 10.0  # [reward] scale of tiny
    terms = (finished - baseline) / scale
    np.testing.assert_allclose(rewards[:3], terms[:3], rtol=0, atol=1e-12)
    assert rewards[3] == pytest.approx(terms[3:].sum(), abs=1e-12)
    np.testing.assert_allclose(step_rewards(finished, baseline, scale, 4), rewards, atol=1e-12)
    # arrivals during each interval are still reported (the last one with the clearance)
    assert info["arrivals_per_interval"].sum() == info["vehicles"]


def test_neg_ttt_return_is_minus_ttt(make_scenario, tmp_path) -> None:
    for toml in (tiny_toml(), tiny_toml(clearance=SHORT_CLEARANCE)):
        scenario = load_scenario(make_scenario(toml))
        rewards, info, *_, scale = _episode(scenario, 0.5, tmp_path, reward="neg-ttt")
        assert rewards.sum() * scale * scenario.timing.interval == pytest.approx(
            -info["ttt"], rel=1e-12)


def test_scale_rule_and_override(make_scenario) -> None:
    given = load_scenario(make_scenario())
    assert reward_scale(given) == 10.0  # [reward] scale wins
    ruled = load_scenario(make_scenario(tiny_toml(scale="")))
    assert ruled.reward_scale is None
    assert reward_scale(ruled) == (10 + 30 + 30 + 5) / 4  # mean vehicles per interval


def test_baseline_must_fit_the_interval_ends(make_scenario) -> None:
    scenario = load_scenario(make_scenario())  # 4 intervals + 10 clearance intervals
    with pytest.raises(SettingError, match=r"reward_baseline must hold one value per interval "
                                           r"end \(4 intervals \+ 10 clearance intervals = 14\)"
                                           r", got 3"):
        RoutingEnv(scenario, EnvConfig(reward_baseline=(1.0, 2.0, 3.0)))
    with pytest.raises(SettingError, match="reward_baseline must be None or a tuple of finite"):
        EnvConfig(reward_baseline=(1.0, float("nan")))


def test_reference_baseline_is_mean_demand_minus_ue_in_system_and_cached(
        make_scenario, monkeypatch) -> None:
    from transrl_sumo.policies import reward_reference as module

    scenario = load_scenario(make_scenario())
    reference = reward_reference(scenario, 0.1)
    assert reference.seeds[0] == REFERENCE_SEED0 and reference.scale == 10.0
    env = RoutingEnv(scenario, EnvConfig(beta=0.1))
    ue = make_policy("ue", scenario)
    in_system = [final_info(env, ue, seed)["in_system_per_interval_end"]
                 for seed in reference.seeds]
    _, mean_info = env.reset(seed=0, options={"demand": "mean"})
    env.close()
    # mean demand 10, 30, 30, 5 vehicles: scheduled before the ends 10, 40, 70, 75, then 75
    scheduled = np.array([10, 40, 70] + [75] * 11, dtype=float)
    np.testing.assert_array_equal(mean_info["demand_counts"][0], [10, 30, 30, 5])
    np.testing.assert_allclose(reference.baseline, scheduled - np.mean(in_system, axis=0),
                               atol=1e-12)
    monkeypatch.setattr(module, "estimate_baseline", None)  # a second call reads the cache
    assert reward_reference(scenario, 0.1) == reference
    assert RewardReference.from_record(reference.as_record()) == reference

