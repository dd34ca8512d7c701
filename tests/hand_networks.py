"""Scenarios built by hand (no netconvert) for analytic tests of the CTM and the DTA solvers."""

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

#: veh/km/lane used by every hand network (SUMO's 1 / 7.5 m).
JAM = 1000.0 / 7.5


def hand_scenario(links: list[tuple[str, str, str, float, float, int, float]],
                  paths: list[list[str]], demand: list[float], interval: int = 300,
                  clearance: int = 3600) -> Scenario:
    """One OD over ``paths``. ``links``: (id, from, to, length m, speed m/s, lanes, capacity
    veh/h/lane). Successors are derived from shared nodes."""
    by_from: dict[str, list[str]] = {}
    for link in links:
        by_from.setdefault(link[1], []).append(link[0])
    edges = {lid: Edge(id=lid, from_node=a, to_node=b, length=length, speed=speed,
                       lanes=lanes, successors=tuple(sorted(by_from.get(b, []))))
             for lid, a, b, length, speed, lanes, _ in links}
    params = {lid: LinkModelParams(capacity=cap, jam_density=JAM, free_flow_speed=speed)
              for lid, _, _, _, speed, _, cap in links}
    od = ODPair(id="od", origin=paths[0][0], destination=paths[0][-1], demand=tuple(demand),
                paths=tuple(tuple(p) for p in paths), controlled=True,
                baseline=(1.0,) + (0.0,) * (len(paths) - 1))
    return Scenario(name="hand", description="", directory=Path("hand"),
                    timing=Timing(interval=interval, intervals=len(demand), clearance=clearance),
                    reward_scale=1.0, network=RoadNetwork(net_file=Path("none"), edges=edges),
                    ods=(od,), observed_links=(), link_params=params)
