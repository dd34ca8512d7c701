"""The stored UE baseline (``transrl-sumo baseline``, ``ue_baseline.json``).

Fixture ``tests/data/ue-tiny``: a diverge at n1 into a long two-lane route ``a`` ending in a
one-lane 1800 veh/h section ``a2`` (its queue stays on ``a``, so it does not spill back over
the diverge) and a slower uncongested route ``b1 b2`` (34.8 s more at free flow); a controlled
OD ``main`` and an uncontrolled OD ``bg`` on the same two paths, 1200 / 3000 / 3000 / 600 veh/h
in the four 60-s intervals together.
"""

from __future__ import annotations

import json
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from transrl_sumo.assignment import (
    UEBaselineSpec,
    solve_ue_baseline,
    store_ue_baseline,
)
from transrl_sumo.cli import main
from transrl_sumo.demand import realise_demand
from transrl_sumo.dta import CTMLoader, SolverConfig, solve
from transrl_sumo.dta.costs import path_costs
from transrl_sumo.dta.msa import relative_gap
from transrl_sumo.errors import ScenarioError, UsageError
from transrl_sumo.scenario import load_scenario
from transrl_sumo.scenario.fingerprint import scenario_fingerprint
from transrl_sumo.scenario.ue_baseline import UE_BASELINE_FILE, paths_digest
from transrl_sumo.sumo import EnvConfig, RoutingEnv, SumoOptions

UE_TINY = Path(__file__).parent / "data" / "ue-tiny"
CTM = UEBaselineSpec(model="ctm", max_iterations=100)
#: Stored ratios of the uncontrolled OD per interval, and its vehicles per interval at mean
#: demand (600, 1200, 1200, 300 veh/h x 60 s): largest remainder gives the counts by hand.
STORED = [[1.0, 0.0], [0.5, 0.5], [0.25, 0.75], [0.4, 0.6]]
BG_VEHICLES = [10, 20, 20, 5]
BG_COUNTS = [[10, 0], [10, 10], [5, 15], [2, 3]]


@pytest.fixture
def ue_dir(tmp_path: Path) -> Path:
    directory = tmp_path / "ue-tiny"
    shutil.copytree(UE_TINY, directory)
    return directory


def _write(directory: Path, ratios: dict[str, list[list[float]]], **change) -> Path:
    """A hand-made baseline file for ``directory``'s ODs (``change``: top-level overrides;
    both ODs of ue-tiny have the same paths, so every entry gets their digest)."""
    scenario = load_scenario(directory)
    data = {"format": 1, "scenario": "", "settings": {}, "gap": 0.0, "ttt": 0.0,
            "iterations": 1, "best_iteration": 0, "seconds": 0.0, "intervals": 4,
            "ods": {od: {"paths": paths_digest(scenario.ods[0].paths), "ratios": r}
                    for od, r in ratios.items()}}
    data.update(change)
    file = directory / UE_BASELINE_FILE
    file.write_text(json.dumps(data))
    return file


def test_ctm_baseline_equalises_used_paths_and_round_trips(ue_dir: Path) -> None:
    scenario = load_scenario(ue_dir)
    assert scenario.ue_baseline_file is None
    stored = solve_ue_baseline(scenario, CTM)
    assert set(stored.ratios) == {"main", "bg"}  # controlled ODs are in the equilibrium too
    assert stored.gap < 1e-3 and stored.iterations <= 100
    bg = np.array(stored.ratios["bg"])
    # interval 0 (1200 veh/h) stays on the free-flow route a; the a2 queue of the 3000-veh/h
    # peak pushes a share onto route b in interval 2
    assert bg[0].tolist() == [1.0, 0.0] and bg[2, 1] > 0.3
    assert np.allclose(bg.sum(axis=1), 1.0)

    # the stored ratios, loaded again, give the gap stored and equal travel times where
    # both paths carry a share
    path = store_ue_baseline(scenario, stored)
    assert path == ue_dir / UE_BASELINE_FILE
    again = load_scenario(ue_dir)
    assert again.ue_baseline_file == path
    assert again.od("bg").baseline_by_interval == stored.ratios["bg"]
    assert again.od("bg").baseline_at(2) == stored.ratios["bg"][2]
    assert again.od("main").baseline == (1.0, 0.0)  # the static baseline is kept
    vehicles = realise_demand(again, 0.0, None).counts.astype(float)
    ratios = [np.array(stored.ratios[od.id]) for od in again.ods]
    loading = CTMLoader(again).load(vehicles, ratios)
    costs = path_costs(loading, 60, 4, [2, 2], "travel_time")
    everyone = (True, True)
    assert relative_gap(again, vehicles, ratios, costs, everyone) == pytest.approx(stored.gap)
    assert loading.ttt == pytest.approx(stored.ttt)
    # interval 2 splits (0.39 / 0.61) at 134.55 s on both routes; the others keep route a,
    # the cheaper one (106-125 s against 134-138 s), up to an MSA residue below 5 %
    assert [bool((r > 0.05).all()) for r in ratios[1]] == [False, False, True, False]
    for i in range(2):
        for k in range(4):
            used = ratios[i][k] > 0.05
            if used.all():  # both used: equal travel times (0.002 s apart here)
                assert abs(costs[i][k, 0] - costs[i][k, 1]) < 0.05
            else:  # one used: it is the cheaper one
                assert costs[i][k, int(np.argmax(ratios[i][k]))] == costs[i][k].min()


def test_same_settings_same_file(ue_dir: Path, tmp_path: Path) -> None:
    scenario = load_scenario(ue_dir)
    first, second = (solve_ue_baseline(scenario, CTM) for _ in range(2))
    assert first.ratios == second.ratios and first.gap == second.gap
    sumo = UEBaselineSpec(model="sumo", max_iterations=3, seed=7)
    one, two = (solve_ue_baseline(scenario, sumo) for _ in range(2))
    assert one.ratios == two.ratios and one.ttt == two.ttt
    assert one.settings["seed"] == 7 and one.settings["model"] == "sumo"


def test_fingerprint_changes_only_with_the_file(ue_dir: Path) -> None:
    plain = scenario_fingerprint(load_scenario(ue_dir))
    assert scenario_fingerprint(load_scenario(ue_dir)) == plain
    _write(ue_dir, {"main": STORED, "bg": STORED})
    with_file = scenario_fingerprint(load_scenario(ue_dir))
    _write(ue_dir, {"main": STORED, "bg": [[1.0, 0.0]] * 4})
    other = scenario_fingerprint(load_scenario(ue_dir))
    (ue_dir / UE_BASELINE_FILE).unlink()
    assert len({plain, with_file, other}) == 3
    assert scenario_fingerprint(load_scenario(ue_dir)) == plain


def _driven(routes_file: Path, od: str) -> np.ndarray:
    """(interval, path) vehicles of ``od`` by SUMO's --vehroute-output (driven edges); a
    vehicle's id is ``{od}.{departure interval}.{index}``."""
    counts = np.zeros((4, 2), dtype=int)
    for vehicle in ET.parse(routes_file).getroot().iter("vehicle"):
        name, interval, _ = vehicle.get("id").split(".")
        if name == od:
            edges = vehicle.find("route").get("edges").split()
            counts[int(interval), 0 if "a" in edges else 1] += 1
    return counts


def test_sumo_session_dispatches_uncontrolled_od_by_stored_ratios(ue_dir: Path,
                                                                  tmp_path: Path) -> None:
    _write(ue_dir, {"main": STORED, "bg": STORED})
    scenario = load_scenario(ue_dir)
    assert realise_demand(scenario, 0.0, None).counts[1].tolist() == BG_VEHICLES
    routes = tmp_path / "vehroutes.xml"
    env = RoutingEnv(scenario, EnvConfig(beta=0.0, sumo=SumoOptions(
        extra_args=("--vehroute-output", str(routes)))))
    env.reset(seed=0)
    done, applied = False, []
    while not done:  # the controlled OD all on path 1 (the action is its stick)
        _, _, done, _, info = env.step(np.array([1.0], dtype=np.float32))
        applied.append(info["applied_ratios"]["bg"])
    env.close()
    assert applied == STORED
    assert _driven(routes, "bg").tolist() == BG_COUNTS
    assert _driven(routes, "main")[:, 1].sum() == 0


def test_ctm_loading_and_solves_use_the_stored_ratios(ue_dir: Path) -> None:
    _write(ue_dir, {"main": STORED, "bg": STORED})
    scenario = load_scenario(ue_dir)
    vehicles = realise_demand(scenario, 0.0, None).counts.astype(float)
    loader = CTMLoader(scenario)
    solution = solve(loader, vehicles, SolverConfig(method="so", max_iterations=3))
    np.testing.assert_array_equal(solution.ratios[1], STORED)  # bg held at the stored split
    # vehicles entering 'b1' in the CTM: main all on route a, bg by the stored ratios
    all_on_a = [np.tile([1.0, 0.0], (4, 1))] * 2
    split = [np.tile([1.0, 0.0], (4, 1)), np.array(STORED)]
    b1 = loader.network.link_ids.index("b1")
    on_b = [loader.load(vehicles, r).entered[-1, b1] for r in (all_on_a, split)]
    expected = 10 * 0.0 + 20 * 0.5 + 20 * 0.75 + 5 * 0.6  # 28 vehicles
    assert on_b[0] == pytest.approx(0.0) and on_b[1] == pytest.approx(expected)
    # the solver's first iterate: main on its free-flow path, bg on the stored split
    first = solve(loader, vehicles, SolverConfig(method="due", max_iterations=1))
    assert first.loading.entered[-1, b1] == pytest.approx(expected)


def test_explicit_baseline_wins_and_is_held(ue_dir: Path) -> None:
    toml = ue_dir / "scenario.toml"
    toml.write_text(toml.read_text().replace("controlled = false",
                                             "controlled = false\nbaseline = [0.5, 0.5]"))
    scenario = load_scenario(ue_dir)
    stored = solve_ue_baseline(scenario, UEBaselineSpec(model="ctm", max_iterations=5))
    assert set(stored.ratios) == {"main"}
    store_ue_baseline(scenario, stored)
    again = load_scenario(ue_dir)
    assert again.od("bg").baseline_by_interval is None and again.od("bg").baseline_at(1) == (
        0.5, 0.5)
    assert again.od("main").baseline_by_interval == stored.ratios["main"]


def test_stale_contents_warn_once(ue_dir: Path, caplog) -> None:
    store_ue_baseline(load_scenario(ue_dir),
                      solve_ue_baseline(load_scenario(ue_dir),
                                        UEBaselineSpec(model="ctm", max_iterations=2)))
    caplog.clear()
    load_scenario(ue_dir)
    assert not caplog.records
    toml = ue_dir / "scenario.toml"
    toml.write_text(toml.read_text().replace("600.0, 1800.0", "700.0, 1800.0"))
    load_scenario(ue_dir)
    assert len(caplog.records) == 1 and "recompute it" in caplog.records[0].getMessage()


def _shifted(directory: Path) -> None:
    toml = directory / "scenario.toml"
    toml.write_text(toml.read_text().replace('[["in", "a", "a2", "out"], ["in", "b1", "b2", '
                                             '"out"]]\ncontrolled', '[["in", "b1", "b2", '
                                             '"out"], ["in", "a", "a2", "out"]]\ncontrolled'))


BAD = {
    "unknown od": ({"main": STORED, "bg": STORED, "ghost": STORED}, {},
                   "od 'ghost' is not in scenario.toml"),
    "missing od": ({"main": STORED}, {}, "od 'bg' (without an explicit baseline) is missing"),
    "path count": ({"main": STORED, "bg": [[0.5, 0.25, 0.25]] * 4}, {},
                   "od 'bg': interval 0: 3 ratios for 2 paths"),
    "intervals": ({"main": STORED, "bg": STORED[:3]}, {},
                  "od 'bg': 3 intervals of ratios, timing.intervals is 4"),
    "sum": ({"main": STORED, "bg": [[0.5, 0.4]] * 4}, {},
            "od 'bg': interval 0: ratios sum to 0.9, not 1"),
    "negative": ({"main": STORED, "bg": [[1.5, -0.5]] * 4}, {},
                 "od 'bg': interval 0: ratios must be finite numbers >= 0"),
    "format": ({"main": STORED, "bg": STORED}, {"format": 2}, "format 2, expected 1"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_file_is_one_line_exit_2(ue_dir: Path, case: str, capsys) -> None:
    ratios, change, message = BAD[case]
    file = _write(ue_dir, ratios, **change)
    with pytest.raises(ScenarioError, match=re.escape(message)):
        load_scenario(ue_dir)
    assert main(["simulate", str(ue_dir), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(file) in err and message.split(":")[0] in err


def test_stale_paths_and_garbage_are_one_line_exit_2(ue_dir: Path, capsys) -> None:
    file = _write(ue_dir, {"main": STORED, "bg": STORED})
    _shifted(ue_dir)
    assert main(["simulate", str(ue_dir), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{file}: od 'bg': its paths changed" in err
    file.write_text("{not json")
    assert main(["simulate", str(ue_dir), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a readable JSON UE baseline" in err


def test_cli_baseline_writes_the_file(ue_dir: Path, capsys) -> None:
    assert main(["baseline", str(ue_dir), "--model", "ctm", "--iterations", "5",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["file"] == str(ue_dir / UE_BASELINE_FILE) and summary["ods"] == 2
    stored = json.loads((ue_dir / UE_BASELINE_FILE).read_text())
    assert stored["settings"]["max_iterations"] == 5 and stored["gap"] == summary["gap"]
    assert main(["baseline", str(ue_dir), "--iterations", "0"]) == 2
    assert "--iterations must be" in capsys.readouterr().err


def test_read_only_scenario_stores_into_the_cache(ue_dir: Path, monkeypatch) -> None:
    """A bundled network in a read-only install (simulated: the tests run as root, for whom
    chmod does not make a directory read-only) keeps its baseline in the cache."""
    import transrl_sumo.scenario.ue_baseline as module

    scenario = load_scenario(ue_dir)
    stored = solve_ue_baseline(scenario, UEBaselineSpec(model="ctm", max_iterations=2))

    def read_only(path: Path, label: str) -> Path:
        if path == ue_dir:
            raise UsageError(f"{label}: cannot write there (read-only file system)")
        return path

    monkeypatch.setattr(module, "writable_directory", read_only)
    path = store_ue_baseline(scenario, stored)
    assert path.parent.name == "ue_baselines" and not (ue_dir / UE_BASELINE_FILE).exists()
    again = load_scenario(ue_dir)
    assert again.ue_baseline_file == path
    assert again.od("bg").baseline_by_interval == stored.ratios["bg"]
    assert scenario_fingerprint(again) != scenario_fingerprint(scenario)
