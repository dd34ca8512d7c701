"""The SUMO routing environment: exact TTT, determinism, incidents, observations, checkers."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

from tests.conftest import TINY, tiny_toml
from tests.sumo_stats import trip_arrivals, trip_statistics
from transrl_sumo.demand import departure_times
from transrl_sumo.errors import SimulationError, UsageError
from transrl_sumo.policies import make_policy
from transrl_sumo.policies.rollout import run_episode
from transrl_sumo.scenario import load_scenario
from transrl_sumo.sumo import EnvConfig, RoutingEnv, SumoOptions, SumoSession

#: Far above what one lane of 'a' and insertion on 'in' can carry: a long insertion backlog.
OVERLOAD = "demand = [5000.0, 5000.0, 5000.0, 1000.0]"


def _run(env: RoutingEnv, ratio: float, seed: int, **reset_options):
    obs, info = env.reset(seed=seed, **reset_options)
    done, infos, rewards = False, [], []
    while not done:
        obs, reward, done, _, info = env.step(np.array([ratio], dtype=np.float32))
        infos.append(info)
        rewards.append(reward)
    return infos, rewards


@pytest.fixture
def tiny_env():
    env = RoutingEnv(load_scenario(TINY), EnvConfig(beta=0.1))
    yield env
    env.close()


def test_ttt_equals_sumo_statistics_with_insertion_backlog(make_scenario, tmp_path) -> None:
    scenario = load_scenario(make_scenario(tiny_toml(demand=OVERLOAD)))
    stats_file = tmp_path / "stats.xml"
    options = SumoOptions(extra_args=("--statistic-output", str(stats_file)))
    env = RoutingEnv(scenario, EnvConfig(beta=0.1, sumo=options))
    infos, _ = _run(env, 1.0, seed=5)  # everything on the one-lane route 'a'
    env.close()
    final = infos[-1]
    stats = trip_statistics(stats_file)
    assert final["arrived"] == final["vehicles"] == stats["count"]
    assert stats["totalDepartDelay"] > 0.5 * stats["totalTravelTime"]  # backlog matters here
    assert final["ttt"] == pytest.approx(stats["totalTravelTime"] + stats["totalDepartDelay"],
                                         abs=1e-6)
    # the per-interval split of TTT adds up
    assert final["ttt_per_interval"].sum() == pytest.approx(final["ttt"])


def test_ttt_counts_unfinished_vehicles_to_the_cutoff(make_scenario, tmp_path) -> None:
    toml = tiny_toml(demand=OVERLOAD, clearance="clearance = 20")
    scenario = load_scenario(make_scenario(toml))
    trips = tmp_path / "trips.xml"
    env = RoutingEnv(scenario, EnvConfig(beta=0.0, sumo=SumoOptions(
        extra_args=("--tripinfo-output", str(trips)))))
    infos, _ = _run(env, 1.0, seed=1)
    env.close()
    final = infos[-1]
    cutoff = scenario.timing.cutoff
    assert final["end_time"] == cutoff and final["cutoff_reached"]
    assert final["pending_at_end"] > 0 and final["in_system_at_end"] > final["pending_at_end"]
    # hand accounting: schedule from the departure rule, arrivals from SUMO's tripinfo
    arrivals = trip_arrivals(trips)
    expected = 0.0
    for k, n in enumerate(final["demand_counts"][0]):
        for i, sched in enumerate(departure_times(int(n), k * 60, 60)):
            vehicle = f"main.{k}.{i}"
            expected += (arrivals[vehicle][1] if vehicle in arrivals else cutoff) - sched
    assert len(arrivals) == final["arrived"]
    assert final["ttt"] == pytest.approx(expected)


def test_same_seed_identical_different_seed_differs(tiny_env) -> None:
    a, _ = _run(tiny_env, 0.6, seed=11)
    b, _ = _run(tiny_env, 0.6, seed=11)
    c, _ = _run(tiny_env, 0.6, seed=12)
    assert a[-1]["ttt"] == b[-1]["ttt"]
    np.testing.assert_array_equal(a[-1]["arrivals_per_interval"], b[-1]["arrivals_per_interval"])
    assert c[-1]["ttt"] != a[-1]["ttt"]


def test_ratios_are_applied_by_largest_remainder(tiny_env, tmp_path) -> None:
    infos, _ = _run(tiny_env, 0.3, seed=2)
    counts = infos[-1]["demand_counts"][0]
    assert counts.sum() > 40  # random demand, several vehicles per interval
    on_path = np.zeros((len(counts), 2), dtype=int)  # vehicles handed to SUMO per route
    for vehicle, route, _ in tiny_env.session.vehicles:
        on_path[int(vehicle.split(".")[1]), int(route.split("/")[1])] += 1
    for k, n in enumerate(counts):
        assert infos[k]["applied_ratios"]["main"] == pytest.approx([0.3, 0.7])
        assert on_path[k].sum() == n
        # largest remainder: floor(0.3 n) on path 0, one more if its remainder is the larger
        low = int(np.floor(0.3 * n + 1e-9))
        extra = (0.3 * n - low) >= (0.7 * n - np.floor(0.7 * n + 1e-9)) - 1e-9 and \
            low + int(np.floor(0.7 * n + 1e-9)) < n
        assert on_path[k, 0] == low + int(extra), (k, n, on_path[k])


def test_route_split_matches_ratios_in_sumo(make_scenario, tmp_path) -> None:
    scenario = load_scenario(make_scenario())
    trips = tmp_path / "trips.xml"
    options = SumoOptions(extra_args=("--tripinfo-output", str(trips),
                                      "--device.tripinfo.probability", "1"))
    env = RoutingEnv(scenario, EnvConfig(beta=0.0, sumo=options))
    infos, _ = _run(env, 0.25, seed=0, options={"demand": "mean"})
    env.close()
    import xml.etree.ElementTree as ET

    # mean demand: 10, 30, 30, 5 vehicles; 25 % on path 0 by largest remainder: 3, 8, 8, 1
    on_a = {t.get("id") for t in ET.parse(trips).getroot().iter("tripinfo")
            if float(t.get("routeLength")) < 1100}
    per_interval = [sum(1 for v in on_a if v.split(".")[1] == str(k)) for k in range(4)]
    assert per_interval == [3, 8, 8, 1]


def test_incident_increases_ttt(make_scenario) -> None:
    scenario = load_scenario(make_scenario())
    plain = RoutingEnv(scenario, EnvConfig(beta=0.0))
    base, _ = _run(plain, 0.0, seed=4)  # everyone over b1, where the incident happens
    plain.close()
    crashed = RoutingEnv(scenario, EnvConfig(beta=0.0, incidents=("crash",)))
    hit, _ = _run(crashed, 0.0, seed=4)
    crashed.close()
    # b1 at 3 m/s instead of 12 m/s for 170 s: at least tens of seconds per affected vehicle
    assert hit[-1]["ttt"] > base[-1]["ttt"] + 1000
    with pytest.raises(UsageError, match="unknown incident 'nope'"):
        RoutingEnv(scenario, EnvConfig(incidents=("nope",)))


def test_observation_flows_and_speeds(tiny_env) -> None:
    obs, _ = tiny_env.reset(seed=0, options={"demand": "mean"})
    np.testing.assert_array_equal(obs, [0, 0, 0, 1, 1])  # t, flows (a, b1), speeds (a, b1)
    assert tiny_env.observation_space.contains(obs)
    obs, *_ = tiny_env.step(np.array([1.0]))  # 10 vehicles, all via a, in the first 60 s
    assert obs[0] == pytest.approx(0.25)
    # flows are counts * 60 / interval(1 min) / (lanes * 1800): some of the 10 passed a's loop
    passed_a = obs[1] * 1800 / 60
    assert passed_a == pytest.approx(round(passed_a)) and 1 <= round(passed_a) <= 10
    assert obs[2] == 0  # nobody routed over b1
    assert obs[4] == pytest.approx(1.0)  # ... so b1 is empty: free-flow speed
    assert 0.5 < obs[3] <= 1.3  # a's mean speed relative to its limit
    tiny_env.close()


def test_reward_baseline_is_stationary(make_scenario) -> None:
    """Repeating an episode repeats its rewards (nothing drifts between episodes); with Fbar =
    its own F at every interval end each reward is 0 (more in tests/test_reward.py)."""
    scenario = load_scenario(make_scenario())
    env = RoutingEnv(scenario, EnvConfig(beta=0.0))
    infos, rewards = _run(env, 0.5, seed=3)
    _, again = _run(env, 0.5, seed=3)
    env.close()
    assert again == rewards and rewards[0] > 0  # Fbar = 0: F_0 / N
    finished = infos[-1]["finished_per_interval_end"]
    own = RoutingEnv(scenario, EnvConfig(beta=0.0, reward_baseline=tuple(map(float, finished))))
    _, zero = _run(own, 0.5, seed=3)
    own.close()
    np.testing.assert_allclose(zero, 0.0, atol=1e-12)


def test_invalid_actions(tiny_env) -> None:
    tiny_env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN or inf"):
        tiny_env.step(np.array([np.nan]))
    obs, *_ = tiny_env.step(np.array([7.0]))  # clipped to 1: all on path 0
    assert tiny_env.observation_space.contains(obs)
    tiny_env.close()
    with pytest.raises(RuntimeError, match="reset"):
        tiny_env.step(np.array([0.5]))


def test_one_simulation_per_process(tiny_env) -> None:
    tiny_env.reset(seed=0)
    other = SumoSession(tiny_env.scenario)
    with pytest.raises(SimulationError, match="one per process"):
        other.start(seed=0)
    tiny_env.close()
    other.start(seed=0)  # fine once the first one is closed
    other.close()


def test_reserved_sumo_options_are_refused() -> None:
    with pytest.raises(UsageError, match="--seed is set by transrl-sumo"):
        SumoOptions.from_string("--seed 3")
    assert SumoOptions.from_string("--time-to-teleport 100").command_tail()[:2] == [
        "--no-step-log", "true"]


def test_passes_gymnasium_and_sb3_checkers() -> None:
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = gym.make("transrl_sumo/Routing-v0", scenario=str(TINY))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # non-symmetric [0, 1] action box is deliberate
        gym_check(env.unwrapped, skip_render_check=True)
        sb3_check(env.unwrapped, warn=False)
    env.close()


def test_runner_with_named_policies(tiny_env) -> None:
    scenario = tiny_env.scenario
    result = run_episode(tiny_env, make_policy("shortest", scenario), seed=1)
    split = run_episode(tiny_env, make_policy("constant:0.5,0.5", scenario), seed=1)
    assert result.policy == "shortest" and result.arrived == result.vehicles
    assert result.ttt != split.ttt
    with pytest.raises(UsageError):
        make_policy("constant:0.9,0.3", scenario)


def test_uncontrolled_od_keeps_its_baseline_ratios(make_scenario) -> None:
    side = ('[[od]]\nid = "side"\norigin = "in"\ndestination = "out"\n'
            'demand = [300.0, 300.0, 300.0, 300.0]\n'
            'paths = [["in", "a", "out"], ["in", "b1", "b2", "out"]]\n'
            'controlled = false\nbaseline = [0.25, 0.75]\n\n[observe]')
    scenario = load_scenario(make_scenario(tiny_toml(**{"[observe]": side})))
    env = RoutingEnv(scenario, EnvConfig(beta=0.0))
    assert env.action_space.shape == (1,)  # only 'main' is decided
    infos, _ = _run(env, 1.0, seed=0, options={"demand": "mean"})
    env.close()
    on_path = {}
    for _, route, _ in env.session.vehicles:
        on_path[route] = on_path.get(route, 0) + 1
    # mean demand of 'side': 5 per interval, (0.25, 0.75) by largest remainder: (1, 4)
    assert all(info["applied_ratios"]["side"] == [0.25, 0.75] for info in infos)
    assert all(info["applied_ratios"]["main"] == [1.0, 0.0] for info in infos)
    assert (on_path["side/0"], on_path["side/1"]) == (4, 16)
    assert on_path["main/0"] == 75 and "main/1" not in on_path
