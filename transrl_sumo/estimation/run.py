"""``estimate-demand``: counts and a prior in, an estimated scenario and its figure out.

:func:`run_estimation` reads the counts (:mod:`transrl_sumo.estimation.counts`) and the prior
(CSV ``od,interval,demand_veh_h``, every OD and interval once; default: the scenario's own
demand), fits the demand on the CTM (:func:`~transrl_sumo.estimation.dode.estimate_demand`)
and writes into ``out``: ``scenario/`` (the scenario with the estimated demand, through the
scenario format), ``demand.csv``, ``counts.csv`` (observed, prior and estimated counts),
``loss.csv``, ``counts_scatter.png`` and ``summary.json``; with speeds (CSV
``link,begin,end,speed``) also ``speeds.csv`` and ``speeds_scatter.png``. Everything is written
into a staging directory beside ``out`` first and renamed at the end: a failed run leaves
``out`` as it was.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from transrl_sumo.ctm import CTMConfig, build_ctm
from transrl_sumo.errors import ScenarioError, UsageError
from transrl_sumo.estimation.counts import csv_rows, read_counts, read_speeds
from transrl_sumo.estimation.dode import DODEConfig, DODEIteration, estimate_demand, r_squared
from transrl_sumo.estimation.plot import counts_scatter
from transrl_sumo.estimation.write import counts_table, demand_table, write_scenario_with_demand
from transrl_sumo.io import atomic_write_text, check_output_dir
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.scenario.registry import resolve_scenario

PRIOR_HEADER = ("od", "interval", "demand_veh_h")


@dataclass(frozen=True)
class EstimationReport:
    """What :func:`run_estimation` wrote and measured (counts in veh, loss in veh^2; speeds'
    R^2 NaN without speeds; ``speed_weight`` in veh^2 per (m/s)^2)."""

    out: Path
    counts: int
    iterations: int
    loss_prior: float
    loss_estimate: float
    r2_prior: float
    r2_estimate: float
    seconds: float
    speeds: int = 0
    speeds_r2_prior: float = float("nan")
    speeds_r2_estimate: float = float("nan")
    speed_weight: float = 0.0

    def summary(self) -> dict:
        """The report as JSON-ready values (NaN as None)."""
        return {k: (str(v) if isinstance(v, Path) else
                    None if isinstance(v, float) and math.isnan(v) else v)
                for k, v in asdict(self).items()}


def read_prior(path: Path | str, scenario: Scenario) -> np.ndarray:
    """(n_ods, intervals) prior demand, veh/h, from a CSV ``od,interval,demand_veh_h``.

    Raises:
        ScenarioError: naming the file and row: a wrong header, an unknown OD, an interval
            out of range, a repeated or missing (OD, interval), a negative or non-number value.
    """
    path = Path(path)
    index = {od.id: i for i, od in enumerate(scenario.ods)}
    intervals = scenario.timing.intervals
    prior = np.full((len(scenario.ods), intervals), np.nan)
    for line, row in csv_rows(path, PRIOR_HEADER, "prior"):
        od = row[0].strip()
        if od not in index:
            raise ScenarioError(f"{path}:{line}", f"OD {od!r} is not in scenario {scenario.name!r}")
        try:
            k, value = int(row[1]), float(row[2])
        except ValueError:
            raise ScenarioError(f"{path}:{line}", f"interval must be an integer and demand_veh_h a "
                                f"number, got {row[1:]}") from None
        if not 0 <= k < intervals:
            raise ScenarioError(f"{path}:{line}", f"interval {k} outside 0..{intervals - 1}")
        if not (math.isfinite(value) and value >= 0):
            raise ScenarioError(f"{path}:{line}", f"demand_veh_h must be >= 0, got {row[2]}")
        if not np.isnan(prior[index[od], k]):
            raise ScenarioError(f"{path}:{line}", f"OD {od!r} interval {k} given twice")
        prior[index[od], k] = value
    missing = np.argwhere(np.isnan(prior))
    if len(missing):
        od, k = missing[0]
        raise ScenarioError(path, f"no prior for OD {scenario.ods[od].id!r} interval {k} "
                            f"({len(missing)} (OD, interval)s missing)")
    return prior


def run_estimation(network: str | Path, counts_file: Path | str, out: Path | str,
                   prior_file: Path | str | None = None, config: DODEConfig | None = None,
                   dt: float = CTMConfig.dt,
                   on_iteration: Callable[[DODEIteration], None] | None = None,
                   speeds_file: Path | str | None = None) -> EstimationReport:
    """Estimate the demand of ``network`` from ``counts_file`` (and ``speeds_file``; module
    docstring).

    Raises:
        ScenarioError: for bad counts, speeds or prior (one line naming the file).
        UsageError: if ``out`` exists and is not an empty directory, or cannot be written.
    """
    config = config or DODEConfig()
    if not (math.isfinite(dt) and 0.1 <= dt <= 60):
        raise UsageError(f"--dt must be in [0.1, 60] s, got {dt:g}")
    scenario = resolve_scenario(network)
    counts = read_counts(counts_file, scenario)
    speeds = read_speeds(speeds_file, scenario) if speeds_file is not None else ()
    interval_h = scenario.timing.interval / 3600.0
    prior_veh_h = (read_prior(prior_file, scenario) if prior_file is not None
                   else np.array([od.demand for od in scenario.ods], dtype=float))
    network_model = build_ctm(scenario, CTMConfig(dt=dt))
    for file, observations, what in ((counts_file, counts, "count"),
                                     (speeds_file, speeds, "speed")):
        unused = sorted({c.link for c in observations} - set(network_model.link_ids))
        if unused:
            raise ScenarioError(file, f"link {unused[0]!r} carries no path of scenario "
                                f"{scenario.name!r}, so its {what} cannot inform the demand")
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UsageError(f"--out {out}: exists and is not an empty directory (nothing written)")
    parent = check_output_dir(out.parent, "--out")
    result = estimate_demand(network_model, counts, prior_veh_h * interval_h, config,
                             on_iteration=on_iteration, speeds=speeds)
    observed = np.array([c.count for c in counts])
    observed_speeds = np.array([v.speed for v in speeds])
    estimate_veh_h = result.vehicles / interval_h
    report = EstimationReport(
        out=out, counts=len(counts), iterations=len(result.history),
        loss_prior=result.history[0].loss, loss_estimate=result.history[-1].loss,
        r2_prior=r_squared(observed, result.prior_counts),
        r2_estimate=r_squared(observed, result.estimated_counts),
        seconds=result.history[-1].seconds, speeds=len(speeds),
        speeds_r2_prior=(r_squared(observed_speeds, result.prior_speeds) if speeds
                         else float("nan")),
        speeds_r2_estimate=(r_squared(observed_speeds, result.estimated_speeds) if speeds
                            else float("nan")),
        speed_weight=result.speed_weight)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=parent))
    try:
        write_scenario_with_demand(scenario, estimate_veh_h, staging / "scenario")
        atomic_write_text(staging / "demand.csv", demand_table(scenario, prior_veh_h,
                                                               estimate_veh_h))
        atomic_write_text(staging / "counts.csv", counts_table(counts, result.prior_counts,
                                                               result.estimated_counts))
        atomic_write_text(staging / "loss.csv",
                          "iteration,loss,count_loss,prior_loss,speed_loss,seconds\n"
                          + "".join(f"{h.iteration},{h.loss:.6g},{h.count_loss:.6g},"
                                    f"{h.prior_loss:.6g},{h.speed_loss:.6g},{h.seconds:.3f}\n"
                                    for h in result.history))
        counts_scatter(observed, result.prior_counts, result.estimated_counts,
                       staging / "counts_scatter.png",
                       f"{scenario.name}: {len(counts)} counts, DODE on the CTM")
        if speeds:
            atomic_write_text(staging / "speeds.csv", counts_table(
                speeds, result.prior_speeds, result.estimated_speeds))
            counts_scatter(observed_speeds, result.prior_speeds, result.estimated_speeds,
                           staging / "speeds_scatter.png",
                           f"{scenario.name}: {len(speeds)} speeds, DODE on the CTM",
                           quantity="space-mean speed (m/s)")
        summary = report.summary()
        summary.update(network=scenario.name, counts_file=str(counts_file),
                       speeds_file=None if speeds_file is None else str(speeds_file),
                       prior_file=None if prior_file is None else str(prior_file),
                       config=asdict(config), ratios="UE baseline (held fixed)")
        atomic_write_text(staging / "summary.json", json.dumps(summary, indent=2) + "\n")
        if out.exists():
            out.rmdir()  # empty (checked above)
        os.replace(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return report
