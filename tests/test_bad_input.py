"""Bad input fails at once, before any simulation or training: one stderr line, exit code 2,
naming the flag (or the file / specification) and the bound. Library errors name fields."""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
import time
from pathlib import Path

import pytest

from tests.conftest import TINY
from transrl_sumo.assignment import AssignmentSpec
from transrl_sumo.cli import main
from transrl_sumo.errors import UsageError
from transrl_sumo.evaluation.evaluate import EvaluationConfig
from transrl_sumo.policies import AssignmentContext
from transrl_sumo.policies.rollout import SimulateConfig
from transrl_sumo.rl.teacher import TeacherConfig
from transrl_sumo.rl.training import TrainConfig
from transrl_sumo.rl.warm_start import WarmStartConfig
from transrl_sumo.settings import SEED_MAX, SettingError, settings_of
from transrl_sumo.sumo.env import EnvConfig

#: Validation alone takes milliseconds; a tiny episode, a training step or a UE solve would not
#: fit in this (the modules are imported above, so imports are not timed).
FAST_S = 2.5

T = str(TINY)
SO = ["solve", T, "--method", "so", "--out", "{out}"]
TRAIN = ["train", T, "--algo", "sac", "--episodes", "2", "--out", "{out}"]
EVAL = ["evaluate", T, "--policies", "ue,shortest", "--episodes", "2", "--out", "{out}"]

#: (id, argv, texts the single error line must contain)
CASES = [
    ("simulate-seed", ["simulate", T, "--seed", "-1"],
     ["--seed must be an integer in [0, 2147483647], got -1"]),
    ("simulate-seed-too-big", ["simulate", T, "--seed", str(SEED_MAX + 1)], ["--seed", "[0,"]),
    ("simulate-last-seed-too-big", ["simulate", T, "--seed", str(SEED_MAX), "--episodes", "2"],
     ["--episodes must be <= 1 with seed 2147483647"]),
    ("mismatch-seed", ["simulate", T, "--mismatch-seed", "-5"], ["--mismatch-seed", "got -5"]),
    ("episodes-0", ["simulate", T, "--episodes", "0"], ["--episodes", "[1, 100000]"]),
    ("episodes-text", ["simulate", T, "--episodes", "ten"],
     ["--episodes must be an integer in [1, 100000], got 'ten'"]),
    ("beta-huge", ["simulate", T, "--beta", "1e6"], ["--beta", "in [0, 1]", "1000000.0"]),
    ("beta-nan", ["simulate", T, "--beta", "nan"], ["--beta", "finite", "got nan"]),
    ("beta-negative", ["simulate", T, "--beta", "-1"], ["--beta", "got -1.0"]),
    ("constant-sum", ["simulate", T, "--policy", "constant:0.995,0"],
     ["constant:0.995,0", "sum to 0.995", "not 1"]),
    ("unknown-policy", ["simulate", T, "--policy", "magic"], ["unknown policy 'magic'"]),
    ("incident", ["simulate", T, "--incident", "meteor"],
     ["--incident", "unknown incident 'meteor'", "crash"]),
    ("incident-twice", ["simulate", T, "--incident", "crash", "--incident", "crash"],
     ["--incident", "'crash' more than once"]),
    ("mismatch-range", ["simulate", T, "--mismatch", "0.5:0.2"],
     ["--mismatch", "0 <= LOW <= HIGH < 1", "0.5:0.2"]),
    ("mismatch-syntax", ["simulate", T, "--mismatch", "0.1"],
     ["--mismatch must look like LOW:HIGH"]),
    ("unknown-flag", ["simulate", T, "--episode-count", "3"], ["unrecognized arguments"]),
    ("missing-network", ["simulate"], ["required: network"]),
    ("demand-negative-seed", [*SO, "--demand", "episode:-1"], ["--demand", "got -1"]),
    ("demand-syntax", [*SO, "--demand", "episode:x"], ["--demand", "'mean' or 'episode:SEED'"]),
    ("solve-beta-negative", [*SO, "--demand", "episode:3", "--beta", "-1"],
     ["--beta", "[0, 1]"]),
    ("solve-beta-huge", [*SO, "--demand", "episode:3", "--beta", "1e6"], ["--beta", "[0, 1]"]),
    ("solve-method", ["solve", T, "--method", "nash", "--out", "{out}"],
     ["--method must be so or ue, got 'nash'"]),
    ("max-iter", [*SO, "--max-iter", "0"], ["--max-iter", "[1, 10000]"]),
    ("dt", [*SO, "--dt", "0"], ["--dt", "[0.1, 60]"]),
    ("mismatch-on-sumo", [*SO, "--model", "sumo", "--mismatch", "0.1:0.2"],
     ["--mismatch applies to the CTM model only"]),
    ("solve-out-file", [*SO[:-1], "{file}"], ["--out", "is a file"]),
    ("solve-out-under-file", [*SO[:-1], "{file}/sub"], ["--out", "lies under the file"]),
    ("sigma-negative", [*TRAIN, "--sigma", "-1"], ["--sigma", "in (0, 1]", "got -1.0"]),
    ("sigma-nan", [*TRAIN, "--sigma", "nan"], ["--sigma", "got nan"]),
    ("sigma-zero", [*TRAIN, "--sigma", "0"], ["--sigma", "in (0, 1]"]),
    ("alpha-nan", [*TRAIN, "--alpha", "nan"], ["--alpha", "or 'auto'", "got nan"]),
    ("teacher-one-candidate", [*TRAIN, "--teacher-policy", "best-of:pre-dso"],
     ["--teacher-policy", "best-of: needs 2 to 8", "'best-of:pre-dso'"]),
    ("teacher-unknown-candidate", [*TRAIN, "--teacher-policy", "best-of:pre-dso,magic"],
     ["--teacher-policy", "candidate 'magic'", "must be one of"]),
    ("teacher-unknown", [*TRAIN, "--teacher-policy", "magic"],
     ["--teacher-policy", "got 'magic'", "best-of:P1,P2,..."]),
    ("alpha-negative", [*TRAIN, "--alpha", "-1"], ["--alpha", "[0, 100]"]),
    ("alpha-text", [*TRAIN, "--alpha", "automatic"],
     ["--alpha must be a number or 'auto', got 'automatic'"]),
    ("checkpoint-every-0", [*TRAIN, "--checkpoint-every", "0"],
     ["--checkpoint-every", "[1, 100000]"]),
    ("checkpoint-every-negative", [*TRAIN, "--checkpoint-every", "-1"],
     ["--checkpoint-every", "got -1"]),
    ("ue-iterations-0", [*TRAIN, "--ue-iterations", "0"], ["--ue-iterations", "[1, 1000]"]),
    ("train-seed", [*TRAIN, "--seed", "-1"], ["--seed", "got -1"]),
    ("n-envs-0", [*TRAIN, "--n-envs", "0"], ["--n-envs", "[1, 64]"]),
    ("n-envs-huge", [*TRAIN, "--n-envs", "1000"], ["--n-envs", "[1, 64]"]),
    ("fallback-negative", [*TRAIN, "--fallback-distance", "-0.1"],
     ["--fallback-distance", "got -0.1"]),
    ("fallback-needs-transrl", ["train", T, "--algo", "sac", "--episodes", "2",
                                "--fallback-distance", "0.1", "--out", "{out}"],
     ["--fallback-distance", "needs algo transrl"]),
    ("train-algo", ["train", T, "--algo", "dqn", "--episodes", "2", "--out", "{out}"],
     ["argument --algo: invalid choice: 'dqn'"]),
    ("train-out-file", [*TRAIN[:-1], "{file}"], ["--out", "is a file"]),
    ("train-incident", [*TRAIN, "--incident", "meteor"],
     ["--incident", "unknown incident 'meteor'", "crash"]),
    ("train-incident-twice", [*TRAIN, "--incident", "crash", "--incident", "crash"],
     ["--incident", "'crash' more than once"]),
    ("train-incident-meso-lanes", [*TRAIN, "--sumo-mode", "meso", "--incident", "crash"],
     ["--incident", "'crash' closes lanes", "meso_lane_queue = true"]),
    ("train-sumo-mode", [*TRAIN, "--sumo-mode", "mesa"],
     ["argument --sumo-mode: invalid choice: 'mesa'"]),
    ("train-guidance", [*TRAIN, "--guidance", "vms"],
     ["argument --guidance: invalid choice: 'vms'"]),
    ("policies-twice", ["evaluate", T, "--policies", "shortest,shortest", "--out", "{out}"],
     ["--policies", "'shortest' more than once"]),
    ("policies-empty", ["evaluate", T, "--policies", ",", "--out", "{out}"],
     ["--policies needs at least one policy"]),
    ("policies-unknown-after-ue", ["evaluate", T, "--policies", "ue,nonsense", "--out", "{out}"],
     ["unknown policy 'nonsense'"]),
    ("model-missing", ["evaluate", T, "--policies", "ue,{tmp}/run/none.zip", "--out", "{out}"],
     ["none.zip: no such model file"]),
    ("model-config-corrupt", ["evaluate", T, "--policies", "ue,{model}", "--out", "{out}"],
     ["config.json: not valid JSON"]),
    ("eval-workers-0", [*EVAL, "--workers", "0"], ["--workers", "[1, 64]"]),
    ("eval-episodes-0", [*EVAL, "--episodes", "0"], ["--episodes", "[1, 100000]"]),
    ("eval-seed", [*EVAL, "--seed", "-1"], ["--seed", "got -1"]),
    ("eval-beta", [*EVAL, "--beta", "2"], ["--beta", "[0, 1]"]),
    ("eval-incident", [*EVAL, "--incident", "meteor"], ["--incident", "'meteor'"]),
    ("eval-incident-meso-lanes", [*EVAL, "--sumo-mode", "meso", "--incident", "crash"],
     ["--incident", "'crash' closes lanes", "meso_lane_queue = true"]),
    ("eval-sumo-mode", [*EVAL, "--sumo-mode", "mesa"],
     ["argument --sumo-mode: invalid choice: 'mesa'"]),
    ("eval-guidance", [*EVAL, "--guidance", "vms"],
     ["argument --guidance: invalid choice: 'vms'"]),
    ("eval-out-file", [*EVAL[:-1], "{file}"], ["--out", "is a file"]),
    ("reproduce-workers-0", ["reproduce", "two-route", "--workers", "0", "--out", "{out}"],
     ["--workers", "[1, 64]"]),
    ("reproduce-out-file", ["reproduce", "two-route", "--out", "{file}"], ["--out", "is a file"]),
    ("reproduce-budget", ["reproduce", "two-route", "--budget", "huge"],
     ["argument --budget: invalid choice"]),
    # an invalid scenario (or its calibration.toml) is refused before --out is created
    ("solve-bad-calibration", ["solve", "{bad}", "--method", "so", "--out", "{out}"],
     ["{bad}/calibration.toml: links.nowhere: unknown edge 'nowhere'"]),
    ("solve-bad-scenario", ["solve", "{broken}", "--method", "ue", "--out", "{out}/deeper"],
     ["{broken}/scenario.toml: unknown key 'colour'"]),
    ("train-bad-calibration", ["train", "{bad}", "--algo", "sac", "--episodes", "2", "--out",
                               "{out}"], ["{bad}/calibration.toml: links.nowhere"]),
    ("evaluate-bad-calibration", ["evaluate", "{bad}", "--policies", "ue", "--out", "{out}"],
     ["{bad}/calibration.toml: links.nowhere"]),
    ("simulate-bad-calibration", ["simulate", "{bad}"], ["{bad}/calibration.toml: links.nowhere"]),
    ("baseline-bad-calibration", ["baseline", "{bad}"], ["{bad}/calibration.toml: links.nowhere"]),
    ("calibrate-bad-scenario", ["calibrate", "{broken}"],
     ["{broken}/scenario.toml: unknown key 'colour'"]),
    ("import-bad-source", ["import", "tntp", "{tmp}/garbage.tntp", "{tmp}/garbage.tntp",
                           "--out", "{out}/scenario"], ["garbage.tntp", "not a TNTP file"]),
]


@pytest.fixture
def places(tmp_path: Path) -> dict[str, str]:
    """``{out}`` (not created), ``{file}`` (a file), ``{model}`` (a model.zip whose
    config.json is corrupt), ``{bad}`` (the tiny scenario with an invalid calibration.toml),
    ``{broken}`` (with an invalid scenario.toml), ``{tmp}`` (holding garbage.tntp)."""
    (tmp_path / "a-file").write_text("not a directory\n")
    (tmp_path / "garbage.tntp").write_text("not a TNTP file\n")
    bad, broken = tmp_path / "bad", tmp_path / "broken"
    for directory in (bad, broken):
        shutil.copytree(TINY, directory)
    (bad / "calibration.toml").write_text("[links.nowhere]\ncapacity = 1.0\n")
    toml = broken / "scenario.toml"
    toml.write_text('colour = "red"\n' + toml.read_text())  # a top-level key
    run = tmp_path / "run"
    run.mkdir()
    (run / "model.zip").write_bytes(b"PK\x05\x06" + bytes(18))  # an empty zip archive
    (run / "config.json").write_text('{"train": {"algo": "sac"')  # truncated
    return {"out": str(tmp_path / "out"), "file": str(tmp_path / "a-file"),
            "model": str(run / "model.zip"), "tmp": str(tmp_path), "bad": str(bad),
            "broken": str(broken)}


@pytest.mark.parametrize("argv,texts", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_fails_at_once_in_one_line(argv: list[str], texts: list[str],
                                             places: dict[str, str], capsys) -> None:
    argv = [a.format(**places) for a in argv]
    started = time.perf_counter()
    code = main(argv)
    elapsed = time.perf_counter() - started
    captured = capsys.readouterr()
    assert code == 2, captured.err
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("transrl-sumo: error: "), lines[0]
    for text in texts:
        text = text.format(**places)
        assert text in lines[0], (text, lines[0])
    assert captured.out == ""  # no episode ran, nothing was reported
    assert elapsed < FAST_S, f"{elapsed:.2f} s: something ran before the check"
    out = Path(places["out"])
    assert not out.exists(), "a refused run left a new folder behind"


def test_unwritable_out_is_refused_before_work(tmp_path: Path, capsys) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    # root writes through permissions: /proc refuses new directories to everyone
    out = Path("/proc/transrl-out") if os.geteuid() == 0 else locked / "out"
    try:
        code = main([a.format(out=out) for a in SO])
    finally:
        locked.chmod(0o700)
    err = capsys.readouterr().err.splitlines()
    assert code == 2 and len(err) == 1 and "--out" in err[0] and "cannot write" in err[0]


# -- library errors name fields ---------------------------------------------------------------

CONFIGS = [EnvConfig, AssignmentSpec, AssignmentContext, EvaluationConfig, TrainConfig,
           TeacherConfig, WarmStartConfig, SimulateConfig]
REQUIRED = {EvaluationConfig: {"policies": ("ue",)}}


def _make(owner: type, **values):
    return owner(**{**REQUIRED.get(owner, {}), **values})


def test_library_errors_name_the_class_and_field() -> None:
    with pytest.raises(SettingError) as caught:
        EnvConfig(beta=-1)
    assert caught.value.owner is EnvConfig and caught.value.field == "beta"
    assert str(caught.value) == ("EnvConfig.beta must be a finite number in [0, 1] (SD = beta x "
                                 "mean demand; above 1 it is no longer a demand model), got -1")
    assert isinstance(caught.value, UsageError)  # one line in the CLI, exit 2
    with pytest.raises(SettingError, match=r"^TrainConfig\.sigma must be a finite number in "
                                           r"\(0, 1\]"):
        TrainConfig(sigma=-1.0)
    with pytest.raises(SettingError, match=r"^AssignmentSpec\.max_iterations "):
        AssignmentSpec(max_iterations=0)
    with pytest.raises(SettingError, match=r"^TrainConfig\.alpha .* or 'auto'"):
        TrainConfig(alpha=float("inf"))
    assert TrainConfig(alpha="auto").alpha == "auto"
    for message in (str(e) for e in _errors()):
        assert "--" not in message.split(" got ")[0], message  # fields, not flags


def _errors() -> list[SettingError]:
    found = []
    for owner, values in [(EnvConfig, {"reward": "speed"}), (AssignmentSpec, {"dt": 0.0}),
                          (AssignmentContext, {"mismatch": (0.3, 0.1)}),
                          (TrainConfig, {"checkpoint_episodes": 0}),
                          (EvaluationConfig, {"workers": 0})]:
        with pytest.raises(SettingError) as caught:
            _make(owner, **values)
        found.append(caught.value)
    return found


@pytest.mark.parametrize("owner", CONFIGS, ids=[c.__name__ for c in CONFIGS])
def test_every_number_is_bounded_finite_and_typed(owner: type) -> None:
    """Every default passes; NaN, inf, a value beyond each bound and a wrong type are refused,
    naming the field."""
    _make(owner)
    numbers = 0
    for name, (_, meta) in settings_of(owner).items():
        if not (meta.integer or meta.number):
            continue
        numbers += 1
        bad: list[object] = ["1"]
        if meta.number:
            bad += [math.nan, math.inf, -math.inf]
        else:
            bad += [1.5, True]
        assert meta.low is not None and meta.high is not None, f"{name} needs both bounds"
        bad += [meta.low if meta.low_open else meta.low - 1,
                meta.high if meta.high_open else meta.high + 1]
        for value in bad:
            with pytest.raises(SettingError) as caught:
                _make(owner, **{name: value})
            assert caught.value.field == name and caught.value.owner is owner
        if not meta.high_open:  # the bound itself is valid (one episode: its seed is the last)
            _make(owner, **{name: meta.high, **({"episodes": 1} if name == "seed" and
                                                 "episodes" in settings_of(owner) else {})})
    assert numbers >= 1


def test_one_beta_default_for_every_configuration() -> None:
    from transrl_sumo.demand import DEFAULT_BETA, MAX_BETA

    for owner in (EnvConfig, AssignmentSpec, EvaluationConfig, TrainConfig):
        field, meta = settings_of(owner)["beta"]
        assert field.default == DEFAULT_BETA and (meta.low, meta.high) == (0.0, MAX_BETA)


def test_constant_ratios_within_rounding_are_accepted(capsys) -> None:
    assert main(["simulate", T, "--policy", "constant:0.3333333,0.6666667", "--json"]) == 0
    assert capsys.readouterr().err == ""


def test_absurd_demand_is_refused_before_scheduling() -> None:
    import numpy as np

    from transrl_sumo.demand import (
        MAX_EPISODE_VEHICLES,
        check_total,
        realise_demand,
        sample_rates,
    )
    from transrl_sumo.scenario import load_scenario

    tiny = load_scenario(TINY)
    with pytest.raises(UsageError, match=f"above the limit of {MAX_EPISODE_VEHICLES:,}"):
        realise_demand(tiny, 1e6, 0)  # 2.1e7 vehicles in four minutes
    with pytest.raises(UsageError, match=r"demand seed must be an integer in \[0, "):
        sample_rates(tiny, 0.1, -1)
    rates = np.full((2, 4), 9e9)  # veh/h: 2 ODs x 4 intervals of 60 s = 1.2e9 vehicles
    with pytest.raises(UsageError, match=r"^mean demand totals 1.2e\+09 vehicles, above"):
        check_total(rates, 60, "mean demand")
    check_total(np.full((2, 4), MAX_EPISODE_VEHICLES * 3600 / (8 * 60)), 60, "exactly at it")


def test_a_setting_default_must_pass_its_own_bounds() -> None:
    from transrl_sumo.settings import setting

    with pytest.raises(ValueError, match="default 0 of a setting must be an integer >= 1"):
        dataclasses.make_dataclass("Bad", [("n", int, setting(0, help="n", low=1))])
