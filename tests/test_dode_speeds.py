"""Link speeds in demand estimation: the CTM's space-mean speed (Little's law) checked against
closed forms and TTT, its exact gradient, a demand that counts cannot identify at a saturated
bottleneck but speeds can, the speeds format, SUMO edge data and the command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import TINY
from transrl_sumo.cli import main
from transrl_sumo.ctm import build_ctm, load
from transrl_sumo.estimation.counts import (
    LinkCount,
    LinkSpeed,
    read_speeds,
    speeds_from_edgedata,
    write_counts,
    write_speeds,
)
from transrl_sumo.estimation.dode import (
    DODEConfig,
    ObservationModel,
    _integral_terms,
    estimate_demand,
    ue_baseline_ratios,
)
from transrl_sumo.scenario import resolve_scenario
from transrl_sumo.scenario.synthetic import synthetic_scenario
from transrl_sumo.settings import SettingError

# A 2000 m two-lane approach to a one-lane 1800 veh/h bottleneck; the peak demand (3000 veh/h)
# exceeds it, so the queue grows on 'in' and the bottleneck's count is its capacity.
LINKS = [("in", "n0", "n1", 2000.0, 25.0, 2, 3600.0), ("neck", "n1", "n2", 500.0, 25.0, 1, 1800.0),
         ("out", "n2", "n3", 500.0, 25.0, 2, 3600.0)]
DEMAND = [1200.0, 2400.0, 3000.0, 2400.0, 1200.0, 600.0]  # veh/h per 300 s interval
WINDOWS = np.arange(0.0, 3000.0, 300.0)


def _bottleneck():
    scenario = synthetic_scenario(LINKS, [["in", "neck", "out"]], DEMAND, clearance=3600)
    network = build_ctm(scenario)
    truth = np.array([DEMAND]) * 300 / 3600
    return network, truth, ue_baseline_ratios(network)


def _observations(network, truth, ratios):
    """Exact CTM counts on 'neck' and 'out' and speeds on 'in' per 300 s for ``truth``."""
    empty_counts = [LinkCount(link, b, b + 300, 0.0) for link in ("neck", "out") for b in WINDOWS]
    empty_speeds = [LinkSpeed("in", b, b + 300, 1.0) for b in WINDOWS]
    model = ObservationModel(network, empty_counts, empty_speeds)
    observed = model.observe(truth, ratios)
    counts = [LinkCount(c.link, c.begin, c.end, float(v))
              for c, v in zip(empty_counts, observed.counts, strict=True)]
    speeds = [LinkSpeed(v.link, v.begin, v.end, float(s))
              for v, s in zip(empty_speeds, observed.speeds, strict=True)]
    return model, observed, counts, speeds


def test_the_occupancy_integral_is_exact_for_curves_linear_between_rows() -> None:
    f = np.array([0.0, 5.0, 5.0, 10.0, 20.0])  # rows 5 s apart, then constant
    for begin, end, expected in ((0, 20, 150.0), (2, 13, 55.0), (7, 9, 10.0), (18, 40, 436.0),
                                 (3, 3.5, 1.625)):
        assert sum(w * f[r] for r, w in _integral_terms(begin, end, 5.0, 5)) == \
            pytest.approx(expected, rel=1e-12)


def test_speed_is_free_flow_before_the_queue_and_lower_in_it() -> None:
    """Window 0 on 'in' is free flow: 1/3 veh/s entering for 300 s with an 80 s traversal has
    occupancy q (T tau - tau^2 / 2) = 6933.3 veh·s and speed 25 m/s; the windows of the peak
    have the queue (slower), the windows after the network emptied the free-flow speed."""
    network, truth, ratios = _bottleneck()
    _, observed, counts, _ = _observations(network, truth, ratios)
    q, tau, window = 1200.0 / 3600, 80.0, 300.0
    assert observed.occupancy[0] == pytest.approx(q * (window * tau - tau ** 2 / 2), rel=1e-9)
    assert observed.speeds[0] == pytest.approx(25.0, rel=1e-9)
    assert np.all(observed.speeds[2:6] < 10.0)  # queued
    assert np.all(observed.occupancy[-3:] == 0.0) and np.all(observed.speeds[-3:] == 25.0)
    neck = np.array([c.count for c in counts[:len(WINDOWS)]])
    assert np.all(neck[2:6] == pytest.approx(150.0))  # 1800 veh/h x 300 s: the capacity


def test_occupancy_over_the_whole_loading_is_the_ttt() -> None:
    """Little's law: the vehicle-seconds on the three links over the loading add up to the
    CTM's TTT (no queue reaches the origin here)."""
    network, truth, ratios = _bottleneck()
    end = network.scenario.timing.horizon + network.scenario.timing.clearance
    model = ObservationModel(network, [], [LinkSpeed(link, 0.0, end, 1.0)
                                           for link in ("in", "neck", "out")])
    occupancy = model.observe(truth, ratios).occupancy
    assert occupancy.sum() == pytest.approx(load(network, truth, ratios).ttt, rel=1e-9)


def test_speed_gradient_equals_central_differences() -> None:
    """The counts and speeds terms' gradient by one reverse pass against central differences,
    in the windows before the queue's end (its last vehicle leaving is a kink)."""
    network, truth, ratios = _bottleneck()
    model, _, counts, speeds = _observations(network, truth, ratios)
    rng = np.random.default_rng(0)
    count_weights = rng.normal(size=len(counts))
    speed_weights = np.where(np.arange(len(speeds)) <= 5, rng.normal(size=len(speeds)), 0.0)
    gradient = model.gradient(truth, ratios, count_weights, speed_weights)

    def objective(x: np.ndarray) -> float:
        observed = model.observe(x, ratios)
        return float(count_weights @ observed.counts + speed_weights @ observed.speeds)

    h = 1e-4
    for k in range(truth.shape[1]):
        shift = np.zeros_like(truth)
        shift[0, k] = h
        central = (objective(truth + shift) - objective(truth - shift)) / (2 * h)
        assert gradient[0, k] == pytest.approx(central, rel=1e-5, abs=1e-7)


def test_speeds_identify_a_demand_that_counts_cannot() -> None:
    """At the saturated bottleneck the counts are the capacity whatever the peak's split over
    intervals, so counts alone leave the prior's error in the peak; the queue's speeds on the
    approach recover the demand to 1 %."""
    network, truth, ratios = _bottleneck()
    _, _, counts, speeds = _observations(network, truth, ratios)
    prior = truth * np.array([[1.3, 0.7, 1.3, 0.7, 1.3, 1.0]])
    config = DODEConfig(regularisation=1e-4, max_iterations=500)
    only_counts = estimate_demand(network, counts, prior, config)
    with_speeds = estimate_demand(network, counts, prior, config, speeds=speeds)
    prior_error = np.abs(prior - truth).sum()
    assert np.abs(only_counts.vehicles - truth).sum() > 0.5 * prior_error
    np.testing.assert_allclose(with_speeds.vehicles, truth, rtol=0.01)
    assert with_speeds.speed_weight > 0 and with_speeds.history[-1].speed_loss < 0.1
    assert with_speeds.history[0].speed_loss > 100.0  # the prior's speeds were far off


def test_speeds_file_round_trip_and_its_errors(tmp_path: Path) -> None:
    scenario = resolve_scenario(TINY)
    speeds = (LinkSpeed("a", 0.0, 60.0, 12.5), LinkSpeed("b1", 30.0, 90.0, 7.25))
    write_speeds(tmp_path / "s.csv", speeds)
    assert read_speeds(tmp_path / "s.csv", scenario) == speeds
    bad = {"link,begin,end,count\n": "the first line must be the header link,begin,end,speed",
           "link,begin,end,speed\nzz,0,60,1\n": "link 'zz' is not in scenario",
           "link,begin,end,speed\na,0,60,0\n": "speed must be > 0, got 0",
           "link,begin,end,speed\na,0,60,-2\n": "speed -2 is negative",
           "link,begin,end,speed\na,60,30,1\n": "needs 0 <= begin < end",
           "link,begin,end,speed\n": "no speeds"}
    for text, message in bad.items():
        (tmp_path / "bad.csv").write_text(text)
        with pytest.raises(Exception, match=message) as error:
            read_speeds(tmp_path / "bad.csv", scenario)
        assert str(tmp_path / "bad.csv") in str(error.value)


def test_edge_speeds_from_a_sumo_run(tmp_path: Path, capsys) -> None:
    """A real SUMO episode of two-route (both routes used) with ``--edgedata-output``: one
    whole-run interval, every used edge's space-mean speed (distance / vehicle-seconds) below
    its limit."""
    edgedata = tmp_path / "edgedata.xml"
    assert main(["simulate", "two-route", "--episodes", "1", "--seed", "0",
                 "--policy", "constant:0.7,0.3",
                 "--sumo-args", f"--edgedata-output {edgedata}"]) == 0
    capsys.readouterr()
    scenario = resolve_scenario("two-route")
    speeds = speeds_from_edgedata(edgedata, scenario)
    assert {v.link for v in speeds} == {link for od in scenario.ods for p in od.paths
                                        for link in p}
    for v in speeds:
        assert v.begin == 0.0 and v.end > scenario.timing.horizon
        assert 0.0 < v.speed <= scenario.network.edges[v.link].speed * 1.2
    out = tmp_path / "speeds.csv"
    assert main(["edge-speeds", "two-route", "--edgedata", str(edgedata), "--out", str(out)]) == 0
    assert read_speeds(out, scenario) == speeds
    with pytest.raises(Exception, match="no edge of scenario 'tiny' has a speed"):
        speeds_from_edgedata(edgedata, resolve_scenario(TINY))


def test_estimate_demand_command_with_speeds(tmp_path: Path, capsys) -> None:
    scenario = resolve_scenario(TINY)
    network = build_ctm(scenario)
    truth = np.array([np.array(od.demand) * scenario.timing.interval / 3600
                      for od in scenario.ods])
    windows = np.arange(0, scenario.timing.horizon + 600, 60.0)
    empty_counts = [LinkCount("b1", b, b + 60, 0.0) for b in windows]
    empty_speeds = [LinkSpeed("a", b, b + 60, 1.0) for b in windows]
    observed = ObservationModel(network, empty_counts, empty_speeds).observe(
        truth, ue_baseline_ratios(network))
    write_counts(tmp_path / "counts.csv", [LinkCount(c.link, c.begin, c.end, float(v))
                                           for c, v in zip(empty_counts, observed.counts,
                                                           strict=True)])
    write_speeds(tmp_path / "speeds.csv", [LinkSpeed(v.link, v.begin, v.end, float(s))
                                           for v, s in zip(empty_speeds, observed.speeds,
                                                           strict=True)])
    out = tmp_path / "est"
    assert main(["estimate-demand", str(TINY), "--counts", str(tmp_path / "counts.csv"),
                 "--speeds", str(tmp_path / "speeds.csv"), "--speed-weight", "2",
                 "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["speeds"] == len(windows) and summary["speed_weight"] == 2.0
    assert summary["speeds_r2_estimate"] >= summary["speeds_r2_prior"]
    for name in ("speeds.csv", "speeds_scatter.png", "loss.csv"):
        assert (out / name).is_file()
    assert (out / "loss.csv").read_text().startswith(
        "iteration,loss,count_loss,prior_loss,speed_loss,seconds\n")
    assert json.loads((out / "summary.json").read_text())["speeds_file"].endswith("speeds.csv")
    (tmp_path / "bad.csv").write_text("link,begin,end,speed\na,0,60,0\n")
    assert main(["estimate-demand", str(TINY), "--counts", str(tmp_path / "counts.csv"),
                 "--speeds", str(tmp_path / "bad.csv"), "--out", str(tmp_path / "none")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "bad.csv:2: speed must be > 0, got 0" in error[0]
    assert not (tmp_path / "none").exists()


@pytest.mark.parametrize("value", ["-1", "nan", "abc"])
def test_a_bad_speed_weight_names_its_bound_without_none(value, tmp_path: Path, capsys) -> None:
    """An optional setting's None is the flag left out: the message does not offer it (the
    Python API's does)."""
    code = main(["estimate-demand", str(TINY), "--counts", str(tmp_path / "counts.csv"),
                 "--speed-weight", value, "--out", str(tmp_path / "out")])
    error = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(error) == 1
    assert "--speed-weight must be a finite number in [0, 1e+09], got" in error[0], error
    assert "None" not in error[0]
    with pytest.raises(SettingError, match=r"or None, got -1"):
        DODEConfig(speed_weight=-1.0)
