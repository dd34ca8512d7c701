"""The shared cache: one key recipe, entries verified on read and healed, safe concurrent writes."""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import TINY
from transrl_sumo.assignment import SOLUTIONS, AssignmentSpec, _cache_key, solve_assignment
from transrl_sumo.cache import (
    CACHE_ENV,
    cache_key,
    cache_root,
    entry_path,
    file_digest,
    read_json,
    update_json,
    write_json,
)
from transrl_sumo.cli import main
from transrl_sumo.errors import ScenarioError, UsageError
from transrl_sumo.policies.ue_reference import (
    UE_EPISODES,
    cached_ttt_per_seed,
    ue_cache_key,
    ue_ttt_per_seed,
)
from transrl_sumo.scenario import bundled_networks, load_scenario, resolve_scenario

ROOT = Path(__file__).resolve().parents[1]


def _warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]


# --------------------------------------------------------------------------- keys


def test_one_key_recipe_is_canonical_and_separates_kinds() -> None:
    key = cache_key("solutions", {"b": [1, 2], "a": {"y": 0.1, "x": None}})
    assert key == cache_key("solutions", {"a": {"x": None, "y": 0.1}, "b": (1, 2)})
    assert len(key) == 32 and int(key, 16) >= 0
    assert key != cache_key("ue_episodes", {"b": [1, 2], "a": {"y": 0.1, "x": None}})
    assert key != cache_key("solutions", {"b": [1, 2], "a": {"y": 0.2, "x": None}})
    with pytest.raises(ValueError, match="lower-case identifier"):
        cache_key("../nets", {})


def test_json_entry_round_trip_and_envelope_check() -> None:
    key = cache_key("ue_episodes", {"test": "round trip"})
    write_json("ue_episodes", key, {"7": 12.5})
    assert read_json("ue_episodes", key, dict) == {"7": 12.5}
    stored = json.loads(entry_path("ue_episodes", key).read_text())
    assert stored == {"format": 1, "kind": "ue_episodes", "key": key, "data": {"7": 12.5}}
    other = cache_key("ue_episodes", {"test": "other"})
    shutil.copy(entry_path("ue_episodes", key), entry_path("ue_episodes", other))
    assert read_json("ue_episodes", other, dict) is None  # an entry copied under a wrong key
    assert not entry_path("ue_episodes", other).exists()


# --------------------------------------------------------------------------- nets


@pytest.mark.parametrize("damage", ["truncate", "drop hash"])
def test_damaged_network_is_rebuilt_with_one_warning(make_scenario, caplog, damage) -> None:
    directory = make_scenario()
    first = load_scenario(directory)
    net = first.network.net_file
    if damage == "truncate":
        net.write_bytes(net.read_bytes()[: net.stat().st_size // 2])
    else:
        net.with_name(net.name + ".sha256").unlink()
    with caplog.at_level(logging.WARNING):
        second = load_scenario(directory)
        third = load_scenario(directory)
    messages = _warnings(caplog)
    assert len(messages) == 1, messages
    assert "rebuilding damaged cache entry" in messages[0] and str(net) in messages[0]
    assert "\n" not in messages[0]
    assert second.network.net_file == third.network.net_file == net
    assert net.with_name(net.name + ".sha256").read_text().strip() == file_digest(net)
    assert second.network.edges == first.network.edges


def test_concurrent_builds_of_one_network_agree(make_scenario, tmp_path) -> None:
    directory = make_scenario()
    edges = directory / "tiny.edg.xml"  # sources no other test has built
    edges.write_text(edges.read_text().replace('speed="12"', 'speed="12.5"'))
    script = f"""
        from transrl_sumo.scenario.build import build_network, find_sources
        {_BARRIER}
        print(build_network(find_sources(Path({str(directory)!r}))))
    """
    outputs = _run_together(script, tmp_path, 2)
    paths = {Path(line.strip()) for line in outputs}
    assert len(paths) == 1, outputs
    net = paths.pop()
    assert sorted(p.name for p in net.parent.iterdir()) == [
        "network.net.xml", "network.net.xml.lock", "network.net.xml.sha256"]
    assert net.with_name(net.name + ".sha256").read_text().strip() == file_digest(net)
    assert load_scenario(directory).network.net_file == net


# --------------------------------------------------------------------------- solutions


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _garbage(path: Path) -> None:
    path.write_bytes(b"\x00\xff not json at all")


def _drop_an_interval(path: Path) -> None:
    entry = json.loads(path.read_text())
    entry["data"]["ratios"][0] = entry["data"]["ratios"][0][:-1]
    path.write_text(json.dumps(entry))


@pytest.mark.parametrize("damage", [_truncate, _garbage, _drop_an_interval],
                         ids=["truncated", "garbage", "wrong shape"])
def test_damaged_solution_is_solved_again(caplog, damage) -> None:
    scenario = load_scenario(TINY)
    spec = AssignmentSpec(method="so", model="ctm", max_iterations=7, dt=2.0)
    first = solve_assignment(scenario, spec)
    path = entry_path(SOLUTIONS, _cache_key(scenario, spec))
    assert path.is_file()
    damage(path)
    with caplog.at_level(logging.WARNING):
        healed = solve_assignment(scenario, spec)
        again = solve_assignment(scenario, spec)
    messages = _warnings(caplog)
    assert len(messages) == 1 and str(path) in messages[0] and "\n" not in messages[0], messages
    assert not healed.from_cache and again.from_cache
    for a, b, c in zip(first.ratios, healed.ratios, again.ratios, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
    assert healed.ttt == again.ttt == first.ttt


# --------------------------------------------------------------------------- ue_episodes


def test_ue_entry_simulates_only_missing_seeds_and_heals() -> None:
    key = ue_cache_key(load_scenario(TINY), beta=0.123, sumo_iterations=2)
    calls: list[list[int]] = []

    def simulate(missing: list[int]) -> dict[int, float]:
        calls.append(list(missing))
        return {s: 100.0 + s for s in missing}

    assert cached_ttt_per_seed(key, [1, 2, 3], simulate) == {1: 101.0, 2: 102.0, 3: 103.0}
    assert cached_ttt_per_seed(key, [3, 4, 3], simulate) == {3: 103.0, 4: 104.0}
    assert calls == [[1, 2, 3], [4]]
    _truncate(entry_path(UE_EPISODES, key))
    assert cached_ttt_per_seed(key, [4, 1], simulate) == {4: 104.0, 1: 101.0}
    assert calls[-1] == [4, 1]  # all recomputed: the damaged entry was dropped
    entry = json.loads(entry_path(UE_EPISODES, key).read_text())
    entry["data"]["4"] = -1.0  # a TTT cannot be negative
    entry_path(UE_EPISODES, key).write_text(json.dumps(entry))
    assert cached_ttt_per_seed(key, [1], simulate) == {1: 101.0}
    assert calls[-1] == [1]


def test_real_ue_reference_heals_a_truncated_entry(caplog) -> None:
    scenario = load_scenario(TINY)
    first = ue_ttt_per_seed(scenario, [5], beta=0.05, sumo_iterations=1)
    path = entry_path(UE_EPISODES, ue_cache_key(scenario, 0.05, 1))
    _truncate(path)
    with caplog.at_level(logging.WARNING):
        healed = ue_ttt_per_seed(scenario, [5], beta=0.05, sumo_iterations=1)
    messages = _warnings(caplog)
    assert len(messages) == 1 and str(path) in messages[0], messages
    assert healed == first and first[5] > 0
    assert json.loads(path.read_text())["data"] == {"5": first[5]}


def test_concurrent_updates_keep_every_seed(tmp_path) -> None:
    key = cache_key(UE_EPISODES, {"test": "concurrent", "pid": os.getpid()})
    script = f"""
        import time
        from transrl_sumo.cache import update_json
        {_BARRIER}
        def add(seed):
            def update(current):
                time.sleep(0.003)  # widen the read-modify-write window
                return {{**(current or {{}}), str(seed): float(seed)}}
            return update
        for j in range(20):
            update_json({UE_EPISODES!r}, {key!r}, add(1000 * WORKER + j), dict)
        print("done")
    """
    assert _run_together(script, tmp_path, 2) == ["done\n", "done\n"]
    stored = read_json(UE_EPISODES, key, dict)
    expected = {str(1000 * w + j): float(1000 * w + j) for w in range(2) for j in range(20)}
    assert stored == expected
    assert update_json(UE_EPISODES, key, lambda current: {**current, "x": 1.0}, dict) \
        == {**expected, "x": 1.0}


# Waits until every worker has started, so that their work overlaps.
_BARRIER = """
        import sys, time
        from pathlib import Path
        WORKER, WORKERS, GATE = int(sys.argv[1]), int(sys.argv[2]), Path(sys.argv[3])
        (GATE / f"ready{WORKER}").touch()
        while len(list(GATE.glob("ready*"))) < WORKERS:
            time.sleep(0.001)
"""


def _run_together(script: str, tmp_path: Path, workers: int) -> list[str]:
    """Run ``script`` in ``workers`` processes at once; their stdout, in worker order."""
    gate = tmp_path / "gate"
    gate.mkdir()
    code = textwrap.dedent(script)
    processes = [subprocess.Popen([sys.executable, "-c", code, str(w), str(workers), str(gate)],
                                  cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True) for w in range(workers)]
    outputs = []
    for process in processes:
        out, err = process.communicate(timeout=120)
        assert process.returncode == 0, err
        outputs.append(out)
    return outputs


# --------------------------------------------------------------------------- bad settings


@pytest.mark.parametrize("under", [False, True], ids=["file", "under a file"])
def test_cache_variable_pointing_at_a_file_is_one_line_error(monkeypatch, tmp_path, capsys,
                                                             under) -> None:
    file = tmp_path / "not-a-dir"
    file.write_text("x")
    target = file / "cache" if under else file
    monkeypatch.setenv(CACHE_ENV, str(target))
    with pytest.raises(UsageError) as info:
        cache_root()
    message = str(info.value)
    assert message.startswith(f"{CACHE_ENV}={target}: ") and "\n" not in message
    assert ("lies under the file" if under else "is a file, not a directory") in message
    assert main(["simulate", str(TINY)]) == 2
    err = capsys.readouterr().err
    assert err == f"transrl-sumo: error: {message}\n"


def test_broken_bundled_network_is_skipped_with_one_notice(monkeypatch, tmp_path, caplog,
                                                           capsys) -> None:
    root = tmp_path / "networks"
    shutil.copytree(TINY, root / "good")
    (root / "broken").mkdir()
    (root / "broken" / "scenario.toml").write_text('name = "unclosed\n')
    monkeypatch.setenv("TRANSRL_SUMO_NETWORKS", str(root))
    with caplog.at_level(logging.WARNING):
        assert [n.name for n in bundled_networks()] == ["good"]
    messages = _warnings(caplog)
    assert len(messages) == 1 and "'broken'" in messages[0] and "invalid TOML" in messages[0]
    assert "\n" not in messages[0]

    with pytest.raises(ScenarioError, match="invalid TOML") as info:
        resolve_scenario("broken")
    assert info.value.path == root / "broken" / "scenario.toml"
    assert "\n" not in str(info.value)
    assert resolve_scenario("good").directory == root / "good"

    caplog.clear()
    with caplog.at_level(logging.WARNING):
        assert main(["networks"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in out] == ["good"]
    assert len(_warnings(caplog)) == 1 and "'broken'" in _warnings(caplog)[0]
