"""One target lane per lane and next edge: ``net.con.xml`` derived from netconvert's own build.

netconvert connects a lane that meets a wider edge to two or more of its lanes (e.g. a 1-lane
on-ramp to lanes 0 and 1 of the freeway). SUMO 1.28's mesoscopic model with lane queues
(``--meso-lane-queue``, needed for lane closures in meso) crashes (segmentation fault) when
several vehicles pass such a connection (measured on the Anaheim import; the 1-lane ramp
``310_151`` onto the 4-lane ``151_150``: 6 vehicles departing together crash it, 3 do not, and
they do not once the ramp keeps only its connection to lane 0). The rule: of each lane's
connections to one next edge, only the one to the lowest (rightmost) target lane is kept;
every other connection, and so every movement between edges, stays as netconvert built it.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path
from xml.sax.saxutils import quoteattr

#: README note of an import whose connections were reduced (``{}``: connections dropped).
CONNECTIONS_NOTE = ("Lane connections (net.con.xml): every lane reaches at most one lane of each "
                    "next edge, the rightmost netconvert gave it ({} connections to further "
                    "lanes dropped; SUMO 1.28's meso with lane queues crashes on them); every "
                    "movement between edges is kept.")


def single_lane_connections(net_file: Path) -> tuple[str, int] | None:
    """``(con.xml text, connections dropped)`` for the edges of the built ``net_file`` that
    have a lane connected to several lanes of one next edge; None if there is none."""
    lanes: dict[str, dict[tuple[int, str], list[int]]] = defaultdict(lambda: defaultdict(list))
    for connection in ET.parse(net_file).getroot().iter("connection"):
        source = connection.get("from", "")
        if source.startswith(":"):  # internal lanes of junctions
            continue
        lanes[source][int(connection.get("fromLane", "0")), connection.get("to", "")].append(
            int(connection.get("toLane", "0")))
    lines, dropped = ["<connections>"], 0
    for source in sorted(lanes):
        targets = lanes[source]
        if all(len(t) == 1 for t in targets.values()):
            continue  # netconvert's connections of this edge are kept as they are
        for (from_lane, to), to_lanes in sorted(targets.items()):
            dropped += len(to_lanes) - 1
            lines.append(f"    <connection from={quoteattr(source)} to={quoteattr(to)} "
                         f'fromLane="{from_lane}" toLane="{min(to_lanes)}"/>')
    if not dropped:
        return None
    return "\n".join([*lines, "</connections>", ""]), dropped
