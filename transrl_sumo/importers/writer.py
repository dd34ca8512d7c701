"""Write an :class:`~.plan.ImportPlan` as a scenario directory: ``net.nod.xml``, ``net.edg.xml``,
``scenario.toml`` and ``README.md`` (see README "Scenario format").

Edges carry explicit ``length`` (m), ``numLanes`` and ``speed`` (m/s), rounded to 0.01 (the
precision of SUMO's network files); ``[links.ID]`` tables carry the CTM capacity (veh/h/lane) and
jam density (veh/km/lane) a link's source gives. The first line of ``scenario.toml`` is
:data:`MARKER`, by which a later import recognises a directory it may replace.
"""

from __future__ import annotations

import json
from pathlib import Path
from xml.sax.saxutils import quoteattr

from transrl_sumo.importers.network import NetworkPlan
from transrl_sumo.importers.plan import ImportPlan
from transrl_sumo.scenario.load import SCENARIO_FILE

#: First line of every scenario.toml written by the importer.
MARKER = "# written by transrl-sumo import; importing into this directory again replaces it"
#: The files an import writes (a directory holding only these may be replaced).
WRITTEN_FILES = ("net.nod.xml", "net.edg.xml", "net.con.xml", "net.tll.xml", "net.typ.xml",
                 SCENARIO_FILE, "README.md")


def write_network(network: NetworkPlan, directory: Path) -> None:
    """Write ``net.nod.xml`` and ``net.edg.xml`` of ``network`` into ``directory``."""
    (directory / "net.nod.xml").write_text(nodes_xml(network), encoding="utf-8")
    (directory / "net.edg.xml").write_text(edges_xml(network), encoding="utf-8")


def write_scenario(plan: ImportPlan, directory: Path, command: str) -> None:
    """Write ``scenario.toml`` and ``README.md`` of ``plan`` into ``directory``."""
    (directory / SCENARIO_FILE).write_text(scenario_toml(plan), encoding="utf-8")
    (directory / "README.md").write_text(readme(plan, command), encoding="utf-8")


def nodes_xml(network: NetworkPlan) -> str:
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             "<!-- written by transrl-sumo import; coordinates in m -->", "<nodes>"]
    lines += [f'    <node id={quoteattr(n.id)} x="{n.x:.2f}" y="{n.y:.2f}" '
              f'type="{"traffic_light" if n.signal else "priority"}"/>' for n in network.nodes]
    return "\n".join([*lines, "</nodes>", ""])


def edges_xml(network: NetworkPlan) -> str:
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             "<!-- written by transrl-sumo import; length m, speed m/s -->", "<edges>"]
    lines += [f"    <edge id={quoteattr(e.id)} from={quoteattr(e.from_node)} "
              f'to={quoteattr(e.to_node)} numLanes="{e.lanes}" speed="{e.speed:.2f}" '
              f'length="{e.length:.2f}"/>' for e in network.links]
    return "\n".join([*lines, "</edges>", ""])


def _string(text: str) -> str:
    """A TOML basic string (JSON's escapes are TOML's)."""
    return json.dumps(text, ensure_ascii=False)


def _strings(items: tuple[str, ...]) -> str:
    return "[" + ", ".join(_string(i) for i in items) + "]"


def scenario_toml(plan: ImportPlan) -> str:
    out = [MARKER, f"name = {_string(plan.name)}", f"description = {_string(plan.description)}",
           "", "[timing]", f"interval = {plan.interval}", f"intervals = {plan.intervals}",
           f"clearance = {plan.clearance}"]
    for od in plan.ods:
        out += ["", "[[od]]", f"id = {_string(od.id)}", f"origin = {_string(od.origin)}",
                f"destination = {_string(od.destination)}",
                "demand = [" + ", ".join(repr(float(r)) for r in od.demand) + "]",
                "paths = [" + ", ".join(_strings(p) for p in od.paths) + "]",
                f"controlled = {'true' if od.id in plan.controlled else 'false'}"]
        if od.baseline is not None:
            out.append("baseline = [" + ", ".join(repr(float(r)) for r in od.baseline) + "]")
    out += ["", "[observe]", f"links = {_strings(plan.observed)}"]
    if plan.vehicle:
        out += ["", "[vehicle]", *(f"{k} = {float(v)!r}" for k, v in plan.vehicle.items())]
    for link in plan.links:
        params = [(k, v) for k, v in (("capacity", link.capacity),
                                      ("jam_density", link.jam_density)) if v is not None]
        if params:
            out += ["", f"[links.{_string(link.id)}]"]
            out += [f"{k} = {float(v)!r}" for k, v in params]
    return "\n".join(out) + "\n"


def readme(plan: ImportPlan, command: str) -> str:
    n_paths = sum(len(od.paths) for od in plan.ods)
    lines = [
        f"# {plan.name}", "",
        f"Imported by `transrl-sumo import` from {plan.source}.", "",
        "Command line (every option explicit):", "", "```sh", command, "```", "",
        "## Contents", "",
        *(plan.contents or (f"- `net.nod.xml`, `net.edg.xml`: {len(plan.nodes)} nodes, "
                            f"{len(plan.links)} edges (virtual origin/destination edges "
                            "included).",)),
        f"- `scenario.toml`: {len(plan.ods)} ODs ({len(plan.controlled)} controlled), "
        f"{n_paths} paths, {len(plan.observed)} observed links, {plan.vehicles:.1f} vehicles "
        f"over the horizon of {plan.interval * plan.intervals} s.", "",
        "## Conversion of the source", "",
        *[f"- {note}" for note in plan.notes], "",
        "## Choices of the importer", "",
        *[f"- {choice}" for choice in plan.choices], "",
    ]
    return "\n".join(lines)
