"""SUMO's mesoscopic model as the true system: exact TTT, observations, incidents, guidance,
determinism, the scenario's ``[simulation]`` table and ``--sumo-mode`` (real SUMO, tiny net)."""

from __future__ import annotations

import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from tests.conftest import TINY, tiny_toml
from tests.sumo_stats import trip_statistics
from tests.test_reward import _check_identity
from transrl_sumo.cli import main
from transrl_sumo.errors import ScenarioError, UsageError
from transrl_sumo.scenario import load_scenario
from transrl_sumo.scenario.fingerprint import scenario_fingerprint
from transrl_sumo.sumo import EnvConfig, RoutingEnv, SumoOptions, SumoSession
from transrl_sumo.sumo.loader import SumoLoader
from transrl_sumo.sumo.options import simulation_options
from transrl_sumo.sumo_home import sumo_binary

MESO = '\n[simulation]\nmode = "meso"\n'
#: Far above what one lane of 'a' and insertion on 'in' can carry: a long insertion backlog.
OVERLOAD = "demand = [5000.0, 5000.0, 5000.0, 1000.0]"


def _meso(make_scenario, *extra: str, **replace: str):
    return load_scenario(make_scenario(tiny_toml(**replace) + MESO + "".join(extra)))


def _run(env: RoutingEnv, ratio: float, seed: int, **reset_options):
    obs, _ = env.reset(seed=seed, **reset_options)
    observations, infos, done = [obs], [], False
    while not done:
        obs, _, done, _, info = env.step(np.array([ratio], dtype=np.float32))
        observations.append(obs)
        infos.append(info)
    return np.array(observations), infos


def test_scenario_declares_meso_and_sumo_gets_the_options(make_scenario) -> None:
    micro = load_scenario(TINY)
    meso = _meso(make_scenario, "meso_edge_length = 50\nmeso_junction_control = true\n"
                 "meso_tau_ff = 1.7\n")
    assert micro.simulation.mode == "micro" and simulation_options(micro.simulation) == []
    assert simulation_options(meso.simulation) == [
        "--mesosim", "true", "--meso-edgelength", "50", "--meso-junction-control", "true",
        "--meso-lane-queue", "false", "--meso-tauff", "1.7", "--meso-taufj", "1.13",
        "--meso-taujf", "1.73", "--meso-taujj", "1.4"]
    # an override is another scenario for every cache; micro keys are unchanged by it
    assert micro.with_mode("micro") is micro
    assert scenario_fingerprint(micro.with_mode("meso")) != scenario_fingerprint(micro)
    assert scenario_fingerprint(meso.with_mode("micro")) != scenario_fingerprint(meso)


def test_meso_ttt_equals_sumo_statistics_with_insertion_backlog(make_scenario, tmp_path) -> None:
    scenario = _meso(make_scenario, demand=OVERLOAD)
    stats_file = tmp_path / "stats.xml"
    options = SumoOptions(extra_args=("--statistic-output", str(stats_file)))
    env = RoutingEnv(scenario, EnvConfig(beta=0.1, sumo=options))
    _, infos = _run(env, 1.0, seed=5)  # everything on the one-lane route 'a'
    env.close()
    final, stats = infos[-1], trip_statistics(stats_file)
    assert final["arrived"] == final["vehicles"] == stats["count"] > 200
    assert stats["totalDepartDelay"] > 0.3 * stats["totalTravelTime"]  # backlog matters here
    assert final["ttt"] == stats["totalTravelTime"] + stats["totalDepartDelay"]
    assert final["ttt_per_interval"].sum() == pytest.approx(final["ttt"])


def test_meso_ttt_counts_unfinished_vehicles_to_the_cutoff(make_scenario, tmp_path) -> None:
    scenario = _meso(make_scenario, demand=OVERLOAD, clearance="clearance = 20")
    trips = tmp_path / "trips.xml"
    env = RoutingEnv(scenario, EnvConfig(beta=0.0, sumo=SumoOptions(
        extra_args=("--tripinfo-output", str(trips)))))
    _, infos = _run(env, 1.0, seed=1)
    env.close()
    final, cutoff = infos[-1], scenario.timing.cutoff
    assert final["end_time"] == cutoff and final["pending_at_end"] > 0
    arrivals = {t.get("id"): float(t.get("arrival"))
                for t in ET.parse(trips).getroot().iter("tripinfo")}
    expected = sum(arrivals.get(vehicle, cutoff) - depart
                   for vehicle, _, depart in env.session.vehicles)
    assert len(arrivals) == final["arrived"] and final["ttt"] == expected


def test_meso_observations_are_sumo_loop_counts_and_follow_the_policy(make_scenario,
                                                                      tmp_path) -> None:
    scenario = _meso(make_scenario)
    env = RoutingEnv(scenario, EnvConfig(beta=0.0))
    on_a, _ = _run(env, 1.0, seed=0, options={"demand": "mean"})
    on_b, _ = _run(env, 0.0, seed=0, options={"demand": "mean"})
    session = env.session
    env.close()
    # obs = [t, flow a, flow b1, speed a, speed b1]; flow x lanes x 1800 veh/h x 60 s = vehicles
    vehicles_a, vehicles_b = on_a[1:, 1] * 1800 / 60, on_b[1:, 2] * 3600 / 60
    np.testing.assert_allclose(vehicles_a, np.round(vehicles_a), atol=1e-4)
    assert vehicles_a.sum() > 50 and vehicles_b.sum() > 50  # 75 vehicles, most pass by 240 s
    assert np.all(on_a[1:, 2] == 0) and np.all(on_b[1:, 1] == 0)  # nobody on the other route
    np.testing.assert_allclose(on_a[1:, 4], 1.0)  # empty b1: free flow
    assert np.all((on_a[1:, 3] > 0.6) & (on_a[1:, 3] < 1.3))  # a's speed vs its limit
    # the counts are SUMO's own meso loop at mid-length: replay the last episode with the
    # sumo binary and a loop of period = interval writing its file
    routes, loops, out = tmp_path / "routes.xml", tmp_path / "loops.add.xml", tmp_path / "l.xml"
    session.write_route_file(routes)
    middle = scenario.network.edges["b1"].length / 2
    loops.write_text(f'<additional><inductionLoop id="b1" lane="b1_0" pos="{middle:.2f}" '
                     f'period="60" file="{out}"/></additional>')
    subprocess.run([sumo_binary("sumo"), "-n", str(scenario.network.net_file), "-r",
                    str(routes), "-a", str(loops), "--begin", "0", "--step-length", "1",
                    "--seed", "0", "--time-to-teleport", "-1", "--no-step-log", "true",
                    *simulation_options(scenario.simulation)],
                   check=True, capture_output=True)
    entered = [float(i.get("entered")) for i in ET.parse(out).getroot().iter("interval")]
    np.testing.assert_allclose(vehicles_b, entered[:4], atol=1e-4)


def test_meso_flows_grow_with_demand(make_scenario) -> None:
    scenario = _meso(make_scenario)
    env = RoutingEnv(scenario, EnvConfig(beta=0.0))
    low, _ = _run(env, 1.0, seed=0, options={"counts": np.array([[5, 5, 5, 5]])})
    high, _ = _run(env, 1.0, seed=0, options={"counts": np.array([[20, 20, 20, 20]])})
    env.close()
    low, high = low[1:, 1] * 30, high[1:, 1] * 30  # vehicles past a's middle per interval
    assert 15 <= low.sum() <= 20 and 65 <= high.sum() <= 80  # the last pass it after 240 s
    assert np.all(high >= 3 * low) and np.all(low >= 3)


@pytest.mark.parametrize(("queues", "closed"), [("false", "0"), ("true", "1")])
def test_meso_incident_changes_ttt(make_scenario, queues, closed) -> None:
    """The speed drop alone (edge queues, SUMO's default) and with a closed lane (lane
    queues): b1 at 3 m/s instead of 12 for 170 s costs tens of seconds per vehicle."""
    scenario = _meso(make_scenario, f"meso_lane_queue = {queues}\n",
                     lanes_closed=f"lanes_closed = {closed}")
    ttt = []
    for incidents in ((), ("crash",)):
        env = RoutingEnv(scenario, EnvConfig(beta=0.0, incidents=incidents))
        ttt.append(_run(env, 0.0, seed=4)[1][-1]["ttt"])  # everyone over b1
        env.close()
    assert ttt[1] > ttt[0] + 1000


def test_meso_lane_closure_needs_lane_queues(make_scenario) -> None:
    """A closed lane without a speed drop: SUMO's meso ignores it with edge queues
    (eclipse-sumo/sumo#2622, so the env refuses that), with lane queues it
    takes capacity away: TTT grows."""
    ttt = {}
    for queues in ("true", "false"):
        scenario = _meso(make_scenario, f"meso_lane_queue = {queues}\n",
                         demand="demand = [3000.0, 3000.0, 0.0, 0.0]", speed="speed = 12.0",
                         start="start = 0", end="end = 240")
        for incidents in ((), (scenario.incident("crash"),)):
            session = SumoSession(scenario)
            session.start(seed=4, incidents=incidents)
            session.insert_interval(0, [50], [[0.0, 1.0]])  # all over b1
            session.insert_interval(1, [50], [[0.0, 1.0]])
            session.advance(scenario.timing.cutoff, stop_when_done=True)
            session.close()
            ttt[queues, bool(incidents)] = session.ledger.ttt
    assert ttt["true", True] > ttt["true", False] + 500
    assert ttt["false", True] == ttt["false", False]  # SUMO ignores the closed lane
    with pytest.raises(UsageError, match="closes lanes, which SUMO's meso model ignores"):
        RoutingEnv(scenario, EnvConfig(incidents=("crash",)))


def test_meso_same_seed_same_result(make_scenario) -> None:
    env = RoutingEnv(_meso(make_scenario), EnvConfig(beta=0.1))
    obs_a, a = _run(env, 0.6, seed=11)
    obs_b, b = _run(env, 0.6, seed=11)
    _, c = _run(env, 0.6, seed=12)
    env.close()
    assert a[-1]["ttt"] == b[-1]["ttt"] != c[-1]["ttt"]
    np.testing.assert_array_equal(obs_a, obs_b)


def test_meso_reward_measures_vehicles_in_system(make_scenario, tmp_path) -> None:
    """As in micro (tests/test_reward.py): F_k and the vehicles in the system at every
    interval end from SUMO's tripinfo; return x N = sum (S_k - Fbar_k) - sum I_k."""
    for info in _check_identity(_meso(make_scenario), (1.0, 0.5), tmp_path):
        assert not info["cutoff_reached"]


def test_guided_vehicles_follow_their_paths_in_meso(make_scenario, tmp_path) -> None:
    scenario = _meso(make_scenario)
    routes = tmp_path / "vehroutes.xml"
    env = RoutingEnv(scenario, EnvConfig(beta=0.1, sumo=SumoOptions(
        extra_args=("--vehroute-output", str(routes)))))
    _, infos = _run(env, 0.3, seed=2)
    env.close()
    driven = {v.get("id"): tuple(v.find("route").get("edges").split())
              for v in ET.parse(routes).getroot().iter("vehicle")}
    paths = scenario.od("main").paths
    assert len(driven) == infos[-1]["vehicles"] == len(env.session.vehicles)
    for vehicle, route, _ in env.session.vehicles:
        assert driven[vehicle] == paths[int(route.split("/")[1])]
    on_b = sum(route == "main/1" for _, route, _ in env.session.vehicles)
    assert on_b == pytest.approx(0.7 * len(driven), abs=4)  # 70 % on path 1, per interval


def test_meso_loader_ttt_equals_an_env_episode(make_scenario) -> None:
    scenario = _meso(make_scenario)
    counts = np.array([[10, 30, 30, 5]])
    ratios = [np.tile([0.4, 0.6], (4, 1))]
    loading = SumoLoader(scenario, seed=0).load(counts, ratios)
    env = RoutingEnv(scenario, EnvConfig(beta=0.0))
    _, infos = _run(env, 0.4, seed=0, options={"counts": counts})
    env.close()
    assert loading.ttt == infos[-1]["ttt"]
    out = scenario.used_links.index("out")
    assert loading.exited[-1, out] == 75  # every vehicle left the destination edge


@pytest.mark.parametrize(("table", "message"), [
    ('mode = "mesa"', "simulation.mode must be 'micro' or 'meso', got 'mesa'"),
    ("mode = 3", "simulation.mode must be 'micro' or 'meso', got 3"),
    ('mode = "micro"\nmeso_edge_length = 50', 'simulation.meso_edge_length only applies with '
     'mode = "meso"'),
    ("meso_lane_queue = true", 'simulation.meso_lane_queue only applies with mode = "meso"'),
    ('mode = "meso"\nmeso_edge_length = 5', "simulation.meso_edge_length must be in [10, 10000] "
     "m, got 5"),
    ('mode = "meso"\nmeso_junction_control = "yes"',
     "simulation.meso_junction_control must be true or false"),
    ('mode = "meso"\nmeso_tau_jj = 0', "simulation.meso_tau_jj must be positive, got 0"),
    ('mode = "meso"\nmeso_tau_ff = 20', "simulation.meso_tau_ff must be in [0.1, 10] s, got 20"),
    ('mode = "meso"\nmeso_tauff = 1.2', "simulation: unknown key 'meso_tauff' (allowed: "
     "meso_edge_length, meso_junction_control, meso_lane_queue, meso_tau_ff, meso_tau_fj, "
     "meso_tau_jf, meso_tau_jj, mode)"),
])
def test_bad_simulation_table_is_one_line_exit_2(make_scenario, capsys, table, message) -> None:
    directory = make_scenario(tiny_toml() + f"\n[simulation]\n{table}\n")
    with pytest.raises(ScenarioError, match="scenario.toml: "):
        load_scenario(directory)
    assert main(["simulate", str(directory)]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [f"transrl-sumo: error: {directory / 'scenario.toml'}: {message}"]


def test_cli_sumo_mode_overrides_the_scenario(tmp_path, capsys) -> None:
    stats = tmp_path / "stats.xml"
    assert main(["simulate", str(TINY), "--sumo-mode", "meso", "--json", "--sumo-args",
                 f"--statistic-output {stats}"]) == 0
    import json

    episode = json.loads(capsys.readouterr().out)
    totals = trip_statistics(stats)
    assert episode["ttt"] == totals["totalTravelTime"] + totals["totalDepartDelay"]
    assert main(["simulate", str(TINY), "--sumo-mode", "mesa"]) == 2
    assert "--sumo-mode: invalid choice: 'mesa'" in capsys.readouterr().err


def test_evaluate_in_meso_gives_sumo_statistics_and_is_another_evaluation(tmp_path,
                                                                          capsys) -> None:
    """``evaluate --sumo-mode meso``: the episode's TTT is the meso env's and SUMO's own
    totalTravelTime + totalDepartDelay; the same evaluation in micro into the same directory
    reuses none of its episodes."""
    import json

    import pandas as pd

    out = tmp_path / "evaluation"
    argv = ["evaluate", str(TINY), "--policies", "shortest", "--episodes", "1", "--seed",
            "5", "--beta", "0.1", "--workers", "1", "--out", str(out)]
    assert main([*argv, "--sumo-mode", "meso"]) == 0
    assert "SUMO meso" in capsys.readouterr().out  # the summary's title
    meso = pd.read_csv(out / "episodes.csv").iloc[0]
    assert json.loads((out / "evaluation.json").read_text())["sumo_mode"] == "meso"
    stats_file = tmp_path / "stats.xml"
    env = RoutingEnv(load_scenario(TINY).with_mode("meso"), EnvConfig(beta=0.1, sumo=SumoOptions(
        extra_args=("--statistic-output", str(stats_file)))))
    _, infos = _run(env, 1.0, seed=5)  # shortest = action 1: everyone on 'a'
    env.close()
    stats = trip_statistics(stats_file)
    assert meso["ttt"] == infos[-1]["ttt"] == stats["totalTravelTime"] + stats["totalDepartDelay"]
    assert meso["arrived"] == meso["vehicles"] == stats["count"] > 50
    assert main(argv) == 0  # micro (the scenario's own): another evaluation
    capsys.readouterr()
    assert len((out / "episode_log.jsonl").read_text().splitlines()) == 2
    micro = pd.read_csv(out / "episodes.csv").iloc[0]
    assert micro["vehicles"] == meso["vehicles"] and micro["ttt"] != meso["ttt"]
    assert main([*argv, "--sumo-mode", "micro"]) == 0  # the scenario's own mode = no flag
    capsys.readouterr()
    assert len((out / "episode_log.jsonl").read_text().splitlines()) == 2
