"""``import sumo NET.net.xml [--routes FILE ...]``: an existing SUMO scenario.

The network becomes plain XML by ``netconvert --sumo-net-file NET --plain-output-prefix`` (nodes,
edges, connections, signal programs, types), with every edge's length written explicitly from
NET (see :mod:`.plain`); the routes, trips or flows files become edge-to-edge OD demand
(:mod:`.sumo_demand`, :mod:`.edge_ods`); without ``--routes``, demand between fringe zones
(:mod:`.fringe`).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from transrl_sumo.errors import ScenarioError
from transrl_sumo.importers.plain import (
    PlainOptions,
    PlainSource,
    lane_lengths,
    run_plain_netconvert,
    write_explicit_lengths,
)
from transrl_sumo.importers.sumo_demand import read_demand


def read_sumo(net: Path, options: PlainOptions | None) -> PlainSource:
    """The :class:`PlainSource` of a SUMO network and its demand files.

    Raises:
        ScenarioError: a missing network or demand file, a demand file that cannot be read.
    """
    options = options or PlainOptions()
    if not net.is_file():
        raise ScenarioError(net, "no such file")
    releases, vehicle_types = read_demand(options.routes) if options.routes else (None, {})
    name = net.name.removesuffix(".gz").removesuffix(".xml").removesuffix(".net")

    def convert(directory: Path) -> tuple[str, ...]:
        run_plain_netconvert(["--sumo-net-file", str(net)], directory, net)
        try:
            lengths = lane_lengths(net)
        except (ET.ParseError, OSError, ValueError, TypeError) as exc:  # rare: netconvert read it
            raise ScenarioError(net, f"cannot read its lanes ({exc})") from None
        changed = write_explicit_lengths(directory / "net.edg.xml", lengths)
        return (f"The network is {net}, converted by `netconvert --sumo-net-file` to plain XML; "
                f"{changed} of {len(lengths)} edges got an explicit length from it.",)

    files = ", ".join(str(f) for f in options.routes) or "no demand file"
    return PlainSource(name=name, source=f"the SUMO network {net} ({files})", convert=convert,
                       releases=releases, options=options,
                       vehicle_types=vehicle_types)
