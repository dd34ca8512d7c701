"""Scenarios built in code, without SUMO sources or netconvert: analytic verification cases.

The CTM and the DTA solvers only need the edge graph and link parameters, so hand-made
networks let their results be compared with closed forms (``tests/test_ctm.py``,
``tests/test_dta.py``, ``benchmarks/ctm_speed.py``). Such scenarios cannot run in SUMO.
"""

from __future__ import annotations

from pathlib import Path

from transrl_sumo.scenario.model import (
    Edge,
    LinkModelParams,
    ODPair,
    RoadNetwork,
    Scenario,
    Timing,
)

#: veh/km/lane of every synthetic link (SUMO's 1 / (5 m + 2.5 m)).
JAM_DENSITY = 1000.0 / 7.5

#: (id, from node, to node, length m, speed m/s, lanes, capacity veh/h/lane)
LinkSpec = tuple[str, str, str, float, float, int, float]


def synthetic_scenario(links: list[LinkSpec], paths: list[list[str]], demand: list[float],
                       interval: int = 300, clearance: int = 3600,
                       name: str = "synthetic") -> Scenario:
    """One controlled OD over ``paths`` with mean ``demand`` (veh/h per interval). Successors
    are derived from shared nodes; the CTM uses exactly the given speeds and capacities."""
    by_from: dict[str, list[str]] = {}
    for link in links:
        by_from.setdefault(link[1], []).append(link[0])
    edges = {lid: Edge(id=lid, from_node=a, to_node=b, length=length, speed=speed,
                       lanes=lanes, successors=tuple(sorted(by_from.get(b, []))))
             for lid, a, b, length, speed, lanes, _ in links}
    params = {lid: LinkModelParams(capacity=cap, jam_density=JAM_DENSITY, free_flow_speed=speed)
              for lid, _, _, _, speed, _, cap in links}
    od = ODPair(id="od", origin=paths[0][0], destination=paths[0][-1], demand=tuple(demand),
                paths=tuple(tuple(p) for p in paths), controlled=True,
                baseline=(1.0,) + (0.0,) * (len(paths) - 1))
    return Scenario(name=name, description="", directory=Path(name),
                    timing=Timing(interval=interval, intervals=len(demand), clearance=clearance),
                    reward_scale=1.0, network=RoadNetwork(net_file=Path("none"), edges=edges),
                    ods=(od,), observed_links=(), link_params=params)


# The analytic two-route case. lambda = 3000 veh/h for H = 1800 s (six 300 s intervals);
# route 1: free-flow T1 = 120 s with a one-lane bottleneck mu1 = 1800 veh/h and room for its
# queue; route 2: uncongested, Delta = 200 s slower. UE uses route 1 alone until its delay
# reaches Delta at t* = Delta mu1 / (lambda - mu1) = 300 s, then 0.6:
# TTT_UE = 1500 T1 + lambda T Delta / 2 + lambda (H - T) Delta = 455 000 veh·s.
# SO (ratios constant per interval): route 1 fed at exactly mu1 (ratio 0.6) costs
# 1500 T1 + (lambda - mu1) H Delta = 300 000 veh·s, but in the last interval a short queue is
# cheaper than Delta: with ratio r there, a = r lambda - mu1 >= 0, the interval's excess cost is
# C(r) = Delta (1 - r) lambda T + T^2 a / 2 + T^2 a^2 / (2 mu1); C'(r) = 0 at
# a = mu1 (Delta / T - 1/2) = 1/12 veh/s, r = 0.7, C = 15 000 + 3 750 + 625 = 19 375 instead of
# 20 000. Earlier intervals stay at 0.6: a vehicle queued there waits until the last
# interval's queue clears (t_c = 1850 s), >= 350 s > Delta. TTT_SO = 299 375 veh·s.
ANALYTIC_LINKS: list[LinkSpec] = [
    ("o", "n0", "n1", 500.0, 25.0, 2, 1800.0),
    ("r1a", "n1", "n2", 1500.0, 25.0, 2, 1800.0),
    ("r1b", "n2", "n3", 500.0, 25.0, 1, 1800.0),
    ("r2", "n1", "n3", 2800.0, 10.0, 2, 1800.0),
    ("d", "n3", "n4", 500.0, 25.0, 3, 1800.0),
]
ANALYTIC_PATHS = [["o", "r1a", "r1b", "d"], ["o", "r2", "d"]]
ANALYTIC_DEMAND = [3000.0] * 6 + [0.0] * 2
ANALYTIC_TTT_SO = 299_375.0
ANALYTIC_TTT_UE = 455_000.0


def analytic_two_route() -> Scenario:
    """The analytic two-route case (closed-form UE and SO above)."""
    return synthetic_scenario(ANALYTIC_LINKS, ANALYTIC_PATHS, ANALYTIC_DEMAND,
                              name="analytic-two-route")
