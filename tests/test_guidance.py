"""En-route guidance (``[guidance] mode = "en-route"``): real SUMO, micro and meso.

tests/data/guidance: the tiny diverge/merge behind a shared edge, paths
``in pre a out`` and ``in pre b1 b2 out``; the decision edge is ``pre`` (298 m at 20 m/s).
SUMO's own records are the references: ``--statistic-output`` for TTT, ``--vehroute-output``
(exit times, replaced routes) for the paths driven and when vehicles reached ``pre``.
"""

from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import TINY
from tests.sumo_stats import trip_statistics
from tests.test_reward import _check_identity
from transrl_sumo.actions import largest_remainder, next_path
from transrl_sumo.cli import main
from transrl_sumo.errors import ScenarioError, UsageError
from transrl_sumo.scenario import load_scenario, resolve_scenario
from transrl_sumo.scenario.fingerprint import scenario_fingerprint
from transrl_sumo.sumo import EnvConfig, RoutingEnv, SumoOptions
from transrl_sumo.sumo.loader import SumoLoader

GUIDANCE = Path(__file__).parent / "data" / "guidance"
MODES = ("micro", "meso")
PATHS = (("in", "pre", "a", "out"), ("in", "pre", "b1", "b2", "out"))


def _copy(tmp_path: Path, toml: str | None = None, name: str = "g") -> Path:
    directory = tmp_path / name
    shutil.copytree(GUIDANCE, directory)
    if toml is not None:
        (directory / "scenario.toml").write_text(toml)
    return directory


def _toml(old: str, new: str) -> str:
    text = (GUIDANCE / "scenario.toml").read_text()
    assert text.count(old) == 1
    return text.replace(old, new)


def _run(env: RoutingEnv, ratios, seed: int, **reset_options) -> tuple[np.ndarray, list[dict]]:
    """One episode; ``ratios``: the path-0 ratio of every interval (or one for all)."""
    obs, _ = env.reset(seed=seed, **reset_options)
    ratios = np.broadcast_to(np.asarray(ratios, dtype=np.float32),
                             (env.scenario.timing.intervals,))
    observations, infos, done, k = [obs], [], False, 0
    while not done:
        obs, _, done, _, info = env.step(ratios[k:k + 1])
        observations.append(obs)
        infos.append(info)
        k += 1
    return np.array(observations), infos


def _driven(vehroutes: Path) -> dict[str, tuple[tuple[str, ...], list[float], ET.Element | None]]:
    """vehicle -> (edges driven, exit times, the replaced route or None) from SUMO's
    ``--vehroute-output``."""
    driven = {}
    for vehicle in ET.parse(vehroutes).getroot().iter("vehicle"):
        routes = vehicle.findall("routeDistribution/route") or [vehicle.find("route")]
        last = routes[-1]
        driven[vehicle.get("id")] = (tuple(last.get("edges").split()),
                                     [float(t) for t in last.get("exitTimes").split()],
                                     routes[0] if len(routes) > 1 else None)
    return driven


def _vehroute_env(scenario, tmp_path: Path, beta: float = 0.1) -> tuple[RoutingEnv, Path]:
    routes = tmp_path / f"vehroutes-{scenario.simulation.mode}.xml"
    return RoutingEnv(scenario, EnvConfig(beta=beta, sumo=SumoOptions(
        extra_args=("--vehroute-output", str(routes), "--vehroute-output.exit-times",
                    "true")))), routes


def test_decision_edges_are_where_the_paths_split(tmp_path) -> None:
    guidance, tiny = load_scenario(GUIDANCE), load_scenario(TINY)
    assert guidance.guidance.en_route and guidance.en_route_ods == (0,)
    assert guidance.ods[0].decision_index == 1 and guidance.ods[0].decision_edge == "pre"
    assert tiny.ods[0].decision_edge == "in" and tiny.with_guidance("en-route").en_route_ods == ()
    corridor = resolve_scenario("corridor").with_guidance("en-route")
    assert [od.decision_edge for od in corridor.ods] == ["2_4", "14_3"]
    assert corridor.en_route_ods == (0, 1)
    assert resolve_scenario("corridor").en_route_ods == ()  # departure: the default
    uncontrolled = _copy(tmp_path, _toml("[observe]", "controlled = false\n\n[observe]"))
    assert load_scenario(uncontrolled).en_route_ods == ()  # uncontrolled: at departure


def test_sequential_split_is_largest_remainder_so_far() -> None:
    """Two paths: after every vehicle the counts are the largest-remainder split of the
    vehicles so far; four paths (this split): within one vehicle of m r_p."""
    for r0 in np.linspace(0.0, 1.0, 21):
        ratios, assigned = np.array([r0, 1.0 - r0]), np.zeros(2, dtype=np.int64)
        for m in range(1, 41):
            assigned[next_path(assigned, ratios)] += 1
            np.testing.assert_array_equal(assigned, largest_remainder(m, ratios))
    ratios, assigned = np.array([0.5, 0.3, 0.2, 0.0]), np.zeros(4, dtype=np.int64)
    for m in range(1, 101):
        assigned[next_path(assigned, ratios)] += 1
        assert np.all(np.abs(assigned - m * ratios) < 1) and assigned[3] == 0
    np.testing.assert_array_equal(assigned, [50, 30, 20, 0])
    assert [next_path(np.array(a), np.array([0.5, 0.5])) for a in ([0, 0], [1, 0])] == [0, 1]


@pytest.mark.parametrize("mode", MODES)
def test_en_route_ttt_equals_sumo_statistics(tmp_path, mode) -> None:
    """With an insertion backlog: TTT = SUMO's totalTravelTime + totalDepartDelay."""
    directory = _copy(tmp_path, _toml("demand = [600.0, 1800.0, 1800.0, 300.0]",
                                      "demand = [9000.0, 9000.0, 3000.0, 1000.0]"))
    scenario = load_scenario(directory).with_mode(mode)
    stats_file = tmp_path / "stats.xml"
    env = RoutingEnv(scenario, EnvConfig(beta=0.1, sumo=SumoOptions(
        extra_args=("--statistic-output", str(stats_file)))))
    _, infos = _run(env, 0.4, seed=5)
    env.close()
    final, stats = infos[-1], trip_statistics(stats_file)
    assert final["arrived"] == final["vehicles"] == stats["count"] > 200
    assert stats["totalDepartDelay"] > 0.1 * stats["totalTravelTime"]  # a real backlog
    assert final["ttt"] == stats["totalTravelTime"] + stats["totalDepartDelay"]
    assert final["ttt_per_interval"].sum() == pytest.approx(final["ttt"])
    decisions = env.session.guidance.decisions
    assert len(decisions) == final["vehicles"]  # every vehicle was guided at 'pre'
    assert max(s for _, s, _ in decisions) >= scenario.timing.horizon  # backlog: after it


@pytest.mark.parametrize("mode", MODES)
def test_en_route_reward_measures_vehicles_in_system(tmp_path, mode) -> None:
    """The reward identity of tests/test_reward.py holds with en-route guidance."""
    scenario = load_scenario(GUIDANCE).with_mode(mode)
    for info in _check_identity(scenario, (1.0, 0.5), tmp_path):
        assert not info["cutoff_reached"]


@pytest.mark.parametrize("mode", MODES)
def test_vehicles_drive_their_assigned_paths(tmp_path, mode) -> None:
    """SUMO's vehroute record: every vehicle departed on the prefix 'in pre', replaced it on
    'pre' when the session saw it there, and drove the path the session gave it."""
    scenario = load_scenario(GUIDANCE).with_mode(mode)
    env, routes = _vehroute_env(scenario, tmp_path)
    _, infos = _run(env, 0.3, seed=2)
    env.close()
    driven, session = _driven(routes), env.session
    decided = {v: (s, p) for v, s, p in session.guidance.decisions}
    assert len(driven) == len(decided) == infos[-1]["vehicles"] == len(session.vehicles)
    for vehicle, route, _ in session.vehicles:
        edges, exits, replaced = driven[vehicle]
        second, path = decided[vehicle]
        assert route == f"main/{path}" and edges == PATHS[path]
        assert 0 <= second - exits[0] <= 1  # reached 'pre' after leaving 'in' (its junction)
        assert replaced.get("edges").split() == ["in", "pre"]
        assert replaced.get("replacedOnEdge") == "pre"
        assert float(replaced.get("replacedAtTime")) == second + 1
    on_b = sum(path for _, path in decided.values())
    assert on_b == pytest.approx(0.7 * len(driven), abs=4)  # 70 % on path 1, per interval


def _expected_path0(m: int, r0: float) -> int:
    """Largest remainder of m vehicles over (r0, 1 - r0), by hand: floor(r0 m) plus the
    leftover vehicle if path 0's remainder is at least path 1's (ties: path 0)."""
    low, high = int(np.floor(r0 * m + 1e-9)), int(np.floor((1 - r0) * m + 1e-9))
    extra = low + high < m and (r0 * m - low) >= ((1 - r0) * m - high) - 1e-9
    return low + int(extra)


@pytest.mark.parametrize("mode", MODES)
def test_ratios_apply_in_the_interval_vehicles_reach_the_decision_edge(tmp_path, mode) -> None:
    """Path-0 ratios 0.25, 0.5, 1, 0 per interval (mean demand: 10, 30, 30, 5 departures).
    Counted from SUMO's vehroute output, grouped by the interval in which each vehicle
    reached 'pre' (it left 'in' then, the junction taking at most one step): path 0 gets the
    largest-remainder share of that interval's vehicles, whatever their departure interval;
    after the horizon the last interval's ratios go on."""
    scenario = load_scenario(GUIDANCE).with_mode(mode)
    env, routes = _vehroute_env(scenario, tmp_path, beta=0.0)
    ratios = (0.25, 0.5, 1.0, 0.0)
    _run(env, ratios, seed=0, options={"demand": "mean"})
    env.close()
    driven = _driven(routes)
    reached = {v: s for v, s, _ in env.session.guidance.decisions}
    departed = {v: int(v.split(".")[1]) for v in reached}  # main.{k}.{j}
    counts = np.zeros((4, 2), dtype=int)
    late = 0
    for vehicle, (edges, exits, _) in driven.items():
        assert 0 <= reached[vehicle] - exits[0] <= 1
        k = min(reached[vehicle] // 60, 3)
        counts[k, PATHS.index(edges)] += 1
        late += k != departed[vehicle]
    assert counts.sum() == 75 and late >= 5  # some departed in one interval, reached in the next
    for k, r0 in enumerate(ratios):
        m = counts[k].sum()
        assert m > 0 and counts[k, 0] == _expected_path0(m, r0), (k, counts[k])
    assert counts[2, 1] == 0 and counts[3, 0] == 0
    # ... and in the order of arrival at 'pre', the running counts of each interval are the
    # largest-remainder split of the vehicles so far (two paths)
    for k, r0 in enumerate(ratios):
        in_k = [p for v, s, p in env.session.guidance.decisions if min(s // 60, 3) == k]
        running = np.cumsum(np.array(in_k) == 0)
        assert list(running) == [_expected_path0(m, r0) for m in range(1, len(in_k) + 1)]


@pytest.mark.parametrize("mode", MODES)
def test_identical_to_departure_when_paths_split_at_the_origin(mode) -> None:
    """tiny's paths split at the origin 'in': en-route mode guides nobody en route and gives
    exactly the departure episode."""
    results = []
    for guidance in ("departure", "en-route"):
        scenario = load_scenario(TINY).with_mode(mode).with_guidance(guidance)
        env = RoutingEnv(scenario, EnvConfig(beta=0.1))
        observations, infos = _run(env, (0.3, 0.8, 0.5, 0.1), seed=4)
        env.close()
        assert env.session.guidance is None
        results.append((observations, infos, list(env.session.vehicles)))
    (obs_a, infos_a, vehicles_a), (obs_b, infos_b, vehicles_b) = results
    np.testing.assert_array_equal(obs_a, obs_b)
    assert vehicles_a == vehicles_b and len(vehicles_a) > 40
    assert [i["ttt"] for i in infos_a] == [i["ttt"] for i in infos_b]
    np.testing.assert_array_equal(infos_a[-1]["finished_per_interval_end"],
                                  infos_b[-1]["finished_per_interval_end"])


@pytest.mark.parametrize("mode", MODES)
def test_same_seed_same_episode(mode) -> None:
    env = RoutingEnv(load_scenario(GUIDANCE).with_mode(mode), EnvConfig(beta=0.1))
    runs = []
    for seed in (7, 7, 8):
        observations, infos = _run(env, (0.2, 0.7, 0.4, 0.9), seed=seed)
        runs.append((observations, infos[-1]["ttt"], list(env.session.guidance.decisions)))
    env.close()
    (obs_a, ttt_a, dec_a), (obs_b, ttt_b, dec_b), (_, ttt_c, dec_c) = runs
    np.testing.assert_array_equal(obs_a, obs_b)
    assert ttt_a == ttt_b != ttt_c and dec_a == dec_b != dec_c


def test_en_route_differs_from_departure_where_paths_share_a_prefix() -> None:
    """Same seed and ratios: the vehicles get their paths at 'pre', not at departure (the
    guidance scenario's own mode vs the departure override)."""
    ttt, paths = {}, {}
    for guidance in ("departure", "en-route"):
        scenario = load_scenario(GUIDANCE).with_guidance(guidance)
        env = RoutingEnv(scenario, EnvConfig(beta=0.0))
        _, infos = _run(env, (0.25, 0.5, 1.0, 0.0), seed=0, options={"demand": "mean"})
        env.close()
        ttt[guidance] = infos[-1]["ttt"]
        paths[guidance] = {v: r for v, r, _ in env.session.vehicles}
    # departure: interval 2's departures all on path 0; en route some of them reached 'pre'
    # in interval 3 and took path 1
    late = [v for v in paths["en-route"] if v.startswith("main.2.")
            and paths["en-route"][v] == "main/1"]
    assert late and all(paths["departure"][v] == "main/0" for v in late)
    assert ttt["departure"] != ttt["en-route"]


def test_sumo_loader_ttt_equals_an_en_route_env_episode() -> None:
    """The DTA's SUMO loader runs the same en-route episode (and reads the rerouted
    vehicles' routes from SUMO's vehroute output)."""
    scenario = load_scenario(GUIDANCE)
    counts = np.array([[10, 30, 30, 5]])
    loading = SumoLoader(scenario, seed=0).load(counts, [np.tile([0.4, 0.6], (4, 1))])
    env = RoutingEnv(scenario, EnvConfig(beta=0.0))
    _, infos = _run(env, 0.4, seed=0, options={"counts": counts})
    env.close()
    assert loading.ttt == infos[-1]["ttt"]
    assert loading.exited[-1, scenario.used_links.index("out")] == 75
    assert loading.exited[-1, scenario.used_links.index("b1")] == pytest.approx(45, abs=2)


def test_fingerprint_changes_only_with_an_override() -> None:
    tiny, guidance = load_scenario(TINY), load_scenario(GUIDANCE)
    assert scenario_fingerprint(tiny.with_guidance("en-route")) != scenario_fingerprint(tiny)
    assert scenario_fingerprint(guidance.with_guidance("departure")) != \
        scenario_fingerprint(guidance)
    assert tiny.with_guidance("departure") is tiny and guidance.with_guidance(None) is guidance


@pytest.mark.parametrize(("table", "message"), [
    ('mode = "enroute"', "guidance.mode must be 'departure' or 'en-route', got 'enroute'"),
    ("mode = 1", "guidance.mode must be 'departure' or 'en-route', got 1"),
    ('where = "pre"', "guidance: unknown key 'where' (allowed: mode)"),
])
def test_bad_guidance_table_is_one_line_exit_2(tmp_path, capsys, table, message) -> None:
    directory = _copy(tmp_path, _toml('mode = "en-route"', table))
    with pytest.raises(ScenarioError, match="scenario.toml: "):
        load_scenario(directory)
    assert main(["simulate", str(directory)]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [f"transrl-sumo: error: {directory / 'scenario.toml'}: {message}"]


def test_too_short_decision_edge_is_one_line_exit_2(tmp_path, capsys) -> None:
    """'pre' of 30 m at 20 m/s (1.5 s): a vehicle could pass it between two steps."""
    directory = _copy(tmp_path)
    nodes = directory / "guidance.nod.xml"
    nodes.write_text(nodes.read_text().replace('id="n1" x="300"', 'id="n1" x="570"'))
    problem = ("od 'main': decision edge 'pre' (where its paths split) is 28.34 m long, "
               "shorter than 2 s at its speed limit (40 m): en-route guidance could miss "
               "vehicles there (use guidance mode \"departure\")")
    assert main(["simulate", str(directory)]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"transrl-sumo: error: {directory / 'scenario.toml'}: guidance.mode = \"en-route\": "
        f"{problem}"]
    (directory / "scenario.toml").write_text(_toml('mode = "en-route"', 'mode = "departure"'))
    with pytest.raises(UsageError, match="decision edge 'pre'"):
        load_scenario(directory).with_guidance("en-route")
    assert main(["simulate", str(directory), "--guidance", "en-route"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"transrl-sumo: error: --guidance en-route: scenario 'guidance': {problem}"]


def test_cli_guidance_override(tmp_path, capsys) -> None:
    """``simulate --guidance`` as ``--sumo-mode``: TTT still equals SUMO's statistics."""
    import json

    stats = tmp_path / "stats.xml"
    assert main(["simulate", str(GUIDANCE), "--guidance", "en-route", "--sumo-mode", "meso",
                 "--json", "--sumo-args", f"--statistic-output {stats}"]) == 0
    episode = json.loads(capsys.readouterr().out)
    totals = trip_statistics(stats)
    assert episode["ttt"] == totals["totalTravelTime"] + totals["totalDepartDelay"]
    assert main(["simulate", str(GUIDANCE), "--guidance", "vms"]) == 2
    assert "--guidance: invalid choice: 'vms'" in capsys.readouterr().err
