"""SUMO-facing faults: refused options, SUMO's own error output, the GUI, temporary directories,
and the SUMO loader driving the session directly (real SUMO, tiny scenario, each case fast)."""

from __future__ import annotations

import multiprocessing
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import TINY, tiny_toml
from tests.sumo_stats import trip_statistics
from transrl_sumo.actions import largest_remainder, ratios_to_sticks, sticks_to_ratios
from transrl_sumo.errors import SimulationError, UsageError
from transrl_sumo.scenario import load_scenario
from transrl_sumo.sumo import EnvConfig, RoutingEnv, SumoOptions, SumoSession
from transrl_sumo.sumo.loader import SumoLoader
from transrl_sumo.sumo.session import WORKDIR_PREFIX

# -- the model comes from the scenario: --mesosim and its options are refused in --sumo-args ----


@pytest.mark.parametrize(("args", "option"), [
    ("--mesosim true", "--mesosim"), ("--mesosim=true", "--mesosim"), ("--mesosim", "--mesosim"),
    ("--mesosim false", "--mesosim"), ("--no-warnings true --mesosim on", "--mesosim"),
    ("--meso-edgelength 50", "--meso-edgelength"),
    ("--meso-junction-control=true", "--meso-junction-control"),
    ("--meso-lane-queue false", "--meso-lane-queue"), ("--meso-tauff 1.7", "--meso-tauff"),
    ("--meso-ltm true", "--meso-ltm"),
])
def test_the_sumo_model_is_refused_in_passthrough_in_one_line(args: str, option: str) -> None:
    with pytest.raises(UsageError) as info:
        SumoOptions.from_string(args)
    text = str(info.value)
    assert text.startswith(f"SUMO option {option} ") and "\n" not in text
    assert "[simulation]" in text


@pytest.mark.parametrize("args", ["--meso-ltm false", "--meso-overtaking true"])
def test_other_meso_options_pass_through(args: str) -> None:
    env = RoutingEnv(load_scenario(TINY), EnvConfig(sumo=SumoOptions.from_string(args)))
    env.reset(seed=0, options={"demand": "mean"})
    obs, *_ = env.step(np.array([1.0]))  # the 10 vehicles of interval 0, all over 'a'
    env.close()
    assert round(obs[1] * 1800 / 60) >= 1  # some passed a's loop
    assert 0.5 < obs[3] <= 1.3  # and were measured at about a's speed limit


# -- SUMO's own error lines become one line; the full text is on .detail ------------------------


@pytest.mark.parametrize(("args", "first", "also_in_detail"), [
    ("--no-such-option 3",
     "SUMO refused to start: On processing option '--no-such-option': No option with the name "
     "'no-such-option' exists.", "The parameter '3' is not allowed in this context."),
    ("--weight-files /nonexistent/weights.xml",
     "SUMO refused to start: File '/nonexistent/weights.xml' is not accessible", "TraCIException"),
    ("--time-to-teleport abc", "SUMO refused to start: Invalid Number Format (double) abc",
     "TraCIException"),
])
def test_sumo_start_errors_are_one_line_with_detail(args, first, also_in_detail, capfd) -> None:
    session = SumoSession(load_scenario(TINY), SumoOptions.from_string(args))
    with pytest.raises(SimulationError) as info:
        session.start(seed=0)
    text = str(info.value)
    assert text.startswith(first) and "\n" not in text, text
    assert also_in_detail in info.value.detail
    assert capfd.readouterr().err == ""  # nothing of SUMO's reached the console
    assert not session.is_running
    good = SumoSession(load_scenario(TINY))
    good.start(seed=0)  # libsumo is usable again after the failure
    good.close()


@pytest.mark.parametrize("args", [
    "--statistic-output /nonexistent/stats.xml", "--tripinfo-output=/nonexistent/trips.xml",
    "--error-log /nonexistent/errors.txt",
])
def test_output_file_in_a_missing_directory_is_refused_before_start(args, capfd) -> None:
    """A bad --statistic-output would leave libsumo unable to close or start again."""
    session = SumoSession(load_scenario(TINY), SumoOptions.from_string(args))
    with pytest.raises(UsageError, match=r"^SUMO option --[a-z-]+ /nonexistent/[a-z]+\.[a-z]+: "
                                         r"directory /nonexistent does not exist$"):
        session.start(seed=0)
    assert capfd.readouterr().err == ""
    good = SumoSession(load_scenario(TINY), SumoOptions.from_string("--tripinfo-output NUL"))
    good.start(seed=0)  # this process can still run SUMO
    good.close()


def test_cli_prints_one_line_for_a_sumo_start_error(capfd) -> None:
    from transrl_sumo.cli import main

    code = main(["simulate", str(TINY), "--episodes", "1", "--sumo-args", "--no-such-option 3"])
    err = capfd.readouterr().err
    assert code == 2
    assert err.splitlines() == ["transrl-sumo: error: SUMO refused to start: On processing "
                                "option '--no-such-option': No option with the name "
                                "'no-such-option' exists."]


# -- sumo-gui: refused at once without a display, a broken display fails fast ------------------


@pytest.mark.parametrize(("display", "message"), [
    (None, "sumo-gui needs a display, but neither DISPLAY nor WAYLAND_DISPLAY is set"),
    (":987", "could not start sumo-gui: "),  # no X server there: sumo-gui exits at once
])
def test_gui_without_a_usable_display_fails_in_one_line_quickly(display, message, monkeypatch,
                                                                capfd) -> None:
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if display is None:
        monkeypatch.delenv("DISPLAY", raising=False)
    else:
        monkeypatch.setenv("DISPLAY", display)
    session = SumoSession(load_scenario(TINY), SumoOptions(gui=True))
    started = time.perf_counter()
    with pytest.raises(SimulationError) as info:
        session.start(seed=0)
    elapsed = time.perf_counter() - started
    assert str(info.value).startswith(message) and "\n" not in str(info.value)
    assert elapsed < (0.5 if display is None else 5.0)  # TraCI's default retried for 62 s
    captured = capfd.readouterr()
    assert captured.err == "" and "Retrying" not in captured.out
    assert not session.is_running


# -- no temporary directory is left behind -----------------------------------------------------


@pytest.fixture
def private_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A temporary directory of this test's own, used by ``tempfile`` here and in children."""
    directory = tmp_path / "tmp"
    directory.mkdir()
    monkeypatch.setenv("TMPDIR", str(directory))
    monkeypatch.setattr(tempfile, "tempdir", None)  # re-read TMPDIR
    assert tempfile.gettempdir() == str(directory)
    return directory


def _left(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.glob(f"{WORKDIR_PREFIX}*"))


def test_closing_an_env_removes_its_directory(private_tmp: Path) -> None:
    env = RoutingEnv(load_scenario(TINY), EnvConfig(beta=0.0))
    assert _left(private_tmp) == []  # created lazily
    env.reset(seed=0)
    assert len(_left(private_tmp)) == 1  # the detector file lives here while SUMO runs
    env.step(np.array([0.5]))
    env.close()
    assert _left(private_tmp) == []
    env.reset(seed=1)  # a new episode makes a new one, the episode's end removes it
    done = False
    while not done:
        *_, done, _, _ = env.step(np.array([0.5]))
    assert _left(private_tmp) == []


_CHILD = """
import numpy as np
from transrl_sumo.scenario import load_scenario
from transrl_sumo.sumo import RoutingEnv
env = RoutingEnv(load_scenario({tiny!r}))
env.reset(seed=0)
env.step(np.array([0.5]))
import tempfile, pathlib
print(len(list(pathlib.Path(tempfile.gettempdir()).glob("{prefix}*"))))
"""  # exits mid-episode without closing the env


def test_a_process_exiting_mid_episode_leaves_no_directory(private_tmp: Path) -> None:
    code = _CHILD.format(tiny=str(TINY), prefix=WORKDIR_PREFIX)
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            cwd=Path(__file__).parent.parent, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "1"  # it had one while running...
    assert _left(private_tmp) == []  # ... and removed it at exit


def _worker_init(tmp: str) -> None:
    tempfile.tempdir = tmp
    global _WORKER_ENV
    _WORKER_ENV = RoutingEnv(load_scenario(TINY))
    _WORKER_ENV.reset(seed=0)  # mid-episode when the pool shuts down


def _worker_task(_: int) -> int:
    return len(list(Path(tempfile.gettempdir()).glob(f"{WORKDIR_PREFIX}*")))


def test_a_pool_worker_exiting_mid_episode_leaves_no_directory(private_tmp: Path) -> None:
    """Evaluate's workers: forkserver processes, which skip atexit and __del__ at exit."""
    context = multiprocessing.get_context("forkserver")
    with ProcessPoolExecutor(1, mp_context=context, initializer=_worker_init,
                             initargs=(str(private_tmp),)) as pool:
        assert pool.submit(_worker_task, 0).result(timeout=60) == 1
    assert _left(private_tmp) == []


# -- the SUMO loader drives the session with the given float64 ratios of every OD ---------------


def _entered_by_path(scenario, vehicles, ratios) -> tuple[int, int]:
    """Vehicles that took path 0 (over 'a') and path 1 (over 'b1') in a SUMO loading."""
    loader = SumoLoader(scenario)
    loading = loader.load(vehicles, ratios)
    assert loading.arrivals_per_interval.sum() == vehicles.sum()  # all arrived
    entered = dict(zip(loader.link_ids, loading.entered[-1], strict=False))
    return int(entered["a"]), int(entered["b1"])


def test_loader_applies_the_ratios_of_an_uncontrolled_od(make_scenario, private_tmp) -> None:
    toml = tiny_toml(paths='paths = [["in", "a", "out"], ["in", "b1", "b2", "out"]]\n'
                           "controlled = false")
    scenario = load_scenario(make_scenario(toml))
    assert not scenario.ods[0].controlled and scenario.ods[0].baseline == (1.0, 0.0)
    vehicles = np.array([[5.0, 4.0, 0.0, 0.0]])
    ratios = [np.array([[0.2, 0.8], [0.0, 1.0], [0.5, 0.5], [0.5, 0.5]])]
    # given ratios: (1, 4) then (0, 4); the baseline would put all 9 on path 0
    assert _entered_by_path(scenario, vehicles, ratios) == (1, 8)
    assert _left(private_tmp) == []  # the loader's directories are gone too


def test_loader_ratios_are_not_quantised_through_float32(make_scenario) -> None:
    scenario = load_scenario(make_scenario())
    vehicles = np.array([[5.0, 0.0, 0.0, 0.0]])
    ratios = [np.array([[0.7, 0.3]] * 4)]
    # 5 x (0.7, 0.3) = (3.5, 1.5): a tie, the lower path gets the extra vehicle: (4, 1).
    # Through a float32 stick 0.7 becomes 0.69999999 and the split (3, 2).
    through_float32 = sticks_to_ratios(ratios_to_sticks(ratios[0][0]).astype(np.float32))
    assert list(largest_remainder(5, ratios[0][0])) == [4, 1]
    assert list(largest_remainder(5, through_float32)) == [3, 2]
    assert _entered_by_path(scenario, vehicles, ratios) == (4, 1)


def test_loader_ttt_equals_sumo_statistics(make_scenario, tmp_path) -> None:
    scenario = load_scenario(make_scenario())
    stats_file = tmp_path / "stats.xml"
    loader = SumoLoader(scenario, SumoOptions(extra_args=("--statistic-output",
                                                          str(stats_file))), seed=3)
    vehicles = np.array([[40.0, 60.0, 30.0, 10.0]])
    ratios = [np.tile([0.35, 0.65], (4, 1))]
    loading = loader.load(vehicles, ratios)
    stats = trip_statistics(stats_file)
    assert stats["count"] == 140 and loading.arrivals_per_interval.sum() == 140
    assert loading.ttt == pytest.approx(stats["totalTravelTime"] + stats["totalDepartDelay"],
                                        abs=1e-6)
    # the run ends once the last vehicle arrived, not at the cut-off
    assert loading.times[-1] < scenario.timing.cutoff
    assert loader.load(vehicles, ratios).ttt == loading.ttt  # deterministic


@pytest.mark.parametrize(("counts", "ratios", "message"), [
    ([5], [[0.5]], "OD 'main' has 2 paths"),
    ([5], [[0.5, np.nan]], "must be finite and >= 0"),
    ([5], [[0.0, 0.0]], "all 0 for 5 vehicles"),
    ([2.5], [[0.5, 0.5]], "non-negative integers"),
    ([5, 1], [[0.5, 0.5]], "one count and one ratio vector for each of the 1 ODs"),
])
def test_insert_interval_checks_its_input(counts, ratios, message) -> None:
    session = SumoSession(load_scenario(TINY))
    session.start(seed=0)
    try:
        with pytest.raises(ValueError, match=message.replace("(", r"\(")):
            session.insert_interval(0, np.array(counts), [np.array(r) for r in ratios])
        assert session.insert_interval(0, np.array([0]), [np.array([0.0, 0.0])]) == {
            "main": [0.0, 0.0]}  # no vehicles: any ratios do
    finally:
        session.close()
