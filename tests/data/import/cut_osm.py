"""Cut a bounding box out of an OSM file with osmium (the fixture osm-helsinki-cut).

    python tests/data/import/cut_osm.py ../shared/data/osm-helsinki/Helsinki.osm.pbf \
        tests/data/import/osm-helsinki-cut/helsinki-cut.osm.pbf 24.9372 60.1655 24.9492 60.1740

Keeps every way with a node inside the box with all its nodes (as `osmium extract
--strategy complete_ways` does) and the relations whose members are all kept. The data is
© OpenStreetMap contributors, ODbL 1.0.
"""

from __future__ import annotations

import sys
from pathlib import Path

import osmium


def cut(source: str, target: str, west: float, south: float, east: float, north: float) -> None:
    inside = {n.id for n in osmium.FileProcessor(source, osmium.osm.NODE)
              if n.location.valid() and west <= n.location.lon <= east
              and south <= n.location.lat <= north}
    ways, refs = set(), set()
    for way in osmium.FileProcessor(source, osmium.osm.WAY):
        ids = [n.ref for n in way.nodes]
        if any(i in inside for i in ids):
            ways.add(way.id)
            refs.update(ids)
    Path(target).unlink(missing_ok=True)
    writer = osmium.SimpleWriter(target)
    for obj in osmium.FileProcessor(source):
        if obj.is_node() and obj.id in refs:
            writer.add_node(obj)
        elif obj.is_way() and obj.id in ways:
            writer.add_way(obj)
        elif obj.is_relation() and all(
                (m.type == "n" and m.ref in refs) or (m.type == "w" and m.ref in ways)
                for m in obj.members):
            writer.add_relation(obj)
    writer.close()


if __name__ == "__main__":
    cut(sys.argv[1], sys.argv[2], *map(float, sys.argv[3:7]))
