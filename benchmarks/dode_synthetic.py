"""DODE on a synthetic truth: a known demand run in SUMO, its loop counts, estimates from
perturbed priors (the paper's DODE figure and its numbers).

The truth is the scenario's mean demand (rounded to vehicles per interval), run in SUMO with
every OD on its UE baseline (seed ``--sumo-seed``); the counts are SUMO's E1 loops per demand
interval on the scenario's observed links plus ``--extra-links``. Each of ``--priors`` priors
multiplies every (OD, interval) of the truth by 1 + U[-0.3, 0.3] (seeds 0..); the estimate
starts from it. Prints one JSON object: counts R^2 (prior and estimate), the demand error
sum |x - x*| / sum x* in total and per OD (identifiable or not), mean and SE over the priors,
iterations and seconds; writes the scatter of the first prior to ``--figure``.

    .venv/bin/python benchmarks/dode_synthetic.py corridor --extra-links 13_1 14_3 \
        --figure docs/figures/dode-corridor.png
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from transrl_sumo.ctm import build_ctm
from transrl_sumo.estimation.dode import DODEConfig, estimate_demand, r_squared
from transrl_sumo.estimation.plot import counts_scatter
from transrl_sumo.estimation.synthetic import identifiable_ods, sumo_counts
from transrl_sumo.scenario.registry import resolve_scenario


def _mean_se(values: list[float]) -> list[float]:
    v = np.asarray(values, dtype=float)
    return [float(v.mean()), float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else 0.0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("network")
    parser.add_argument("--extra-links", nargs="*", default=[])
    parser.add_argument("--priors", type=int, default=5)
    parser.add_argument("--sumo-seed", type=int, default=0)
    parser.add_argument("--iterations", type=int, default=DODEConfig.max_iterations)
    parser.add_argument("--regularisation", type=float, default=DODEConfig.regularisation)
    parser.add_argument("--figure", type=Path, default=None)
    args = parser.parse_args()
    scenario = resolve_scenario(args.network)
    interval_h = scenario.timing.interval / 3600
    truth = np.round(np.array([od.demand for od in scenario.ods]) * interval_h)
    links = (*scenario.observed_links, *args.extra_links)
    started = time.perf_counter()
    counts = sumo_counts(scenario, truth, links, seed=args.sumo_seed)
    sumo_seconds = time.perf_counter() - started
    observed = np.array([c.count for c in counts])
    network = build_ctm(scenario)
    config = DODEConfig(max_iterations=args.iterations, regularisation=args.regularisation)
    rows: dict[str, list] = {k: [] for k in ("r2_prior", "r2_estimate", "error_prior",
                                            "error_estimate", "iterations", "seconds")}
    per_od_prior, per_od_estimate = [], []
    for seed in range(args.priors):
        prior = truth * (1 + np.random.default_rng(seed).uniform(-0.3, 0.3, truth.shape))
        started = time.perf_counter()
        result = estimate_demand(network, counts, prior, config)
        rows["seconds"].append(time.perf_counter() - started)
        rows["iterations"].append(len(result.history))
        rows["r2_prior"].append(r_squared(observed, result.prior_counts))
        rows["r2_estimate"].append(r_squared(observed, result.estimated_counts))
        rows["error_prior"].append(float(np.abs(prior - truth).sum() / truth.sum()))
        rows["error_estimate"].append(float(np.abs(result.vehicles - truth).sum() / truth.sum()))
        per_od_prior.append(np.abs(prior - truth).sum(axis=1) / truth.sum(axis=1))
        per_od_estimate.append(np.abs(result.vehicles - truth).sum(axis=1) / truth.sum(axis=1))
        if seed == 0 and args.figure is not None:
            args.figure.parent.mkdir(parents=True, exist_ok=True)
            counts_scatter(observed, result.prior_counts, result.estimated_counts, args.figure,
                           f"{scenario.name}: SUMO loop counts, DODE on the CTM")
    identifiable = identifiable_ods(scenario, links)
    report = {"network": scenario.name, "links": list(links), "counts": len(counts),
              "priors": args.priors, "config": {"iterations": args.iterations,
                                                "regularisation": args.regularisation},
              "sumo_seconds": round(sumo_seconds, 1),
              **{k: _mean_se(v) for k, v in rows.items()},
              "per_od": [{"od": od.id, "identifiable": identifiable[i],
                          "error_prior": _mean_se([e[i] for e in per_od_prior]),
                          "error_estimate": _mean_se([e[i] for e in per_od_estimate]),
                          "improved_in": sum(int(b[i] < a[i]) for a, b in
                                             zip(per_od_prior, per_od_estimate, strict=True))}
                         for i, od in enumerate(scenario.ods)]}
    print(json.dumps(report))


if __name__ == "__main__":
    main()
