"""Cut a small corner out of the Anaheim TNTP data set (for tests/data/import/tntp-anaheim-cut).

Keeps the nodes inside a longitude/latitude box, the links between them and the trips between the
kept zones that still have a path in the cut (not crossing another zone); renumbers zones 1..Z and
through nodes after them, keeping their order. Writes files in the formats of the originals.

    python tests/data/import/cut_anaheim.py ../shared/data/tntp-anaheim \
        tests/data/import/tntp-anaheim-cut
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import networkx as nx

BOX = (-118.02, -117.955, 33.82, 33.88)  # lon min, lon max, lat min, lat max
FIRST_THRU = 39  # of the original


def main(source: Path, target: Path) -> None:
    features = json.loads((source / "anaheim_nodes.geojson").read_text())["features"]
    points = {f["properties"]["id"]: f["geometry"]["coordinates"] for f in features}
    inside = sorted(n for n, (x, y) in points.items()
                    if BOX[0] <= x <= BOX[1] and BOX[2] <= y <= BOX[3])
    net_lines = (source / "Anaheim_net.tntp").read_text().splitlines()
    start = next(i for i, ln in enumerate(net_lines) if ln.startswith("<END OF METADATA>"))
    header = [ln for ln in net_lines[:start] if ln.startswith("<ORIGINAL HEADER>")]
    body = net_lines[start + 1:]
    links = []
    for line in body:
        fields = line.replace(";", "").split()
        if len(fields) == 10 and not line.strip().startswith("~"):
            a, b = int(fields[0]), int(fields[1])
            if a in inside and b in inside:
                links.append((a, b, fields[2:]))
    used = sorted({n for a, b, _ in links for n in (a, b)})
    zones = [n for n in used if n < FIRST_THRU]
    thru = [n for n in used if n >= FIRST_THRU]
    number = {n: i + 1 for i, n in enumerate(zones + thru)}
    graph = nx.DiGraph()
    for a, b, _ in links:
        graph.add_edge((a, "from") if a < FIRST_THRU else (a, ""),
                       (b, "to") if b < FIRST_THRU else (b, ""))
    trips = _trips(source / "Anaheim_trips.tntp")
    kept = {(o, d): f for (o, d), f in trips.items() if o in zones and d in zones and o != d
            and (o, "from") in graph and (d, "to") in graph
            and nx.has_path(graph, (o, "from"), (d, "to"))}
    target.mkdir(parents=True, exist_ok=True)
    net = [f"<NUMBER OF ZONES> {len(zones)}", f"<NUMBER OF NODES> {len(used)}",
           f"<FIRST THRU NODE> {len(zones) + 1}", f"<NUMBER OF LINKS> {len(links)}", *header,
           "<END OF METADATA>", "", "",
           "~\tinit_node\tterm_node\tcapacity\tlength\tfree_flow_time\tb\tpower\tspeed\ttoll"
           "\tlink_type\t;"]
    net += ["\t" + "\t".join([str(number[a]), str(number[b]), *rest]) + "\t;"
            for a, b, rest in sorted(links, key=lambda link: (number[link[0]], number[link[1]]))]
    (target / "anaheim-cut_net.tntp").write_text("\n".join(net) + "\n")
    total = sum(kept.values())
    lines = [f"<NUMBER OF ZONES> {len(zones)}", f"<TOTAL OD FLOW> {total:.2f}",
             "<END OF METADATA>", "", ""]
    for o in zones:
        entries = [f"{number[d]:5d} : {f:10.2f};" for (oo, d), f in sorted(kept.items())
                   if oo == o]
        if entries:
            lines += [f"Origin {number[o]}", "    " + "    ".join(entries), ""]
    (target / "anaheim-cut_trips.tntp").write_text("\n".join(lines) + "\n")
    nodes = {"type": "FeatureCollection", "name": "anaheim-cut_nodes", "features": [
        {"type": "Feature", "properties": {"id": number[n], "anaheim_id": n},
         "geometry": {"type": "Point", "coordinates": points[n]}} for n in zones + thru]}
    (target / "anaheim-cut_nodes.geojson").write_text(json.dumps(nodes, indent=1) + "\n")
    print(f"{len(zones)} zones, {len(used)} nodes, {len(links)} links, {len(kept)} ODs, "
          f"{total:.2f} trips")


def _trips(path: Path) -> dict[tuple[int, int], float]:
    flows, origin = {}, None
    for line in path.read_text().splitlines():
        if line.startswith("Origin"):
            origin = int(line.split()[1])
        elif origin is not None and ":" in line:
            for entry in filter(str.strip, line.split(";")):
                d, f = entry.split(":")
                flows[origin, int(d)] = float(f)
    return flows


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
