"""Demand estimation from link counts (``transrl_sumo/estimation``): a known demand recovered
from exact CTM counts, an improvement on a perturbed prior from real SUMO loop counts, the
counts and prior formats, the scenario written through the scenario format, the command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import TINY
from transrl_sumo.cli import main
from transrl_sumo.ctm import build_ctm
from transrl_sumo.estimation.counts import (
    LinkCount,
    counts_from_detectors,
    read_counts,
    write_counts,
)
from transrl_sumo.estimation.dode import (
    DODEConfig,
    ObservationModel,
    estimate_demand,
    r_squared,
    ue_baseline_ratios,
)
from transrl_sumo.estimation.synthetic import identifiable_ods, sumo_counts
from transrl_sumo.estimation.write import with_demand, write_scenario_with_demand
from transrl_sumo.scenario import resolve_scenario


def _vehicles(scenario) -> np.ndarray:
    return np.array([np.array(od.demand) * scenario.timing.interval / 3600
                     for od in scenario.ods])


def _ctm_counts(scenario, links, vehicles, length):
    """Exact CTM counts of ``vehicles`` on ``links`` per ``length`` s over horizon + 600 s."""
    network = build_ctm(scenario)
    empty = [LinkCount(link, b, b + length, 0.0) for link in links
             for b in np.arange(0, scenario.timing.horizon + 600, length)]
    values = ObservationModel(network, empty).counts(vehicles, ue_baseline_ratios(network))
    return network, [LinkCount(c.link, c.begin, c.end, float(v))
                     for c, v in zip(empty, values, strict=True)]


def test_recovers_a_known_demand_from_exact_ctm_counts() -> None:
    """The tiny network's one OD, counts every 30 s (count intervals half the demand
    intervals) on 'in', 'a' and 'b1', a prior off by up to +-30 %: the demand comes back to
    1 % in every interval."""
    scenario = resolve_scenario(TINY)
    truth = _vehicles(scenario)
    network, counts = _ctm_counts(scenario, ("in", "a", "b1"), truth, 30.0)
    prior = truth * (1 + np.random.default_rng(0).uniform(-0.3, 0.3, truth.shape))
    result = estimate_demand(network, counts, prior, DODEConfig(regularisation=1e-4))
    np.testing.assert_allclose(result.vehicles, truth, rtol=0.01)
    assert np.abs(prior - truth).max() / truth.max() > 0.1  # the prior was really off
    losses = [h.loss for h in result.history]
    assert losses[-1] < 1e-3 * losses[0] and losses == sorted(losses, reverse=True)
    again = estimate_demand(network, counts, prior, DODEConfig(regularisation=1e-4))
    assert np.array_equal(again.vehicles, result.vehicles)  # deterministic


def test_improves_on_the_prior_from_sumo_loop_counts() -> None:
    """Synthetic truth on the corridor: its mean demand run in SUMO on the UE baseline, E1
    counts per 300 s on the observed links plus the first link of each origin (so both ODs
    are identifiable), a prior perturbed by +-30 %."""
    scenario = resolve_scenario("corridor")
    truth = np.round(_vehicles(scenario))
    links = (*scenario.observed_links, "13_1", "14_3")
    assert identifiable_ods(scenario, links) == (True, True)
    assert identifiable_ods(scenario, scenario.observed_links) == (False, False)
    counts = sumo_counts(scenario, truth, links, seed=0)
    assert len(counts) == len(links) * scenario.timing.intervals
    observed = np.array([c.count for c in counts])
    prior = truth * (1 + np.random.default_rng(1).uniform(-0.3, 0.3, truth.shape))
    result = estimate_demand(build_ctm(scenario), counts, prior, DODEConfig())
    assert r_squared(observed, result.estimated_counts) >= 0.95
    assert r_squared(observed, result.estimated_counts) > r_squared(observed, result.prior_counts)
    error_prior = np.abs(prior - truth).sum(axis=1)
    error_estimate = np.abs(result.vehicles - truth).sum(axis=1)
    assert error_estimate.sum() < error_prior.sum()
    assert np.all(error_estimate < error_prior)  # on every (identifiable) OD


def test_counts_file_round_trip_and_its_errors(tmp_path: Path) -> None:
    scenario = resolve_scenario(TINY)
    counts = (LinkCount("a", 0.0, 60.0, 12.0), LinkCount("b1", 30.0, 90.0, 7.5))
    write_counts(tmp_path / "c.csv", counts)
    assert read_counts(tmp_path / "c.csv", scenario) == counts
    bad = {"link,start,end,count\n": "the first line must be the header",
           "link,begin,end,count\nzz,0,60,1\n": "link 'zz' is not in scenario",
           "link,begin,end,count\na,0,60,-1\n": "count -1 is negative",
           "link,begin,end,count\na,60,60,1\n": "needs 0 <= begin < end",
           "link,begin,end,count\na,0,x,1\n": "must be numbers",
           "link,begin,end,count\n": "no counts"}
    for text, message in bad.items():
        (tmp_path / "bad.csv").write_text(text)
        with pytest.raises(Exception, match=message) as error:
            read_counts(tmp_path / "bad.csv", scenario)
        assert str(tmp_path / "bad.csv") in str(error.value)


def test_detector_output_sums_the_lanes_of_a_link(tmp_path: Path) -> None:
    scenario = resolve_scenario(TINY)
    (tmp_path / "e1.xml").write_text(
        '<detector>\n'
        '  <interval begin="0.00" end="60.00" id="d_a0" nVehContrib="4" flow="240"/>\n'
        '  <interval begin="0.00" end="60.00" id="d_a1" nVehContrib="3" flow="180"/>\n'
        '  <interval begin="60.00" end="120.00" id="d_a0" nVehContrib="5" flow="300"/>\n'
        '  <interval begin="0.00" end="60.00" id="d_x" nVehContrib="9" flow="540"/>\n'
        '</detector>\n')
    lanes = {"d_a0": "a_0", "d_a1": "a_1", "d_x": "elsewhere_0"}
    assert counts_from_detectors(tmp_path / "e1.xml", lanes, scenario) == (
        LinkCount("a", 0.0, 60.0, 7.0), LinkCount("a", 60.0, 120.0, 5.0))
    with pytest.raises(Exception, match="no loop lies on a link of scenario 'tiny'"):
        counts_from_detectors(tmp_path / "e1.xml", {"d_a0": "x_0", "d_a1": "x_1",
                                                    "d_x": "elsewhere_0"}, scenario)


def test_estimated_demand_is_written_through_the_scenario_format(tmp_path: Path) -> None:
    scenario = resolve_scenario("corridor")
    demand = np.array(
        [od.demand for od in scenario.ods]) * np.linspace(0.5, 1.5, 12)[None, :]
    written = write_scenario_with_demand(scenario, demand, tmp_path / "copy")
    np.testing.assert_allclose([od.demand for od in written.ods], demand, rtol=1e-5)
    assert [od.paths for od in written.ods] == [od.paths for od in scenario.ods]
    before = (scenario.directory / "scenario.toml").read_text().splitlines()
    after = (tmp_path / "copy" / "scenario.toml").read_text().splitlines()
    changed = [a for a, b in zip(before, after, strict=True) if a != b]
    assert len(changed) == 2 and all(line.startswith("demand = [") for line in changed)
    with pytest.raises(Exception, match="no demand array found for OD 'O11'"):
        with_demand("[[od]]\nid = \"O11\"\n", scenario, demand)


def test_estimate_demand_command(tmp_path: Path, capsys) -> None:
    scenario = resolve_scenario(TINY)
    truth = _vehicles(scenario)
    _, counts = _ctm_counts(scenario, ("a", "b1"), truth, 60.0)
    write_counts(tmp_path / "counts.csv", counts)
    (tmp_path / "prior.csv").write_text(
        "od,interval,demand_veh_h\n" + "".join(
            f"main,{k},{d * 1.2}\n" for k, d in enumerate(scenario.ods[0].demand)))
    out = tmp_path / "est"
    assert main(["estimate-demand", str(TINY), "--counts", str(tmp_path / "counts.csv"),
                 "--prior", str(tmp_path / "prior.csv"), "--regularisation", "1e-4",
                 "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["r2_estimate"] > 0.999 > summary["r2_prior"]
    for name in ("demand.csv", "counts.csv", "loss.csv", "counts_scatter.png", "summary.json",
                 "scenario/scenario.toml"):
        assert (out / name).is_file()
    estimated = resolve_scenario(out / "scenario").ods[0].demand
    np.testing.assert_allclose(estimated, scenario.ods[0].demand, rtol=0.01)
    # bad input: one line, exit 2, nothing written
    (tmp_path / "bad.csv").write_text("link,begin,end,count\na,0,60,-3\n")
    assert main(["estimate-demand", str(TINY), "--counts", str(tmp_path / "bad.csv"),
                 "--out", str(tmp_path / "none")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "bad.csv:2: count -3 is negative" in error[0]
    assert not (tmp_path / "none").exists()
    assert main(["estimate-demand", str(TINY), "--counts", str(tmp_path / "counts.csv"),
                 "--out", str(out)]) == 2  # out holds a result: refused, kept
    assert "not an empty directory" in capsys.readouterr().err
    assert (out / "summary.json").is_file()
