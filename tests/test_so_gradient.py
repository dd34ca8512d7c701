"""SO by projected gradient with the exact marginal costs (``transrl_sumo/dta/gradient_so.py``):
closed forms, a congested case MSA certifies wrongly, the bundled networks, the solver option.

Closed forms (point-queue bottleneck on route 1; the CTM's delay at a bottleneck equals the
point queue's, ``tests/test_ctm.py``): lambda = 3000 veh/h over six 300 s intervals (H = 1800 s),
route 1 free-flow T1 = 120 s through a 1800 veh/h bottleneck (mu1), route 2 uncongested and
Delta s slower. Feeding route 1 at exactly mu1 (ratio 0.6) costs
``1500 T1 + (lambda - mu1) H Delta``; in the last interval a constant ratio r with
a = r lambda - mu1 >= 0 has the excess cost
``C(r) = Delta (1 - r) lambda T + T^2 a / 2 + T^2 a^2 / (2 mu1)``
(route-2 delay, then the queue's area: growing for T, clearing at mu1), and earlier intervals
stay at 0.6 while a vehicle queued there would wait longer than Delta (until the last
interval's queue clears).

* Delta = 200 s (the analytic case of ``tests/test_dta.py``): C'(r) = 0 at a = mu1 (Delta / T -
  1/2) = 1/12, r = 0.7: TTT_SO = 300 000 - 20 000 + 19 375 = 299 375 veh·s.
* Delta = 400 s (route 2 is 4800 m at 10 m/s): the late switch. C'(1) = lambda T (-Delta +
  T/2 + T (lambda - mu1) / mu1) = lambda T (-400 + 150 + 200) < 0, so r = 1 in the last
  interval (everybody on route 1 from t = 1500 s); the queue it leaves clears at t_c = 1800 +
  100 / 0.5 = 2000 s, so a vehicle queued in an earlier interval would cost >= 500 s > Delta:
  0.6 before. TTT_SO = 180 000 + 0.4 x 1250 x 400 + (15 000 + 10 000) = 405 000 veh·s (the
  0.6 split everywhere: 420 000).
"""

from __future__ import annotations

import functools
import json
from dataclasses import replace

import numpy as np
import pytest

from tests.conftest import TINY
from transrl_sumo.assignment import AssignmentSpec, solve_assignment
from transrl_sumo.ctm import CTMConfig, build_ctm, load
from transrl_sumo.demand import realise_demand
from transrl_sumo.dta import CTMLoader, SolverConfig, solve
from transrl_sumo.dta.gradient_so import (
    GradientConfig,
    cost_spread,
    marginal_costs,
    project_rows_to_simplex,
    solve_gradient,
)
from transrl_sumo.scenario import resolve_scenario
from transrl_sumo.scenario.synthetic import (
    ANALYTIC_DEMAND,
    ANALYTIC_LINKS,
    ANALYTIC_PATHS,
    ANALYTIC_TTT_SO,
    analytic_two_route,
    synthetic_scenario,
)
from transrl_sumo.settings import SettingError

VEHICLES = np.array([[250.0] * 6 + [0.0] * 2])  # 3000 veh/h x 300 s per interval
LATE_TTT_SO = 405_000.0


def _late_switch():
    links = [link if link[0] != "r2" else ("r2", "n1", "n3", 4800.0, 10.0, 2, 1800.0)
             for link in ANALYTIC_LINKS]
    return synthetic_scenario(links, ANALYTIC_PATHS, ANALYTIC_DEMAND, name="late-switch")


@functools.cache
def _solved(name: str, iterations: int):
    scenario = analytic_two_route() if name == "analytic" else _late_switch()
    config = CTMConfig(dt=5.0)
    gradient = solve_gradient(build_ctm(scenario, config), VEHICLES,
                              GradientConfig(max_iterations=iterations))
    msa = solve(CTMLoader(scenario, config), VEHICLES,
                SolverConfig(method="so", max_iterations=150))
    return gradient, msa


def test_projection_onto_the_simplex_by_hand() -> None:
    rows = np.array([[0.5, 0.5], [1.2, 0.2], [0.6, 0.6], [2.0, 1.0, 0.0][:2],
                     [-0.3, 0.1]])
    np.testing.assert_allclose(project_rows_to_simplex(rows),
                               [[0.5, 0.5], [1.0, 0.0], [0.5, 0.5], [1.0, 0.0], [0.3, 0.7]])
    three = project_rows_to_simplex(np.array([[2.0, 1.0, 0.0], [0.4, 0.3, 0.1],
                                              [0.9, 0.8, -5.0]]))
    # [0.4, 0.3, 0.1] is 0.2 short: each coordinate gains 0.2 / 3; [0.9, 0.8, .] loses 0.35 each
    np.testing.assert_allclose(three, [[1.0, 0.0, 0.0],
                                       [0.4 + 0.2 / 3, 0.3 + 0.2 / 3, 0.1 + 0.2 / 3],
                                       [0.55, 0.45, 0.0]])
    np.testing.assert_allclose(project_rows_to_simplex(three), three, atol=1e-15)  # idempotent


def test_spread_and_marginal_costs_by_hand() -> None:
    vehicles = np.array([[10.0, 0.0]])
    costs = marginal_costs([np.array([[1000.0, 1200.0], [5.0, 7.0]])], vehicles)
    np.testing.assert_allclose(costs[0], [[100.0, 120.0], [0.0, 0.0]])  # no demand: 0
    ratios = [np.array([[0.5, 0.5], [1.0, 0.0]])]
    assert cost_spread(ratios, costs, vehicles, (True,)) == pytest.approx(20.0)
    barely = [np.array([[0.9995, 0.0005], [1.0, 0.0]])]  # below USED_RATIO: not used
    assert cost_spread(barely, costs, vehicles, (True,)) == 0.0
    assert cost_spread(ratios, costs, vehicles, (False,)) == 0.0


def test_analytic_case_reaches_the_closed_form_where_msa_stops_at_the_capacity_split() -> None:
    (ratios, history, best, _), msa = _solved("analytic", 300)
    assert ANALYTIC_TTT_SO == 299_375.0
    assert history[best].ttt == pytest.approx(ANALYTIC_TTT_SO, rel=5e-5)  # target: 0.5 %
    assert history[best].ttt < msa.ttt  # MSA: the 0.6 split, 300 000 (+0.21 %)
    np.testing.assert_allclose(ratios[0][:5, 0], 0.6, atol=0.005)
    assert ratios[0][5, 0] == pytest.approx(0.7, abs=0.02)  # the queue of the last interval
    assert history[best].ttt == min(h.ttt for h in history)
    assert all(h.spread is not None and h.spread >= 0 for h in history)


def test_late_switch_closed_form() -> None:
    (ratios, history, best, _), msa = _solved("late", 300)
    capacity_split = 1500 * 120.0 + (3000 / 3600 - 0.5) * 1800 * 400.0
    assert capacity_split == pytest.approx(420_000.0)
    assert history[best].ttt == pytest.approx(LATE_TTT_SO, rel=1e-4)
    assert msa.ttt > LATE_TTT_SO * 1.005  # MSA misses the switch by more than the target
    np.testing.assert_allclose(ratios[0][:5, 0], 0.6, atol=0.005)
    assert ratios[0][5, 0] == pytest.approx(1.0, abs=0.01)


def test_deterministic() -> None:
    scenario = _late_switch()
    network = build_ctm(scenario, CTMConfig(dt=5.0))
    first = solve_gradient(network, VEHICLES, GradientConfig(max_iterations=40))
    again = solve_gradient(network, VEHICLES, GradientConfig(max_iterations=40))
    assert [h.ttt for h in first[1]] == [h.ttt for h in again[1]]
    assert all(np.array_equal(a, b) for a, b in zip(first[0], again[0], strict=True))


def test_congested_case_msa_certifies_a_poor_point_gradient_beats_every_constant_split() -> None:
    """The tiny network at twice its demand: the queue of path 0 spills back to the origin.
    The approximate marginal cost misses that externality: MSA stops at iteration 0, gap 0,
    everyone on path 0. The exact marginal cost sees it."""
    base = resolve_scenario(TINY)
    od = base.ods[0]
    scenario = replace(base, ods=(replace(od, demand=tuple(2 * d for d in od.demand)),))
    network = build_ctm(scenario)
    vehicles = realise_demand(scenario, 0.0, None).counts.astype(float)
    msa = solve(CTMLoader(scenario), vehicles, SolverConfig(method="so", max_iterations=50))
    assert (len(msa.history), msa.gap, msa.converged) == (1, 0.0, True)
    np.testing.assert_array_equal(msa.ratios[0][:, 0], 1.0)
    splits = [load(network, vehicles, [np.tile([a, 1 - a], (4, 1))]).ttt
              for a in np.linspace(0, 1, 101)]
    ratios, history, best, _ = solve_gradient(network, vehicles, GradientConfig(max_iterations=60))
    assert history[best].ttt <= min(splits)
    assert history[best].ttt < 0.7 * msa.ttt
    assert history[0].spread > 0 and history[0].gap > 0  # the start is not certified


@pytest.mark.parametrize("name", ["two-route", "corridor"])
def test_gradient_at_most_msa_on_the_bundled_networks(name: str) -> None:
    scenario = resolve_scenario(name)
    vehicles = realise_demand(scenario, 0.0, None).counts.astype(float)
    loader = CTMLoader(scenario)
    msa = solve(loader, vehicles, SolverConfig(method="so", max_iterations=100))
    _, history, best, _ = solve_gradient(loader.network, vehicles,
                                         GradientConfig(max_iterations=100))
    assert history[best].ttt <= msa.ttt


def test_solver_setting(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("TRANSRL_SUMO_CACHE", str(tmp_path / "cache"))
    scenario = resolve_scenario("two-route")
    with pytest.raises(SettingError, match="needs method so on model ctm"):
        AssignmentSpec(method="due", solver="gradient")
    with pytest.raises(SettingError, match="needs method so on model ctm"):
        AssignmentSpec(method="so", model="sumo", solver="best")
    results = {solver: solve_assignment(scenario, AssignmentSpec(method="so", solver=solver,
                                                                 max_iterations=30))
               for solver in ("msa", "gradient", "best")}
    assert results["msa"].chosen == "msa" and results["gradient"].chosen == "gradient"
    assert results["best"].ttt == min(results["msa"].ttt, results["gradient"].ttt)
    assert results["best"].chosen == "gradient"  # lower on two-route
    cached = solve_assignment(scenario, AssignmentSpec(method="so", solver="gradient",
                                                       max_iterations=30))
    assert cached.from_cache and cached.chosen == "gradient"
    assert cached.ttt == results["gradient"].ttt
    assert cached.history[cached.best_iteration].spread is not None


def test_cli_solve_gradient_writes_the_spread(tmp_path, monkeypatch, capsys) -> None:
    from transrl_sumo.cli import main

    monkeypatch.setenv("TRANSRL_SUMO_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "so"
    assert main(["solve", "two-route", "--method", "so", "--solver", "gradient",
                 "--max-iter", "20", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["solver"] == "gradient" and summary["spread"] >= 0
    header = (out / "convergence.csv").read_text().splitlines()[0]
    assert header == "iteration,gap,ttt,seconds,spread"
    assert main(["solve", "two-route", "--method", "ue", "--solver", "gradient",
                 "--out", str(tmp_path / "ue")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "--solver 'gradient' needs method so on model ctm" in error[0]
    assert not (tmp_path / "ue").exists()


def test_pre_dso_and_dso_take_the_solver_of_the_context(tmp_path, monkeypatch) -> None:
    from dataclasses import asdict

    from transrl_sumo.policies import AssignmentContext, make_policy

    monkeypatch.setenv("TRANSRL_SUMO_CACHE", str(tmp_path / "cache"))
    scenario = resolve_scenario("two-route")
    default = AssignmentContext()
    assert default.so_solver == "gradient" and default.key_settings() == asdict(default)
    msa = AssignmentContext(so_solver="msa")
    assert "so_solver" not in msa.key_settings()  # keys of before the option
    assert msa.key_settings() == {k: v for k, v in asdict(msa).items() if k != "so_solver"}
    assert default.key_settings(uses_so_solver=False) == msa.key_settings()
    ratios = {}
    for solver in ("msa", "gradient"):
        context = AssignmentContext(so_solver=solver, ctm_iterations=30)
        policy = make_policy("pre-dso", scenario, context)
        expected = solve_assignment(scenario, AssignmentSpec(method="so", solver=solver,
                                                             max_iterations=30))
        ratios[solver] = [policy.ratios(k, None)[0] for k in range(scenario.timing.intervals)]
        np.testing.assert_array_equal(ratios[solver], expected.ratios[0])
        dso = make_policy("dso", scenario, context)
        counts = realise_demand(scenario, 0.0, None).counts
        dso.reset(scenario, {"demand_counts": counts})
        spec = AssignmentSpec(method="so", solver=solver, max_iterations=30)
        np.testing.assert_array_equal(dso.ratios(3, None)[0],
                                      solve_assignment(scenario, spec).ratios[0][3])
    assert not np.array_equal(ratios["msa"], ratios["gradient"])
    with pytest.raises(SettingError, match="so_solver"):
        AssignmentContext(so_solver="newton")


def test_the_default_solver_is_the_gradient_for_so_on_the_ctm_only() -> None:
    assert AssignmentSpec(method="so").solver == "gradient"
    assert AssignmentSpec(method="due").solver == "msa"
    assert AssignmentSpec(method="so", model="sumo").solver == "msa"
    assert AssignmentSpec(method="so", solver="msa").solver == "msa"


def test_only_pre_dso_and_dso_episode_keys_depend_on_the_so_solver(tmp_path) -> None:
    """Evaluation episodes of UE or a trained model are the same whatever the SO solver, so
    their logged rows (and their keys from before the option) stay valid; pre-DSO's are not."""
    from transrl_sumo.evaluation.episode_log import episode_keys
    from transrl_sumo.evaluation.evaluate import EvaluationConfig
    from transrl_sumo.policies import AssignmentContext
    from transrl_sumo.scenario import scenario_directory

    directory = scenario_directory("two-route")
    tasks = [("ue", 0, 7), ("pre-dso", 0, 7), ("dso", 0, 7), ("shortest", 0, 7)]

    def keys(solver: str) -> list[str]:
        config = EvaluationConfig(policies=("ue",), context=AssignmentContext(so_solver=solver))
        return episode_keys(directory, config, tasks)

    msa, gradient, best = keys("msa"), keys("gradient"), keys("best")
    assert msa[0] == gradient[0] == best[0] and msa[3] == gradient[3]
    assert len({msa[1], gradient[1], best[1]}) == 3 and msa[2] != gradient[2]


def test_the_teachers_solver_is_recorded_and_old_runs_read_as_msa() -> None:
    from transrl_sumo.rl.training import TrainConfig, record_differences
    from transrl_sumo.rl.warm_start import teacher_context

    assert teacher_context(TrainConfig()).so_solver == "gradient"
    assert teacher_context(TrainConfig(so_solver="msa")).so_solver == "msa"
    old = {"train": {"algo": "transrl", "episodes": 5}}  # a record from before the setting
    assert record_differences(old, {"train": {"algo": "transrl", "episodes": 5,
                                              "so_solver": "msa"}}, frozenset()) == []
    changed = record_differences(old, {"train": {"algo": "transrl", "episodes": 5,
                                                 "so_solver": "gradient"}}, frozenset())
    assert changed == ["train.so_solver: 'msa' there, 'gradient' here"]
    for algo in ("sac", "ppo"):  # they have no teacher: their finished runs stay valid
        assert record_differences({"train": {"algo": algo}},
                                  {"train": {"algo": algo, "so_solver": "gradient"}},
                                  frozenset()) == []


def test_a_study_run_made_with_another_solver_is_set_aside(tmp_path) -> None:
    """``reproduce`` moves a run whose config.json records settings a resume cannot change (a
    TransRL run trained with the MSA teacher, after the default became the gradient) aside and
    trains it again; a run with the same settings is kept."""
    from dataclasses import replace

    from transrl_sumo.reproduce import set_aside
    from transrl_sumo.rl.training import (
        TrainConfig,
        _choice,
        run_record,
        run_scenario,
        superseded_by,
    )
    from transrl_sumo.scenario import scenario_directory

    directory = scenario_directory("two-route")
    config = TrainConfig(algo="transrl", episodes=2)
    old = replace(config, so_solver="msa")
    scenario, recorded = run_scenario(directory, old)
    run = tmp_path / "seed-0"
    assert superseded_by(run, "two-route", config) == []  # nothing there yet
    run.mkdir()
    (run / "config.json").write_text(json.dumps(run_record(directory, scenario, recorded,
                                                           _choice(recorded))))
    assert superseded_by(run, "two-route", old) == []
    assert superseded_by(run, "two-route", replace(old, episodes=4)) == []  # resumable
    assert superseded_by(run, "two-route", config) == [
        "train.so_solver: 'msa' there, 'gradient' here"]
    kept = set_aside(run)
    assert kept.name == "seed-0.superseded-1" and (kept / "config.json").is_file()
    assert not run.exists()
    run.mkdir()
    (run / "config.json").write_text("{not json")
    assert superseded_by(run, "two-route", config)[0].endswith(
        "damaged (Expecting property name enclosed in double quotes: line 1 column 2 (char 1)); "
        "train into another --out or delete the run")
    assert set_aside(run).name == "seed-0.superseded-2"
