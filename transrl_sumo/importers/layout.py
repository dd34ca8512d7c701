"""Node coordinates for the plain XML: projection of longitude/latitude, or a graph layout.

Coordinates only shape the drawing of the network: every edge is written with its length, so
travel distances never depend on them. Units: metres (m), degrees for longitude/latitude.

- :func:`project_lonlat`: equirectangular projection about the mean point (x east, y north):
  x = R cos(lat0) (lon - lon0), y = R (lat - lat0), angles in radians, R = 6 371 008.8 m (mean
  Earth radius). Distortion is far below 1 % over a city.
- :func:`layout_nodes`: for sources without coordinates, a force-directed layout
  (``networkx.spring_layout``, seed 0) of the undirected graph, scaled so that the median drawn
  link is as long as the median given link length (500 nodes or more need scipy).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable
from dataclasses import replace

from transrl_sumo.errors import UsageError
from transrl_sumo.importers.model import SourceLink, SourceNode

#: Mean Earth radius, m.
EARTH_RADIUS_M = 6_371_008.8
#: Seed of the graph layout (the layout is deterministic).
LAYOUT_SEED = 0


def project_lonlat(points: dict[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    """Planar (x, y) in m of each (longitude, latitude) in degrees (see module docstring)."""
    if not points:
        return {}
    lon0 = statistics.fmean(p[0] for p in points.values())
    lat0 = statistics.fmean(p[1] for p in points.values())
    scale_x = EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return {node: (scale_x * math.radians(lon - lon0), EARTH_RADIUS_M * math.radians(lat - lat0))
            for node, (lon, lat) in points.items()}


def layout_nodes(nodes: Iterable[SourceNode], links: Iterable[SourceLink]
                 ) -> dict[str, tuple[float, float]]:
    """Node id -> (x, y) in m from a spring layout scaled to the links' lengths."""
    import networkx as nx

    links = list(links)
    graph = nx.Graph()
    graph.add_nodes_from(sorted(n.id for n in nodes))
    graph.add_edges_from((link.from_node, link.to_node) for link in links)
    try:
        positions = nx.spring_layout(graph, seed=LAYOUT_SEED, method="force")
    except ImportError:  # networkx lays out 500 nodes or more with scipy's sparse arrays
        raise UsageError(f"the source has no node coordinates and {len(graph)} nodes: laying "
                         "out 500 nodes or more needs scipy (pip install scipy)") from None
    drawn = [math.dist(positions[link.from_node], positions[link.to_node]) for link in links]
    drawn = [d for d in drawn if d > 0]
    factor = (statistics.median(link.length for link in links) / statistics.median(drawn)
              if drawn else 100.0)
    return {node: (float(x) * factor, float(y) * factor) for node, (x, y) in positions.items()}


def place_nodes(nodes: tuple[SourceNode, ...], links: tuple[SourceLink, ...]
                ) -> tuple[tuple[SourceNode, ...], bool]:
    """The nodes with coordinates, and whether they were laid out (some had none)."""
    if all(n.x is not None and n.y is not None for n in nodes):
        return nodes, False
    positions = layout_nodes(nodes, links)
    return tuple(replace(n, x=positions[n.id][0], y=positions[n.id][1]) for n in nodes), True
