"""Consistency of a :class:`~.model.SourceNetwork` before it is turned into a scenario.

Readers check their own files line by line; this is the writer's guard for what every format must
satisfy (ids, references, bounds of the scenario format). A problem is a one-line
:class:`~transrl_sumo.errors.ScenarioError` naming the source file and line when the reader gave
them (``where``), else the source.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from transrl_sumo.errors import ScenarioError
from transrl_sumo.importers.model import SourceDemand, SourceLink, SourceNetwork, SourceNode
from transrl_sumo.scenario.load import (
    MAX_CAPACITY_VEH_H_LANE,
    MAX_JAM_DENSITY_VEH_KM_LANE,
    MAX_SPEED_M_S,
    MIN_SPEED_M_S,
)

#: A SUMO node or edge id: no whitespace and none of the characters SUMO reserves.
_ID = re.compile(r"[^\s\"'<>&|;#]+")


def fail(source: SourceNetwork, where: tuple[Path, str] | None, problem: str) -> None:
    """Raise the ScenarioError of ``problem`` at ``where`` (or at the source)."""
    if where is not None:
        raise ScenarioError(where[0], f"{where[1]}: {problem}")
    raise ScenarioError(Path(source.name), problem)


def check_source(source: SourceNetwork) -> None:
    """Raise ScenarioError on the first inconsistency of ``source``."""
    nodes: dict[str, SourceNode] = {}
    for node in source.nodes:
        if node.id in nodes:
            fail(source, None, f"node id {node.id!r} is repeated")
        if not _ID.fullmatch(node.id):
            fail(source, None, f"node id {node.id!r} is not a valid SUMO id")
        nodes[node.id] = node
    links: set[str] = set()
    for link in source.links:
        problem = _link_problem(link, nodes, links)
        if problem:
            fail(source, link.where, f"link {link.id}: {problem}")
        links.add(link.id)
    for demand in source.demand:
        problem = _demand_problem(demand, nodes, source.demand_interval)
        if problem:
            fail(source, demand.where, f"OD {demand.origin} -> {demand.destination}: {problem}")
    by_id = {link.id: link for link in source.links}
    for (origin, destination), paths in source.paths.items():
        for i, path in enumerate(paths):
            problem = _path_problem(path, origin, destination, by_id)
            if problem:
                fail(source, None, f"given path {i} of OD {origin} -> {destination}: {problem}")


def _link_problem(link: SourceLink, nodes: dict[str, SourceNode], links: set[str]
                  ) -> str | None:
    if not _ID.fullmatch(link.id) or link.id in links:
        return "repeated id" if link.id in links else "not a valid SUMO id"
    for end in (link.from_node, link.to_node):
        if end not in nodes:
            return f"unknown node {end!r}"
    if link.from_node == link.to_node:
        return "starts and ends at the same node"
    if not (math.isfinite(link.length) and link.length > 0):
        return f"length must be positive, got {link.length:g} m"
    if not MIN_SPEED_M_S <= link.speed <= MAX_SPEED_M_S:
        return (f"speed {link.speed:g} m/s is outside [{MIN_SPEED_M_S:g}, {MAX_SPEED_M_S:g}] "
                "m/s")
    if link.lanes < 1:
        return f"needs at least 1 lane, got {link.lanes}"
    for name, value, high, unit in (
            ("capacity", link.capacity, MAX_CAPACITY_VEH_H_LANE, "veh/h/lane"),
            ("jam density", link.jam_density, MAX_JAM_DENSITY_VEH_KM_LANE, "veh/km/lane")):
        if value is not None and not (math.isfinite(value) and 0 < value <= high):
            return f"{name} must be in (0, {high:g}] {unit}, got {value:g}"
    return None


def _demand_problem(demand: SourceDemand, nodes: dict[str, SourceNode],
                    interval: float | None) -> str | None:
    for end in (demand.origin, demand.destination):
        if end not in nodes:
            return f"unknown node {end!r}"
    if demand.origin == demand.destination:
        return "origin and destination are the same node"
    if interval is None and len(demand.rates) != 1:
        return f"a static matrix has one value per OD, got {len(demand.rates)}"
    if not demand.rates or not all(math.isfinite(r) and r >= 0 for r in demand.rates):
        return "demand must be finite numbers >= 0 veh/h"
    return None


def _path_problem(path: tuple[str, ...], origin: str, destination: str,
                  links: dict[str, SourceLink]) -> str | None:
    """What is wrong with a given path (link ids from node origin to node destination)."""
    if not path:
        return "is empty"
    for link in path:
        if link not in links:
            return f"unknown link {link!r}"
    if links[path[0]].from_node != origin or links[path[-1]].to_node != destination:
        return f"must start at node {origin} and end at node {destination}"
    for a, b in zip(path, path[1:], strict=False):
        if links[a].to_node != links[b].from_node:
            return f"link {a!r} does not end where {b!r} starts"
    if len(set(path)) != len(path):
        return "uses a link twice"
    return None
