"""The TTT gradient over every path against the gradient over the paths the SO needs.

:func:`~transrl_sumo.ctm.gradient.ttt_gradient` with ``wanted`` (the controlled ODs' paths, what
the gradient SO asks for) leaves out the paths that are neither wanted nor carry a departure (on a
large network most: the unused alternatives of uncontrolled ODs). At the free-flow
all-or-nothing split (controlled ODs) and the baseline (the others), mean demand, default dt:
the loading, the full gradient and the wanted one, each timed ``--repeats`` times after a
warm-up in CPU time of this process (``time.process_time``); their derivatives on the wanted
paths must be identical. One JSON object on stdout.

    python benchmarks/gradient_wanted.py [--network anaheim] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from transrl_sumo.ctm import build_ctm, load
from transrl_sumo.ctm.gradient import ttt_gradient
from transrl_sumo.demand import realise_demand
from transrl_sumo.dta.msa import assigned_ods, free_flow_all_or_nothing
from transrl_sumo.scenario import resolve_scenario


def cpu_seconds(call, repeats: int) -> list[float]:
    call()  # warm-up (compilation)
    times = []
    for _ in range(repeats):
        started = time.process_time()
        call()
        times.append(time.process_time() - started)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--network", default="anaheim")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    scenario = resolve_scenario(args.network)
    network = build_ctm(scenario)
    vehicles = realise_demand(scenario, 0.0, None).counts.astype(float)
    assigned = assigned_ods(scenario, "controlled")
    ratios = free_flow_all_or_nothing(scenario, assigned)
    wanted = np.asarray(assigned)[network.path_od]
    full = ttt_gradient(network, vehicles, ratios)
    part = ttt_gradient(network, vehicles, ratios, wanted=wanted)
    result = {
        "benchmark": "gradient_wanted", "network": scenario.name,
        "paths": int(network.n_paths), "wanted_paths": int(wanted.sum()),
        "slots": int(network.n_slots), "ttt_equal": part.ttt == full.ttt,
        "max_difference_on_wanted": float(np.abs(part.departures[:, wanted]
                                                 - full.departures[:, wanted]).max()),
        "load_cpu_s": cpu_seconds(lambda: load(network, vehicles, ratios), args.repeats),
        "gradient_all_cpu_s": cpu_seconds(lambda: ttt_gradient(network, vehicles, ratios),
                                          args.repeats),
        "gradient_wanted_cpu_s": cpu_seconds(
            lambda: ttt_gradient(network, vehicles, ratios, wanted=wanted), args.repeats)}
    result["speedup_median"] = float(np.median(result["gradient_all_cpu_s"])
                                     / np.median(result["gradient_wanted_cpu_s"]))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
