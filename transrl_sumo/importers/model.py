"""The network an importer has read, before it becomes a scenario directory.

Every reader of a graph format (:mod:`.tntp`, :mod:`.macposts`) turns its source files into one
:class:`SourceNetwork`; one writer turns that into plain SUMO XML plus ``scenario.toml``. (OSM and
SUMO networks arrive as netconvert's plain XML instead: :mod:`.plain`.) Units
are SI throughout, whatever the source used: metres (m), metres per second (m/s), vehicles per
hour (veh/h), vehicles per kilometre (veh/km). Readers convert and say in
:attr:`SourceNetwork.notes` which choices they made (these notes go into the scenario's README).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class SourceNode:
    """A node of the source graph.

    Attributes:
        id: the source's node id (as a string).
        x, y: planar coordinates, m (None: the source has none; the writer lays the graph out).
        zone: True for a zone (centroid) node that routes must not pass through.
        signal: True for a junction the writer makes a traffic light (netconvert then
            generates its signal program); False: a priority junction.
    """

    id: str
    x: float | None = None
    y: float | None = None
    zone: bool = False
    signal: bool = False


@dataclass(frozen=True)
class SourceLink:
    """A directed link of the source graph.

    Attributes:
        id: link id used for the SUMO edge.
        from_node, to_node: node ids.
        length: m (always explicit: the SUMO edge gets it whatever the layout).
        lanes: lanes (>= 1).
        speed: free-flow speed, m/s.
        capacity: veh/h per lane, None if the source gives none.
        jam_density: veh/km per lane, None if the source gives none.
        connector: True for a centroid connector or a virtual origin/destination link.
        freeway: True for a freeway link (or freeway ramp) by the reader's rule; the importer
            then gives ODs a path that avoids freeways where one exists (see :mod:`.plan`).
        where: (file, "line N") of the link in the source, for error messages (optional).
    """

    id: str
    from_node: str
    to_node: str
    length: float
    lanes: int
    speed: float
    capacity: float | None = None
    jam_density: float | None = None
    connector: bool = False
    freeway: bool = False
    where: tuple[Path, str] | None = None


@dataclass(frozen=True)
class SourceDemand:
    """Mean demand of one origin-destination pair.

    Attributes:
        origin, destination: node ids (zone nodes or origin/destination nodes).
        rates: veh/h per source interval of length :attr:`SourceNetwork.demand_interval`; a
            static matrix has one rate (its hourly flow) and the writer spreads it over the
            horizon by a time profile.
        where: (file, "line N") of the demand in the source, for error messages (e.g. an
            OD without a path); optional.
    """

    origin: str
    destination: str
    rates: tuple[float, ...]
    where: tuple[Path, str] | None = None


@dataclass(frozen=True)
class SourceNetwork:
    """What a reader hands to the writer.

    Attributes:
        name: scenario name.
        source: one line saying where the data came from (files, data set).
        nodes, links: the graph (links reference nodes by id).
        demand: OD demand (node to node).
        demand_interval: s, the length of one entry of :attr:`SourceDemand.rates`; None for a
            static (one-period) matrix.
        paths: optional given path sets per (origin, destination) node pair, each a tuple of
            link ids (e.g. MAC-POSTS ``path_table``); empty: the writer enumerates paths.
        notes: the reader's conversion choices, one sentence each, for the scenario's README.
        single_lane_connections: the importer then lets every lane reach at most one lane of
            each next edge (:mod:`.connections`); False: netconvert's own lane connections.
    """

    name: str
    source: str
    nodes: tuple[SourceNode, ...]
    links: tuple[SourceLink, ...]
    demand: tuple[SourceDemand, ...]
    demand_interval: float | None = None
    paths: dict[tuple[str, str], tuple[tuple[str, ...], ...]] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    single_lane_connections: bool = False
