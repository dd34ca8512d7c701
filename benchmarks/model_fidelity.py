"""How well the CTM (no mismatch) predicts SUMO for the same path ratios, before and after
calibration.

For each network and each set of path ratios, the mean demand is loaded on the CTM and in SUMO
(:class:`~transrl_sumo.sumo.loader.SumoLoader`, seeds 0..S-1, the same vehicles) and compared:
TTT (``ctm / sumo - 1``) and the mean travel time of every used path per departure interval (both
from the loadings' cumulative counts by the same function, ``path_costs``), as the share of
(path, interval)s within 15 % and the vehicle-weighted mean absolute relative error. Ratios:

* ``shortest``: everyone on the free-flow shortest path;
* ``ue``: the user equilibrium solved in SUMO (the ``ue`` policy: MSA with ``--ue-iterations``);
* ``pre-dso``: the SO on the CTM being judged (the default solver, ``--ctm-iterations``), i.e.
  the ratios pre-DSO would apply with that model;
* ``random``: a constant split per controlled OD drawn from Dirichlet(1) (seeded), redrawn until
  SUMO clears the network before the cut-off (the other ODs on their baseline).

Both models are judged on the same SUMO runs (only ``pre-dso`` differs between them):
``calibrated`` is the scenario as shipped (``calibration.toml`` and any ``[links.*]`` values),
``uncalibrated`` the same scenario loaded without its calibration file (for two-route and the
corridor that leaves their hand-set ``[links.*]`` values). Targets (issue 10): TTT within 10 %,
path travel times within 15 %. Prints one JSON object.

    python benchmarks/model_fidelity.py [--networks two-route corridor anaheim DIR ...]
        [--seeds 2] [--dt 5] [--ue-iterations 20] [--ctm-iterations 100]

A network is a bundled name or a scenario directory, e.g. an import (README "Model fidelity":
RESCO's cologne8 through ``import sumo --routes``, the Helsinki extract through ``import
osm``), calibrated first with ``transrl-sumo calibrate DIR`` for the ``calibrated`` rows.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from transrl_sumo.assignment import AssignmentSpec, solve_assignment
from transrl_sumo.ctm import CTMConfig
from transrl_sumo.demand import realise_demand
from transrl_sumo.dta import CTMLoader
from transrl_sumo.dta.costs import path_costs
from transrl_sumo.dta.loading import Loading
from transrl_sumo.dta.msa import free_flow_all_or_nothing
from transrl_sumo.scenario import scenario_directory
from transrl_sumo.scenario.load import load_scenario
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.sumo.loader import SumoLoader

#: Relative error of a path travel time counted as a match (issue 10's target).
PATH_TOLERANCE = 0.15
#: A path is used in an interval when it carries at least this many vehicles.
USED_VEHICLES = 1.0


def random_split(scenario: Scenario, rng: np.random.Generator) -> list[np.ndarray]:
    """Constant Dirichlet(1) ratios per controlled OD, the baseline for the others."""
    intervals = scenario.timing.intervals
    return [np.tile(rng.dirichlet(np.ones(od.n_paths)) if od.controlled
                    else np.asarray(od.baseline, dtype=float), (intervals, 1))
            for od in scenario.ods]


def path_times(scenario: Scenario, loading: Loading) -> list[np.ndarray]:
    """Per OD, (intervals, paths) mean travel time of a departure in the interval, s."""
    return path_costs(loading, float(scenario.timing.interval), scenario.timing.intervals,
                      [od.n_paths for od in scenario.ods], "travel_time")


def compare(scenario: Scenario, vehicles: np.ndarray, ratios: list[np.ndarray],
            model: Loading, truths: list[Loading]) -> dict:
    """TTT and path travel times of one CTM loading against SUMO's (mean over seeds)."""
    truth_ttt = float(np.mean([t.ttt for t in truths]))
    ctm_times = path_times(scenario, model)
    sumo_times = np.mean([np.concatenate([t.ravel() for t in path_times(scenario, truth)])
                          for truth in truths], axis=0)
    flows = np.concatenate([(vehicles[i][:, None] * r).ravel() for i, r in enumerate(ratios)])
    ctm = np.concatenate([t.ravel() for t in ctm_times])
    used = (flows >= USED_VEHICLES) & (sumo_times > 0)
    error = np.abs(ctm[used] / sumo_times[used] - 1.0)
    return {"ctm_ttt_veh_h": round(model.ttt / 3600, 2),
            "sumo_ttt_veh_h": round(truth_ttt / 3600, 2),
            "sumo_ttt_veh_h_per_seed": [round(t.ttt / 3600, 2) for t in truths],
            "ttt_error": round(model.ttt / truth_ttt - 1, 4),
            "used_path_intervals": int(used.sum()),
            "paths_within_15pct": round(float(np.mean(error <= PATH_TOLERANCE)), 3),
            "path_error_weighted": round(float(np.average(error, weights=flows[used])), 4)}


def fidelity(name: str, seeds: int, dt: float, ue_iterations: int,
             ctm_iterations: int) -> list[dict]:
    directory = scenario_directory(name)
    models = {"calibrated": load_scenario(directory),
              "uncalibrated": load_scenario(directory, calibration=False)}
    shipped = models["calibrated"]
    vehicles = realise_demand(shipped, 0.0, None).counts.astype(float)
    ue = solve_assignment(shipped, AssignmentSpec(method="due", model="sumo",
                                                  max_iterations=ue_iterations)).ratios
    sumo = [SumoLoader(shipped, seed=seed) for seed in range(seeds)]
    cache: dict[str, list[Loading]] = {}

    def truth(case: str, ratios: list[np.ndarray]) -> list[Loading]:
        if case not in cache:
            cache[case] = [loader.load(vehicles, ratios) for loader in sumo]
        return cache[case]

    rng = np.random.default_rng(0)
    for _ in range(10):  # a random split that SUMO clears
        random = random_split(shipped, rng)
        runs = truth("random", random)
        if all(run.exited[-1].sum() >= run.entered[-1].sum() - 0.5 for run in runs):
            break
        del cache["random"]
    shared = {"shortest": free_flow_all_or_nothing(shipped), "ue": ue, "random": random}
    rows = []
    for label, scenario in models.items():
        loader = CTMLoader(scenario, CTMConfig(dt=dt))
        so = solve_assignment(scenario, AssignmentSpec(method="so",
                                                       max_iterations=ctm_iterations))
        cases = {**shared, "pre-dso": so.ratios}
        for case, ratios in cases.items():
            started = time.perf_counter()
            key = case if case != "pre-dso" else f"pre-dso-{label}"
            row = compare(scenario, vehicles, ratios, loader.load(vehicles, ratios),
                          truth(key, ratios))
            rows.append({"network": shipped.name, "model": label, "ratios": case, **row,
                         "seconds": round(time.perf_counter() - started, 1)})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--networks", nargs="+", default=["two-route", "corridor"])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--dt", type=float, default=5.0)
    parser.add_argument("--ue-iterations", type=int, default=20)
    parser.add_argument("--ctm-iterations", type=int, default=100)
    args = parser.parse_args()
    rows = [row for name in args.networks
            for row in fidelity(name, args.seeds, args.dt, args.ue_iterations,
                                args.ctm_iterations)]
    print(json.dumps({"benchmark": "model_fidelity", "dt": args.dt, "seeds": args.seeds,
                      "results": rows}, indent=2))


if __name__ == "__main__":
    main()
