"""Policies from DTA solutions (pre-DSO, DSO, UE), the solve command and its cache."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from tests.conftest import TINY
from transrl_sumo.assignment import AssignmentSpec, solve_assignment
from transrl_sumo.cli import main
from transrl_sumo.policies import AssignmentContext, make_policy
from transrl_sumo.policies.rollout import run_episode
from transrl_sumo.scenario import load_scenario, resolve_scenario
from transrl_sumo.sumo import EnvConfig, RoutingEnv


def test_pre_dso_in_sumo_beats_shortest_on_two_route() -> None:
    scenario = resolve_scenario("two-route")
    pre_dso = make_policy("pre-dso", scenario, AssignmentContext(ctm_iterations=60))
    shortest = make_policy("shortest", scenario)
    env = RoutingEnv(scenario, EnvConfig(beta=0.1))
    try:
        a = run_episode(env, pre_dso, seed=0)
        b = run_episode(env, shortest, seed=0)
    finally:
        env.close()
    assert a.arrived == a.vehicles and b.arrived == b.vehicles
    assert a.ttt < 0.75 * b.ttt


def test_solutions_are_cached_and_deterministic() -> None:
    scenario = load_scenario(TINY)
    spec = AssignmentSpec(method="so", model="ctm", max_iterations=20, dt=2.0)
    first = solve_assignment(scenario, spec)
    second = solve_assignment(scenario, spec)
    fresh = solve_assignment(scenario, spec, use_cache=False)
    assert not first.from_cache and second.from_cache and not fresh.from_cache
    for a, b, c in zip(first.ratios, second.ratios, fresh.ratios, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
    assert first.ttt == second.ttt == fresh.ttt


def test_ue_on_sumo_and_dso_run_on_tiny() -> None:
    scenario = load_scenario(TINY)
    context = AssignmentContext(sumo_iterations=3, ctm_iterations=10, dt=2.0)
    ue = make_policy("ue", scenario, context)
    dso = make_policy("dso", scenario, context)
    env = RoutingEnv(scenario, EnvConfig(beta=0.1))
    try:
        results = [run_episode(env, policy, seed=3) for policy in (ue, dso)]
    finally:
        env.close()
    assert all(r.arrived == r.vehicles for r in results)
    assert [r.policy for r in results] == ["ue", "dso"]


def test_solve_command_writes_tables_and_json(tmp_path, capsys) -> None:
    out = tmp_path / "solution"
    code = main(["solve", str(TINY), "--method", "ue", "--model", "ctm", "--max-iter", "15",
                 "--dt", "2", "--out", str(out), "--json", "--no-cache"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert {"ttt_model", "gap", "iterations", "seconds"} <= set(summary)
    assert summary["iterations"] <= 15 and summary["ttt_model"] > 0
    with open(out / "ratios.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 4 * 2  # intervals x paths of the single OD
    for k in range(4):
        total = sum(float(r["ratio"]) for r in rows if r["interval"] == str(k))
        assert total == pytest.approx(1.0)
    with open(out / "convergence.csv") as handle:
        history = list(csv.DictReader(handle))
    assert len(history) == summary["iterations"]
    assert float(history[summary["best_iteration"]]["gap"]) == pytest.approx(summary["gap"])


def test_solve_command_rejects_bad_options(tmp_path, capsys) -> None:
    for args, message in [
        (["--mismatch", "0.3:0.1"], "--mismatch needs 0 <= LOW <= HIGH < 1"),
        (["--demand", "tomorrow"], "--demand must be 'mean' or 'episode:SEED'"),
        (["--model", "sumo", "--mismatch", "0.1:0.2"], "--mismatch applies to the CTM"),
        (["--dt", "61"], "--dt must be a finite number in [0.1, 60], got 61.0"),
    ]:
        code = main(["solve", str(TINY), "--method", "so", "--out", str(tmp_path), *args])
        err = capsys.readouterr().err
        assert code == 2 and message in err and err.count("\n") == 1, err
