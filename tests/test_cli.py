"""The command line: exit codes, one-line errors, JSON keys."""

from __future__ import annotations

import json
import subprocess
import sys

from tests.conftest import TINY, tiny_toml
from transrl_sumo.cli import main


def test_simulate_json_prints_one_object_per_episode(capsys) -> None:
    code = main(["simulate", str(TINY), "--policy", "constant:0.5,0.5", "--episodes", "2",
                 "--seed", "4", "--beta", "0.05", "--json"])
    assert code == 0
    lines = capsys.readouterr().out.strip().splitlines()
    records = [json.loads(line) for line in lines]
    assert [r["episode"] for r in records] == [0, 1]
    assert [r["seed"] for r in records] == [4, 5]
    for r in records:
        assert {"episode", "seed", "ttt", "arrived", "pending_at_end", "teleports"} <= set(r)
        assert r["arrived"] == r["vehicles"] and r["ttt"] > 0


def test_simulate_text_summary(capsys) -> None:
    assert main(["simulate", str(TINY), "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    assert out.count("episode ") == 2 and "mean TTT" in out and "SD" in out


def test_networks_lists_bundled_networks(capsys) -> None:
    assert main(["networks"]) == 0
    out = capsys.readouterr().out
    assert "two-route" in out


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "transrl_sumo.cli", *args],
                          capture_output=True, text=True, check=False)


def test_errors_are_one_line_with_exit_code_2(make_scenario) -> None:
    bad = make_scenario(tiny_toml(demand="demand = [1.0, -5.0, 1.0, 1.0]"))
    cases = [
        (["simulate", "no-such-network"], "unknown network 'no-such-network'"),
        (["simulate", str(TINY), "--policy", "magic"], "unknown policy 'magic'"),
        (["simulate", str(bad)], "od[0].demand[1] must not be negative"),
        (["simulate", str(TINY), "--sumo-args", "--seed 3"], "--seed is set by transrl-sumo"),
        (["simulate", str(TINY), "--incident", "meteor"], "unknown incident 'meteor'"),
        (["simulate", str(TINY), "--episodes", "0"], "--episodes must be at least 1"),
    ]
    for args, message in cases:
        result = _run_cli(*args)
        assert result.returncode == 2, (args, result.stderr)
        assert result.stderr.count("\n") == 1 and message in result.stderr, result.stderr
        assert "Traceback" not in result.stderr and result.stdout == ""
