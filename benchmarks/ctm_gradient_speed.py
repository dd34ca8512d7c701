"""Forward + backward (:func:`transrl_sumo.ctm.gradient.ttt_gradient`) against the compiled
forward loading (:func:`transrl_sumo.ctm.load`) on two-route and corridor.

Mean demand, a fixed interior split (two-route (0.85, 0.15); corridor O11 (0.8, 0.2, 0) moved
to (0.7, 0.2, 0.1), O12 (0.4, 0.3, 0.2, 0.1)), default dt. After a warm-up call of each, the two
are timed in pairs, A then B, ``--repeats`` times, in CPU time of this process
(``time.process_time``: on a contended machine wall time mostly measures the waiting); the
ratio is taken per pair and its median reported. ``--checkpoint-every`` sets K
(default: the module's rule). One JSON object on stdout.

    python benchmarks/ctm_gradient_speed.py [--repeats 21] [--checkpoint-every K]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from transrl_sumo.ctm import build_ctm, load
from transrl_sumo.ctm.gradient import ttt_gradient
from transrl_sumo.demand import realise_demand
from transrl_sumo.scenario import resolve_scenario

SPLITS = {"two-route": [[0.85, 0.15]],
          "corridor": [[0.7, 0.2, 0.1], [0.4, 0.3, 0.2, 0.1]]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=21)
    parser.add_argument("--checkpoint-every", type=int, default=None)
    args = parser.parse_args()
    out = {}
    for name, splits in SPLITS.items():
        scenario = resolve_scenario(name)
        network = build_ctm(scenario)
        vehicles = realise_demand(scenario, 0.0, None).counts.astype(float)
        ratios = [np.tile(np.asarray(s, dtype=float), (scenario.timing.intervals, 1))
                  for s in splits]
        load(network, vehicles, ratios)
        gradient = ttt_gradient(network, vehicles, ratios, args.checkpoint_every)
        forward, both = [], []
        for _ in range(args.repeats):
            t0 = time.process_time()
            load(network, vehicles, ratios)
            t1 = time.process_time()
            ttt_gradient(network, vehicles, ratios, args.checkpoint_every)
            t2 = time.process_time()
            forward.append(t1 - t0)
            both.append(t2 - t1)
        ratio = np.array(both) / np.array(forward)
        out[name] = {"slots": network.n_slots, "steps": gradient.steps,
                     "checkpoint_every": gradient.checkpoint_every,
                     "forward_cpu_s_median": float(np.median(forward)),
                     "forward_backward_cpu_s_median": float(np.median(both)),
                     "ratio_median_of_pairs": float(np.median(ratio)),
                     "ratio_quartiles": [float(np.quantile(ratio, 0.25)),
                                         float(np.quantile(ratio, 0.75))]}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
