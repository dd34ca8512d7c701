"""Evaluation on common random demand and the `reproduce` smoke budget (files and numbers)."""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
from pathlib import Path

import pandas as pd
import pytest

from tests.conftest import TINY, worker_pids
from transrl_sumo.cli import main
from transrl_sumo.reproduce import reproduce


def test_evaluate_cli_tables_match_episodes(tmp_path: Path, capsys) -> None:
    code = main(["evaluate", str(TINY), "--policies", "ue,pre-dso,shortest", "--episodes", "3",
                 "--seed", "7", "--beta", "0.2", "--workers", "2", "--out", str(tmp_path)])
    assert code == 0
    assert "| pre-dso |" in capsys.readouterr().out
    episodes = pd.read_csv(tmp_path / "episodes.csv")
    assert sorted(episodes["policy"].unique()) == ["pre-dso", "shortest", "ue"]
    for _, group in episodes.groupby("policy"):  # common random numbers
        assert sorted(group["seed"]) == [7, 8, 9]
    summary = pd.read_csv(tmp_path / "summary.csv").set_index("policy")
    for policy, group in episodes.groupby("policy"):
        assert summary.loc[policy, "mean_ttt_veh_h"] == pytest.approx(group["ttt"].mean() / 3600)
        worst = group["ttt"].max() / 3600  # CVaR10% of 3 episodes = the worst one
        assert summary.loc[policy, "cvar_veh_h"] == pytest.approx(worst)
    ue_worst = summary.loc["ue", "cvar_veh_h"]
    assert summary.loc["shortest", "cttrar_veh_h"] == pytest.approx(
        ue_worst - summary.loc["shortest", "cvar_veh_h"])
    for name in ("summary.md", "ttt.png", "policy_evolution.png"):
        assert (tmp_path / name).stat().st_size > 0


def test_evaluate_rejects_unknown_policy(tmp_path: Path, capsys) -> None:
    code = main(["evaluate", str(TINY), "--policies", "ue,nonsense", "--episodes", "1",
                 "--out", str(tmp_path)])
    assert code == 2 and "unknown policy 'nonsense'" in capsys.readouterr().err
    assert not (tmp_path / "episodes.csv").exists()


def test_evaluate_rerun_simulates_only_missing_episodes(tmp_path: Path) -> None:
    from transrl_sumo.evaluation.evaluate import EvaluationConfig, evaluate

    config = EvaluationConfig(policies=("shortest", "constant:0.3,0.7"), episodes=2, seed=3,
                              workers=1)
    evaluate(str(TINY), config, tmp_path)
    log = tmp_path / "episode_log.jsonl"
    lines = log.read_text().splitlines()
    assert len(lines) == 4  # one durable line per (policy, episode)
    first = pd.read_csv(tmp_path / "episodes.csv")
    evaluate(str(TINY), config, tmp_path)  # finished: nothing simulated, the very same table
    assert log.read_text().splitlines() == lines
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "episodes.csv"), first,
                                  check_exact=True)
    # interrupted while writing the third row: two complete lines and a torn one
    log.write_text("\n".join(lines[:2]) + "\n" + lines[2][:25])
    evaluate(str(TINY), config, tmp_path)
    again = log.read_text().splitlines()
    assert again[:2] == lines[:2] and len(again) == 4  # exactly the two missing ones re-run
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "episodes.csv").drop(
        columns="wall_seconds"), first.drop(columns="wall_seconds"), check_exact=True)
    # another beta is another evaluation: nothing reused
    evaluate(str(TINY), EvaluationConfig(policies=config.policies, episodes=2, seed=3,
                                         beta=0.2, workers=1), tmp_path)
    assert len(log.read_text().splitlines()) == 8


def test_evaluate_recovers_from_a_killed_worker(tmp_path: Path,
                                                caplog: pytest.LogCaptureFixture) -> None:
    """A SUMO worker killed mid-evaluation: the workers restart, one warning line, and the
    table is that of an uninterrupted evaluation."""
    from transrl_sumo.evaluation.evaluate import EvaluationConfig, evaluate

    config = EvaluationConfig(policies=("shortest", "constant:0.3,0.7"), episodes=3, seed=3,
                              workers=2)
    reference = evaluate(str(TINY), config, tmp_path / "reference")
    killed: list[int] = []

    def kill_once(done: int) -> None:
        if done == 1 and not killed:
            victim = worker_pids()[0]
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

    with caplog.at_level(logging.WARNING, logger="transrl_sumo.evaluation.evaluate"):
        episodes = evaluate(str(TINY), config, tmp_path / "killed", progress=kill_once)
    assert killed
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "\n" not in warnings[0]
    assert "a SUMO worker died; restarted the workers" in warnings[0]
    columns = ["policy", "episode", "seed", "ttt", "vehicles", "arrived"]
    pd.testing.assert_frame_equal(episodes[columns], reference[columns], check_exact=True)
    assert len((tmp_path / "killed" / "episode_log.jsonl").read_text().splitlines()) == 6


def report_text(out: Path) -> str:
    return (out / "report.md").read_text()


def test_reproduce_rerun_skips_finished_runs_and_episodes(tmp_path: Path, monkeypatch) -> None:
    """Two training seeds and two mismatch draws on the tiny network: the TransRL runs of a
    draw get its CTM; SAC, PPO and UE are shared by the draws; tables per draw and pooled;
    model selection on 2 validation seeds adds the ``selected`` rows; an interrupted study
    re-runs only what is missing (no validation episode again) and gives the same tables."""
    from transrl_sumo import reproduce as study
    from transrl_sumo.rl.teacher import TeacherConfig
    from transrl_sumo.rl.warm_start import WarmStartConfig

    network = str(TINY)
    monkeypatch.setitem(study.MISMATCH, network, (0.1, 0.2))
    monkeypatch.setitem(study.BUDGETS, "tiny", study.Budget(
        "tiny", {network: 2}, {network: 2}, (study.DEFAULT_SIGMA,), {network: (0.1,)}, 10, 2,
        TeacherConfig(rollouts=1, perturbed_rollouts=1, epochs=100),
        WarmStartConfig(teacher_rollouts=1, bc_iterations=20, critic_steps=10), n_envs=1,
        train_seeds=(0, 1), mismatch_seeds=(0, 1), validation_episodes={network: 2}))
    reproduce(network, "tiny", tmp_path, workers=1)
    beta_dir = tmp_path / "beta-0.1"
    fallback = f"transrl(sigma=0.01,fallback={study.FALLBACK_DISTANCE:g})"
    drawn = ["transrl(sigma=0.01)/seed-0", "transrl(sigma=0.01)/seed-1", f"{fallback}/seed-0"]
    shared = ["sac/seed-0", "sac/seed-1", "ppo/seed-0", "ppo/seed-1"]
    runs = [f"draw-{d}/{run}" for d in (0, 1) for run in drawn] + shared
    models = {run: (beta_dir / run / "model.zip").stat().st_mtime_ns for run in runs}
    for d in (0, 1):  # the draw's teacher CTM, whatever the training seed
        for run in drawn:
            config = json.loads((beta_dir / f"draw-{d}" / run / "config.json").read_text())
            assert config["train"]["mismatch_seed"] == d
    logs = {where: (beta_dir / where / "episode_log.jsonl") for where in
            ("evaluation-shared", "draw-0/evaluation", "draw-1/evaluation")}
    lines = {where: log.read_text().splitlines() for where, log in logs.items()}
    assert len(lines["evaluation-shared"]) == 5 * 2  # ue, 2 sac, 2 ppo x 2 episodes
    assert len(lines["draw-1/evaluation"]) == (2 + len(drawn)) * 2  # pre-dso, dso, models
    shared_summary = pd.read_csv(beta_dir / "evaluation-shared" / "summary.csv")
    assert {"sac #0", "sac #1", "ppo #0", "ppo #1"} <= set(shared_summary["policy"])

    training = pd.read_csv(tmp_path / "training.csv")
    twin = training[(training["run"] == "transrl(sigma=0.01)") & (training["train_seed"] == 0)]
    safe = training[training["run"] == fallback]
    assert list(safe["mismatch_seed"]) == ["0", "1"] and len(twin) == 2
    for (_, on), (_, off) in zip(safe.iterrows(), twin.iterrows(), strict=True):
        rows = pd.read_csv(beta_dir / f"draw-{on['mismatch_seed']}" / drawn[2] / "episodes.csv")
        assert on["share_overridden_steps"] == pytest.approx(
            rows["overridden_steps"].sum() / (len(rows) * 4))  # tiny: 4 intervals
        line = (f"| 0.1 | {on['mismatch_seed']} | transrl(sigma=0.01) | 0 | "
                f"{off['share_worse_than_ue']:.3f} | {on['share_worse_than_ue']:.3f} | "
                f"{on['share_overridden_steps']:.3f} |")
        assert line in report_text(tmp_path), line

    episodes = pd.read_csv(tmp_path / "episodes.csv")
    ue = episodes[episodes["policy"] == "ue"].pivot(index="seed", columns="mismatch_seed",
                                                    values="ttt")
    assert list(ue.columns) == [0, 1] and (ue[0] == ue[1]).all()  # shared, in every draw
    # pooled over training seeds, then draws: mean of the per-seed, per-draw differences
    family = episodes[episodes["family"] == "transrl(sigma=0.01)"]
    reference = episodes[episodes["policy"] == "pre-dso"].set_index(["mismatch_seed", "seed"])
    diffs = [(rows.set_index(["mismatch_seed", "seed"])["ttt"] - reference["ttt"]).mean()
             for _, rows in family.groupby("train_seed")]
    summary = pd.read_csv(tmp_path / "summary.csv", dtype={"draw": str})
    pooled = summary[(summary["draw"] == "pooled") & (summary["policy"] == "transrl(sigma=0.01)")]
    assert pooled["units"].item() == 4  # 2 training seeds x 2 draws
    assert pooled["diff_vs_pre-dso_veh_h"].item() == pytest.approx(sum(diffs) / 2 / 3600)
    assert set(summary["draw"]) == {"0", "1", "pooled"}
    choices = check_selections(beta_dir, drawn)
    check_selected_rows(tmp_path, choices)
    selected = summary[(summary["draw"] == "pooled")
                       & (summary["policy"] == "transrl(sigma=0.01,selected)")]
    assert selected["units"].item() == 4
    assert "Model selection on validation seeds" in report_text(tmp_path)
    records = {key: (beta_dir / f"draw-{key[0]}" / drawn[key[1]] / "selection.json")
               for key in choices}
    stamps = {key: path.stat().st_mtime_ns for key, path in records.items()}
    validation = {key: (path.parent / "validation" / "episode_log.jsonl").read_text()
                  for key, path in records.items()}

    # interrupted: ppo #1 had not written its finished marker, draw 1's evaluation 3 rows
    (beta_dir / "ppo" / "seed-1" / "finished.json").unlink()
    logs["draw-1/evaluation"].write_text("\n".join(lines["draw-1/evaluation"][:3]) + "\n")
    reproduce(network, "tiny", tmp_path, workers=1)
    for run in runs:  # finished runs untouched
        if run != "ppo/seed-1":
            assert (beta_dir / run / "model.zip").stat().st_mtime_ns == models[run], run
    assert (beta_dir / "ppo" / "seed-1" / "finished.json").exists()
    assert logs["draw-0/evaluation"].read_text().splitlines() == lines["draw-0/evaluation"]
    again = logs["draw-1/evaluation"].read_text().splitlines()
    assert again[:3] == lines["draw-1/evaluation"][:3]
    assert len(again) == len(lines["draw-1/evaluation"])  # only the missing episodes re-run
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "summary.csv", dtype={"draw": str}),
                                  summary, check_exact=True)
    for key, path in records.items():  # the selections reused: no validation episode again
        assert path.stat().st_mtime_ns == stamps[key]
        assert (path.parent / "validation" / "episode_log.jsonl").read_text() == validation[key]

    # the finished study copied elsewhere: its tables rebuilt from its files, nothing run again
    # (before the flip below: a moved record is decided again from its relocated validation rows)
    moved = tmp_path.parent / f"{tmp_path.name}-moved"
    shutil.copytree(tmp_path, moved)
    curves = pd.read_csv(moved / "training_curve.csv", dtype={"mismatch_seed": str})
    assert ("pooled", fallback) in set(zip(curves["mismatch_seed"], curves["run"], strict=True))
    reproduce(network, "tiny", moved, workers=1)
    for where, log in logs.items():
        assert (moved / log.relative_to(tmp_path)).read_text() == log.read_text(), where
    for name in ("summary.csv", "training_curve.csv"):
        pd.testing.assert_frame_equal(pd.read_csv(moved / name), pd.read_csv(tmp_path / name),
                                      check_exact=True)

    # the study follows the record: flipped by hand, the other model's rows become the
    # selected ones (draw 0, seed 0), still without a validation episode
    record = json.loads(records[(0, 0)].read_text())
    other = record["trained"] if record["kept"] == record["before_rl"] else record["before_rl"]
    records[(0, 0)].write_text(json.dumps({**record, "kept": other}))
    reproduce(network, "tiny", tmp_path, workers=1)
    check_selected_rows(tmp_path, {**choices, (0, 0): other})
    for key, path in records.items():
        assert (path.parent / "validation" / "episode_log.jsonl").read_text() == validation[key]
    assert logs["draw-0/evaluation"].read_text().splitlines() == lines["draw-0/evaluation"]


def check_selections(beta_dir: Path, drawn: list[str]) -> dict[tuple[int, int], str]:
    """Every default-sigma TransRL run (draw, training seed) has its selection record: both
    models on validation seeds 998-999 (below the evaluation seeds, disjoint from the
    training seeds 0-1), the one with the lower mean validation TTT kept; none for the
    fallback run or SAC. Returns the kept model per (draw, seed)."""
    choices = {}
    for draw in (0, 1):
        for seed in (0, 1):
            run_dir = beta_dir / f"draw-{draw}" / drawn[seed]
            record = json.loads((run_dir / "selection.json").read_text())
            trained, before = str(run_dir / "model.zip"), str(run_dir / "initial_model.zip")
            assert (record["trained"], record["before_rl"]) == (trained, before)
            assert record["seeds"] == [998, 999]
            ttt = pd.read_csv(run_dir / "validation" / "episodes.csv").pivot(
                index="seed", columns="spec", values="ttt")
            assert record["trained_ttt"] == list(ttt[trained])
            assert record["before_rl_ttt"] == list(ttt[before])
            lower = trained if ttt[trained].mean() < ttt[before].mean() else before
            assert record["kept"] == lower
            choices[(draw, seed)] = lower
    assert not (beta_dir / "draw-0" / drawn[2] / "selection.json").exists()
    assert not (beta_dir / "sac" / "seed-0" / "selection.json").exists()
    return choices


def check_selected_rows(out: Path, choices: dict[tuple[int, int], str]) -> None:
    """The ``selected`` family's evaluation rows are those of the kept model: the trained
    model's rows of the study, or the model before RL evaluated on the same evaluation seeds
    beside the draw's evaluation."""
    episodes = pd.read_csv(out / "episodes.csv")

    def ttt(family: str, draw: int, seed: int) -> pd.Series:
        rows = episodes[(episodes["family"] == family) & (episodes["mismatch_seed"] == draw)
                        & (episodes["train_seed"] == seed)]
        return rows.set_index("seed")["ttt"].rename(None)

    for (draw, seed), kept in choices.items():
        selected = ttt("transrl(sigma=0.01,selected)", draw, seed)
        assert list(selected.index) == [1000, 1001]
        if Path(kept).name == "model.zip":
            source = ttt("transrl(sigma=0.01)", draw, seed)
        else:
            extra = pd.read_csv(out / "beta-0.1" / f"draw-{draw}" / "evaluation-selected"
                                / "episodes.csv")
            source = extra[extra["spec"] == kept].set_index("seed")["ttt"].rename(None)
        pd.testing.assert_series_equal(selected, source, check_exact=True)


def test_small_budget_meets_the_half_width_rule_and_the_wall_time_targets() -> None:
    """No simulation: the plan of ``small`` counted by hand, and its estimate at the slow end
    of the measured SUMO episode times (two-route 1.35 s: 1.07-1.35 s per episode and worker in
    the 87-min study; corridor 5.4 s: 5.36 s per evaluation episode and worker in the 78-min
    study of 2026-12-22, whose training runs took 3-5 s per episode; the 11-12 s measured while
    other jobs held the cores would give 3.8-4.1 h with model selection) within 2 h / 3 h."""
    from transrl_sumo.evaluation.metrics import t_quantile
    from transrl_sumo.reproduce import BUDGETS, estimated_hours, sumo_workload

    small = BUDGETS["small"]
    n = small.evaluation_episodes("two-route", 0.10)
    assert t_quantile(0.975, n - 1) * 8.6 / n ** 0.5 <= 1.0  # the pilot's SD, veh·h
    load = sumo_workload(small, "two-route")
    # beta 0.1: 4 references + TransRL before RL + 2 x TransRL + 2 sweep + fallback + 2 x SAC
    # + 2 x PPO = 14 policies x 300; beta 0.05 and 0.2: 13 policies (1 sweep) x 60 and x 100;
    # 2 workers
    assert load["evaluation"] == (14 * 300 + 13 * 60 + 13 * 100) / 2
    # model selection: 2 default-sigma TransRL runs x 2 models x 20 validation seeds per beta,
    # and at most seed 500's model before RL on the evaluation seeds (seed 0's is evaluated)
    assert load["validation"] == 3 * 2 * 2 * 20 / 2
    assert load["selected_evaluation"] == (60 + 300 + 100) / 2
    assert load["runs"] == 9 + 8 + 8  # beta 0.1: 2 + 2 sweep + fallback + 4; else 2 + 1 + 1 + 4
    assert estimated_hours(small, "two-route", 1.35) <= 2.0
    corridor = sumo_workload(small, "corridor")
    # shared: ue, so-sumo, 2 x SAC, 2 x PPO; per draw: pre-dso, dso, 2 x TransRL with the
    # checked teacher, TransRL with the paper's
    assert corridor["evaluation"] == (6 + 3 * 5) * 40 / 2
    # teacher episodes by hand: 9 TransRL runs x (6 imitation + 4 rollouts) = 90, and 6 check
    # episodes of pre-DSO per draw and of UE once (cached across training seeds and, for UE,
    # across draws)
    assert corridor["teacher"] == 90 + 3 * 6 + 6
    # model selection: 9 TransRL runs x 2 models x 20 validation seeds, 2 workers
    assert corridor["validation"] == 9 * 2 * 20 / 2
    assert estimated_hours(small, "corridor", 5.4) <= 3.0


def test_the_cluster_estimate_follows_the_workload_counted_by_hand() -> None:
    """``paper`` on two-route at 1.25 s per episode: 40 runs of 300 episodes, 672 teacher
    episodes in all, 25 s overhead each; 25 480 evaluation, UE-check and validation episodes
    spread over the cores; 104 reference episodes in sequence. Anaheim's 12 runs stop
    scaling at 6 nodes of 2 cores: then the longest run is the training stage."""
    from transrl_sumo.reproduce import BUDGETS, cluster_hours, estimated_hours

    paper = BUDGETS["paper"]
    for nodes in (1, 2, 4, 8):
        parts = cluster_hours(paper, "two-route", 1.25, nodes)
        per_run = (40 * 300 + 672) / 40 * 1.25 + 25.0
        assert parts["training"] == pytest.approx(per_run * 40 / (2 * nodes) / 3600)
        assert parts["evaluation"] == pytest.approx(25_480 * 1.25 / (2 * nodes) / 3600)
        assert parts["reference"] == pytest.approx(104 * 1.25 / 3600)
        assert parts["total"] == pytest.approx(sum(v for k, v in parts.items() if k != "total"))
    # one node of 2 cores: the local estimate (its slots are those of 2 workers), within 5 %
    assert cluster_hours(paper, "two-route", 1.25, 1)["total"] == pytest.approx(
        estimated_hours(paper, "two-route", 1.25), rel=0.05)
    six, sixteen = (cluster_hours(paper, "anaheim", 20.0, n)["training"] for n in (6, 16))
    assert six == sixteen  # 12 runs on 12 CPUs: each run alone


def test_models_of_one_run_get_distinct_readable_names(tmp_path: Path) -> None:
    """Two seeds of a learner become ``label #seed``; a run's initial_model.zip beside its
    model.zip (same label, same seed) gets its file name, never the whole path."""
    from transrl_sumo.evaluation.evaluate import distinct_model_names

    specs = {}
    for seed in (0, 500):
        run = tmp_path / f"seed-{seed}"
        run.mkdir()
        (run / "config.json").write_text(json.dumps({"train": {"algo": "transrl", "seed": seed}}))
        specs[seed] = str(run / "model.zip")
    initial = str(tmp_path / "seed-0" / "initial_model.zip")
    rows = [("ue", "ue"), ("tr", specs[0]), ("tr", specs[500]), ("tr", initial)]
    episodes = pd.DataFrame([{"policy": p, "spec": s, "ttt": 1.0} for p, s in rows])
    named = distinct_model_names(episodes)
    assert named["policy"].tolist() == ["ue", "tr #0 [model.zip]", "tr #500",
                                        "tr #0 [initial_model.zip]"]


def test_the_corridor_study_trains_the_checked_teacher_and_the_papers() -> None:
    """No simulation: on the corridor every default TransRL run has the checked teacher
    (both training seeds, every draw), the paper's pre-DSO teacher runs beside it with the
    first seed, and there is no fallback run; two-route keeps the paper's teacher and its
    fallback run."""
    from transrl_sumo.reproduce import BUDGETS, CHECKED_TEACHER, plan_runs

    small = BUDGETS["small"]
    runs = plan_runs(small, "corridor", 0.1, Path("."))
    transrl = [(run.draw, run.config.teacher_policy, run.config.seed) for run in runs
               if run.config.algo == "transrl"]
    assert transrl == [(d, teacher, seed) for d in (0, 1, 2)
                       for teacher, seed in ((CHECKED_TEACHER, 0), (CHECKED_TEACHER, 500),
                                             ("pre-dso", 0))]
    assert all(run.config.fallback_distance is None for run in runs)
    assert {run.family for run in runs if run.config.teacher_policy == "pre-dso"
            and run.config.algo == "transrl"} == {"transrl(sigma=0.01)"}
    two_route = plan_runs(small, "two-route", 0.1, Path("."))
    assert {run.config.teacher_policy for run in two_route} == {"pre-dso"}
    assert sum(run.config.fallback_distance is not None for run in two_route) == 1


def test_the_anaheim_study_is_one_comparison_per_incident(tmp_path: Path) -> None:
    """No simulation: every run and evaluation of incident X's comparison simulates X (one
    training seed, TransRL / SAC / PPO, UE and pre-DSO as references); the workload and the
    3-h target by hand; the combined report puts each comparison's table under its incident."""
    from transrl_sumo.reproduce import (
        BUDGETS,
        INCIDENTS,
        estimated_hours,
        incidents_report,
        plan_evaluations,
        plan_runs,
        sumo_workload,
    )

    small = BUDGETS["small"]
    assert INCIDENTS["anaheim"] == ("A", "B")
    for incident in INCIDENTS["anaheim"]:
        runs = plan_runs(small, "anaheim", 0.1, tmp_path, incident)
        assert [(r.config.algo, r.config.seed, r.config.incidents) for r in runs] == [
            ("transrl", 0, (incident,)), ("sac", 0, (incident,)), ("ppo", 0, (incident,))]
        (evaluation,) = plan_evaluations(small, "anaheim", tmp_path, runs, incident)
        assert evaluation.incidents == (incident,)
        assert evaluation.references == ("ue", "pre-dso") and len(evaluation.runs) == 3
    load = sumo_workload(small, "anaheim")
    # per incident: TransRL and SAC 30 episodes, PPO 32 (whole rollouts of 4 x 2 workers), on
    # 2 workers; TransRL's 6 imitation + 4 rollouts; UE on the 32 training seeds / 2; 5
    # policies x 30 / 2; references: 8 reward-baseline episodes per incident, the UE solve
    # (20 iterations) and the reward baseline's own (30)
    assert load == {"training": 2 * (30 + 30 + 32) / 2, "teacher": 20.0, "ue_check": 32.0,
                    "reference": 2 * 8 + 20 + 30, "evaluation": 150.0, "validation": 0.0,
                    "selected_evaluation": 0.0, "runs": 6.0}
    assert estimated_hours(small, "anaheim", 23.0) <= 3.0  # 23 s: a meso episode, 2 busy cores

    reports = {}
    for incident, ttt in (("A", 12000.0), ("B", 11000.0)):
        sub = tmp_path / f"incident-{incident}"
        sub.mkdir()
        pd.DataFrame({"policy": ["ue", "pre-dso"], "mean_ttt_veh_h": [ttt, ttt - 1]}).to_csv(
            sub / "summary.csv", index=False)
        (sub / "summary.md").write_text(f"## anaheim, incident {incident}\n\n| policy | mean |\n"
                                        f"|---|---|\n| ue | {ttt} |\n")
        reports[incident] = sub / "report.md"
    report = incidents_report("anaheim", small, tmp_path, reports)
    combined = pd.read_csv(tmp_path / "summary.csv")
    assert list(combined["incident"]) == ["A", "A", "B", "B"]
    assert list(combined["mean_ttt_veh_h"]) == [12000.0, 11999.0, 11000.0, 10999.0]
    text = report.read_text()
    assert text.index("## Incident A (") < text.index("| ue | 12000.0 |") \
        < text.index("## Incident B (") < text.index("| ue | 11000.0 |")
    assert "## anaheim, incident" not in text  # the sub-tables' own titles are dropped
