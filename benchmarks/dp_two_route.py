"""The point-queue parameters of the ``dp`` policy, measured in SUMO on two-route, and ``dp``
against pre-DSO, DSO and UE on common seeds.

``measure``: runs of constant demand (the scenario's 12 intervals of 300 s, the same number of
vehicles in each, uniform headways as the simulator schedules them), stepped one second at a
time, every vehicle's scheduled departure, entry into the bottleneck edge ``e_r1b`` (route 1)
or ``e_r2a`` (route 2) and arrival recorded. From them:

* ``route1_time``, ``route1_time_slope``: route-1 trip time (scheduled departure to arrival, s)
  against the route-1 flow (veh/h), least squares over the runs that did not break down, at a
  route-1 share of 0.85 (trips departing at least 300 s before a breakdown in the others);
* ``route2_time``: mean route-2 trip time in the same runs and window (its flow is at most
  ~450 veh/h there);
* ``upstream_time``: mean time from scheduled departure to entering ``e_r1b`` at the lowest
  flow (the free-flow offset of the vertical queue);
* ``breakdown_flows``, ``breakdown_probability``: per route-1 flow, the probability that the
  lane drop breaks down within one 300 s interval that starts without a queue:
  ``1 - exp(-300 * events / exposure)``, exposure = seconds at risk (from 60 s, when the first
  vehicles reach the drop, to the onset or the end of the demand), onset = the last second the
  vertical queue was <= 2 veh before it first exceeded 25 veh;
* ``discharge``: vehicles entering ``e_r1b`` per hour while the vertical queue exceeds 30 veh
  (everyone on route 1, 2700 veh/h for 6 intervals, seeds 0-2), from 120 s after it first does;
* ``route2_capacity``: the same for ``e_r2a`` with everyone on route 2 at 3000 veh/h;
* ``queue_tolerance``: the largest vertical queue (veh) read at an interval end of a run without
  breakdown (measurement noise from drivers' individual speeds).

The vertical queue at t is A(t - upstream_time) - D(t): route-1 vehicles scheduled by
``t - upstream_time`` minus those that entered ``e_r1b`` by t. Seeds are 0..S-1 (the evaluation
seeds start at 1000).

``evaluate``: one episode per seed and policy (``dp``, ``pre-dso``, ``dso``, ``ue``, default
assignment settings) at the given beta; mean TTT, its standard error, and the DP's own expected
TTT. Prints one JSON object.

    python benchmarks/dp_two_route.py measure [--seeds 8]
    python benchmarks/dp_two_route.py evaluate [--beta 0.1] [--seeds 1000 1001 1002 1003 1004]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, field

import numpy as np

from transrl_sumo.scenario import resolve_scenario
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.sumo.session import SumoSession, route_id

BOTTLENECK = "e_r1b"
ROUTE2_ENTRY = "e_r2a"
SHARE = 0.85
ROUTE1_FLOWS = (900, 1200, 1500, 1800, 1900, 2000, 2100, 2200, 2300, 2400)
WARM_UP = 60  # s before the first vehicles reach the lane drop
ONSET_LOW, ONSET_HIGH = 2, 25  # veh, vertical queue (see the module docstring)


@dataclass
class Trace:
    """Per-vehicle times of one run, s: scheduled departure, entry into the watched edge of its
    route, arrival."""

    route: dict[str, str] = field(default_factory=dict)
    scheduled: dict[str, int] = field(default_factory=dict)
    entered: dict[str, int] = field(default_factory=dict)
    arrived: dict[str, int] = field(default_factory=dict)
    end: int = 0

    def vertical_queue(self, route: str, offset: float) -> np.ndarray:
        """A(t - offset) - D(t) per second t = 0..end (veh)."""
        due = np.zeros(self.end + 1)
        passed = np.zeros(self.end + 1)
        for v, r in self.route.items():
            if r != route:
                continue
            due[min(self.end, int(np.ceil(self.scheduled[v] + offset)))] += 1
            if v in self.entered:
                passed[self.entered[v]] += 1
        return np.cumsum(due) - np.cumsum(passed)

    def trip_times(self, route: str, departed_before: float = np.inf) -> np.ndarray:
        return np.array([self.arrived[v] - self.scheduled[v] for v, r in self.route.items()
                         if r == route and v in self.arrived
                         and self.scheduled[v] < departed_before], dtype=float)


def run_trace(scenario: Scenario, per_interval: int, intervals: int, share: float, seed: int,
              until: int | None = None) -> Trace:
    """Constant demand of ``per_interval`` vehicles in each of the first ``intervals``
    intervals, ``share`` on route 1, simulated second by second up to ``until`` (default: until
    all arrived or the cut-off)."""
    import libsumo

    session = SumoSession(scenario)
    session.start(seed)
    trace = Trace()
    try:
        for k in range(intervals):
            session.insert_interval(k, np.array([per_interval]), [np.array([share, 1 - share])])
        for vehicle, route, depart in session.vehicles:
            trace.route[vehicle], trace.scheduled[vehicle] = route, depart
        end = until or scenario.timing.cutoff
        t = 0
        while t < end and session.ledger.arrived < session.ledger.scheduled:
            session.advance(t + 1)
            t += 1
            for edge in (BOTTLENECK, ROUTE2_ENTRY):
                for v in libsumo.edge.getLastStepVehicleIDs(edge):
                    trace.entered.setdefault(v, t)
            for v in libsumo.simulation.getArrivedIDList():
                trace.arrived[v] = t
        trace.end = t
    finally:
        session.close()
    return trace


def onset(queue: np.ndarray, horizon: int) -> int | None:
    """Breakdown onset, s (see the module docstring), or None before ``horizon``."""
    above = np.flatnonzero(queue[:horizon + 1] > ONSET_HIGH)
    if not len(above):
        return None
    low = np.flatnonzero(queue[:above[0]] <= ONSET_LOW)
    return int(low[-1]) if len(low) else 0


def saturated_rate(trace: Trace, route: str, offset: float) -> float:
    """Entries per hour into the watched edge of ``route`` while its vertical queue > 30 veh."""
    queue = trace.vertical_queue(route, offset)
    busy = np.flatnonzero(queue > 30)
    first, last = busy[0] + 120, busy[-1]
    entries = np.zeros(trace.end + 1)
    for v, t in trace.entered.items():
        if trace.route[v] == route:
            entries[t] += 1
    counted = np.cumsum(entries)
    return float((counted[last] - counted[first]) / (last - first) * 3600.0)


def measure(seeds: int) -> dict:
    scenario = resolve_scenario("two-route")
    timing = scenario.timing
    r1, r2 = route_id("A", 0), route_id("A", 1)
    started = time.perf_counter()
    light = [run_trace(scenario, round(ROUTE1_FLOWS[0] / SHARE / 12), timing.intervals, SHARE, s)
             for s in range(seeds)]
    upstream = float(np.mean(np.concatenate([
        [t.entered[v] - t.scheduled[v] for v, r in t.route.items() if r == r1 and v in t.entered]
        for t in light])))
    flows, times, times2, probability, tolerance, per_flow = [], [], [], [], 0.0, []
    for flow in ROUTE1_FLOWS:
        n = round(flow / SHARE / 12)
        runs = light if flow == ROUTE1_FLOWS[0] else [
            run_trace(scenario, n, timing.intervals, SHARE, s) for s in range(seeds)]
        events, exposure, onsets = 0, 0.0, []
        for trace in runs:
            queue = trace.vertical_queue(r1, upstream)
            start = onset(queue, timing.horizon)
            onsets.append(start)
            if start is None:
                exposure += timing.horizon - WARM_UP
                tolerance = max(tolerance, float(np.max(queue[timing.interval:timing.horizon + 1:
                                                              timing.interval])))
            else:
                events += 1
                exposure += max(start - WARM_UP, 0)
            unqueued = np.inf if start is None else start - timing.interval
            trips = trace.trip_times(r1, departed_before=unqueued)
            flows += [n * SHARE * 12] * len(trips)
            times += list(trips)
            times2 += list(trace.trip_times(r2, departed_before=unqueued))
        p = 1.0 - np.exp(-timing.interval * events / exposure) if exposure > 0 else 1.0
        probability.append(float(p))
        per_flow.append({"route1_flow": n * SHARE * 12, "vehicles_per_interval": n,
                         "onsets_s": onsets, "breakdowns": events,
                         "exposure_s": exposure, "probability_per_interval": float(p)})
    slope, intercept = np.polyfit(np.array(flows), np.array(times), 1)
    overloaded_r1 = [run_trace(scenario, 225, 6, 1.0, s) for s in range(min(seeds, 3))]
    overloaded_r2 = [run_trace(scenario, 250, 6, 0.0, s) for s in range(min(seeds, 3))]
    upstream2 = float(np.mean([t.entered[v] - t.scheduled[v] for t in light
                               for v, r in t.route.items() if r == r2 and v in t.entered]))
    return {
        "command": f"python benchmarks/dp_two_route.py measure --seeds {seeds}",
        "seeds": list(range(seeds)),
        "route1_time": float(intercept), "route1_time_slope": float(slope),
        "route2_time": float(np.mean(times2)),
        "upstream_time": upstream,
        "discharge": float(np.mean([saturated_rate(t, r1, upstream) for t in overloaded_r1])),
        "route2_capacity": float(np.mean([saturated_rate(t, r2, upstream2)
                                          for t in overloaded_r2])),
        "breakdown_flows": [float(f["route1_flow"]) for f in per_flow],
        "breakdown_probability": probability,
        "queue_tolerance": tolerance,
        "per_flow": per_flow,
        "wall_seconds": time.perf_counter() - started,
    }


def evaluate(beta: float, seeds: list[int]) -> dict:
    from transrl_sumo.policies import make_policy
    from transrl_sumo.policies.dp import DPPolicy
    from transrl_sumo.policies.rollout import run_episode
    from transrl_sumo.sumo import EnvConfig, RoutingEnv

    scenario = resolve_scenario("two-route")
    env = RoutingEnv(scenario, EnvConfig(beta=beta))
    out: dict = {"command": f"python benchmarks/dp_two_route.py evaluate --beta {beta:g} "
                            f"--seeds {' '.join(map(str, seeds))}",
                 "beta": beta, "seeds": seeds, "policies": {}}
    try:
        for spec in ("dp", "pre-dso", "dso", "ue"):
            started = time.perf_counter()
            policy = make_policy(spec, scenario)
            results, queues = [], []
            for i, seed in enumerate(seeds):
                results.append(run_episode(env, policy, seed, episode=i))
                queues.append([round(x, 1) for x in getattr(policy, "queues", [])])
            ttt = np.array([r.ttt for r in results]) / 3600.0
            row = {"mean_veh_h": float(ttt.mean()),
                   "se_veh_h": float(ttt.std(ddof=1) / np.sqrt(len(ttt))) if len(ttt) > 1 else 0.0,
                   "ttt_veh_h": [round(float(x), 3) for x in ttt],
                   "all_arrived": all(r.arrived == r.vehicles for r in results),
                   "first_path_ratio": [[round(x, 3) for x in r.first_path_ratio]
                                        for r in results],
                   "wall_seconds": time.perf_counter() - started}
            if isinstance(policy, DPPolicy):
                row["model_expected_veh_h"] = policy.solution(beta).expected_cost / 3600.0
                row["queues_read_veh"] = queues
            out["policies"][spec] = row
    finally:
        env.close()
    return out


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    m = commands.add_parser("measure", help="measure the point-queue parameters")
    m.add_argument("--seeds", type=int, default=8, help="SUMO seeds 0..S-1 per run")
    e = commands.add_parser("evaluate", help="dp vs pre-dso, dso, ue")
    e.add_argument("--beta", type=float, default=0.1)
    e.add_argument("--seeds", type=int, nargs="+", default=[1000, 1001, 1002, 1003, 1004])
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    result = measure(args.seeds) if args.command == "measure" else evaluate(args.beta, args.seeds)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
