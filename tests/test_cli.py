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
        (["simulate", str(TINY), "--episodes", "0"],
         "--episodes must be an integer in [1, 100000], got 0"),
    ]
    for args, message in cases:
        result = _run_cli(*args)
        assert result.returncode == 2, (args, result.stderr)
        assert result.stderr.count("\n") == 1 and message in result.stderr, result.stderr
        assert "Traceback" not in result.stderr and result.stdout == ""


def test_help_exits_0_and_prints_the_options(capsys) -> None:
    assert main(["--help"]) == 0
    assert "simulate" in capsys.readouterr().out
    assert main(["train", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--checkpoint-every" in out and "(default: 10)" in out and "in (0, 1]" in out


def test_verbose_adds_the_traceback_after_the_command_too(capsys) -> None:
    assert main(["simulate", str(TINY), "--seed", "-1", "--verbose"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and "SimulateConfig.seed" in err
    assert err.splitlines()[-1] == \
        "transrl-sumo: error: --seed must be an integer in [0, 2147483647], got -1"


def test_a_library_warning_prints_one_line(tmp_path, capsys) -> None:
    """A damaged cached solution is re-solved with one warning line, and the solve succeeds."""
    import os
    from pathlib import Path

    solutions = Path(os.environ["TRANSRL_SUMO_CACHE"]) / "solutions"
    before = set(solutions.glob("*.json")) if solutions.is_dir() else set()
    argv = ["solve", str(TINY), "--method", "so", "--max-iter", "2", "--dt", "2.5",
            "--out", str(tmp_path)]
    assert main(argv) == 0
    (entry,) = set(solutions.glob("*.json")) - before
    entry.write_text("{not json")
    capsys.readouterr()
    assert main(argv) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("transrl-sumo: warning: ") and str(entry) in err[0]


def test_every_cli_default_is_its_dataclass_default(tmp_path) -> None:
    """argparse holds no default of a setting: a command line without the option builds the
    dataclass's default, and the help shows that default."""
    import argparse

    from transrl_sumo.assignment import AssignmentSpec
    from transrl_sumo.cli import build_parser
    from transrl_sumo.cli_options import config, given
    from transrl_sumo.evaluation.evaluate import EvaluationConfig
    from transrl_sumo.importers.config import ImportConfig
    from transrl_sumo.importers.tntp import TntpOptions
    from transrl_sumo.policies import AssignmentContext
    from transrl_sumo.policies.rollout import SimulateConfig
    from transrl_sumo.rl.training import TrainConfig
    from transrl_sumo.settings import settings_of
    from transrl_sumo.sumo.env import EnvConfig

    out = str(tmp_path)
    parser = build_parser()
    cases = {
        ("simulate", str(TINY)): [(SimulateConfig, {}), (EnvConfig, {}),
                                  (AssignmentContext, {})],
        ("solve", str(TINY), "--method", "so", "--out", out): [
            (AssignmentSpec, {"method": "so"})],
        ("train", str(TINY), "--algo", "sac", "--episodes", "3", "--out", out): [
            (TrainConfig, {"algo": "sac", "episodes": 3})],
        ("evaluate", str(TINY), "--policies", "ue", "--out", out): [
            (EvaluationConfig, {"policies": ("ue",)}), (AssignmentContext, {})],
        ("import", "tntp", "net.tntp", "trips.tntp", "--out", out): [
            (ImportConfig, {}), (TntpOptions, {})],
    }
    for argv, expected in cases.items():
        args = parser.parse_args(list(argv))
        assert args._options, argv
        for owner, required in expected:
            assert given(args, owner) == required
            assert config(args, owner) == owner(**required)
    subparsers = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, command in subparsers.choices.items():
        options = command.get_default("_options")
        actions = list(command._actions)  # and those of sub-commands (import FORMAT)
        for nested in [a for a in actions if isinstance(a, argparse._SubParsersAction)]:
            actions += [b for sub in nested.choices.values() for b in sub._actions]
        by_dest = {a.dest: a for a in actions}
        for option in options:
            action = by_dest[option.dest]
            assert action.default is argparse.SUPPRESS, (name, option.flag)
            field, meta = settings_of(option.owner)[option.name]
            if field.default not in (None, (), True, False) and not action.required:
                assert f"(default: {field.default})" in action.help, (name, option.flag)
    import inspect

    from transrl_sumo.reproduce import reproduce

    assert inspect.signature(reproduce).parameters["workers"].default == \
        EvaluationConfig.workers
