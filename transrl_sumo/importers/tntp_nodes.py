"""Node coordinates of a TNTP network: a TNTP node file or a GeoJSON file of points.

- TNTP node file (``*_node.tntp``): a header line (``node X Y ;``), then one line per node,
  ``id x y``, optionally ended by ``;``. Coordinates with every ``|x| <= 180`` and ``|y| <= 90``
  are taken as longitude/latitude in degrees and projected (:func:`.layout.project_lonlat`);
  otherwise as planar coordinates in the network file's length unit.
- GeoJSON (``.geojson`` / ``.json``, e.g. ``anaheim_nodes.geojson``): a FeatureCollection of
  ``Point`` features whose ``properties.id`` (or ``node``) is the node id; coordinates are
  longitude/latitude (RFC 7946) and projected.

Every node on a link needs coordinates and every id must be a node of the network file (1..NUMBER
OF NODES; nodes on no link are skipped). Output: node id -> (x, y) in m. Errors: one-line
:class:`~transrl_sumo.errors.ScenarioError` naming the file and line (TNTP) or feature (GeoJSON).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from transrl_sumo.errors import ScenarioError
from transrl_sumo.importers.layout import project_lonlat


def read_node_file(path: Path, known: set[str], nodes: set[str], length_unit_m: float
                   ) -> tuple[dict[str, tuple[float, float]], str]:
    """Coordinates (m) of every node in ``nodes`` (ids outside ``known`` are an error), and a
    sentence saying how they were read."""
    if not path.is_file():
        raise ScenarioError(path, "no such node file")
    if path.suffix.lower() in (".geojson", ".json"):
        points, where = _geojson_points(path, known), "GeoJSON longitude/latitude"
        lonlat = True
    else:
        points, lonlat = _tntp_points(path, known)
        where = ("TNTP node file, longitude/latitude" if lonlat
                 else "TNTP node file, planar in the network's length unit")
    points = {n: p for n, p in points.items() if n in nodes}
    missing = sorted(nodes - set(points), key=_node_order)
    if missing:
        raise ScenarioError(path, f"no coordinates for node {missing[0]} ({len(missing)} of the "
                            f"network's {len(nodes)} nodes have none)")
    if lonlat:
        coordinates = project_lonlat(points)
        how = f"Node coordinates: {path.name} ({where}, equirectangular projection about the " \
              "mean point)."
    else:
        coordinates = {n: (x * length_unit_m, y * length_unit_m) for n, (x, y) in points.items()}
        how = f"Node coordinates: {path.name} ({where})."
    return coordinates, how


def _node_order(node: str) -> tuple[int, str]:
    return (int(node), "") if node.isdigit() else (10**12, node)


def _tntp_points(path: Path, nodes: set[str]) -> tuple[dict[str, tuple[float, float]], bool]:
    """Raw (x, y) per node of a TNTP node file, and whether they look like degrees."""
    points: dict[str, tuple[float, float]] = {}
    header_seen = False
    for number, line in enumerate(_text(path).splitlines(), start=1):
        text = line.strip().removesuffix(";").strip()
        if not text or text.startswith("~"):
            continue
        fields = text.split()
        if not header_seen and not _is_number(fields[0]):
            header_seen = True
            continue
        if len(fields) != 3:
            raise ScenarioError(path, f"line {number}: expected 3 columns (node x y), found "
                                f"{len(fields)}")
        node = _node_id(fields[0])
        if node not in nodes:
            raise ScenarioError(path, f"line {number}: unknown node {fields[0]!r} (not a node of "
                                "the network file)")
        if node in points:
            raise ScenarioError(path, f"line {number}: node {node} is listed twice")
        points[node] = (_coordinate(path, number, fields[1]),
                        _coordinate(path, number, fields[2]))
    lonlat = bool(points) and all(abs(x) <= 180 and abs(y) <= 90 for x, y in points.values())
    return points, lonlat


def _geojson_points(path: Path, nodes: set[str]) -> dict[str, tuple[float, float]]:
    try:
        data = json.loads(_text(path))
    except json.JSONDecodeError as exc:
        raise ScenarioError(path, f"line {exc.lineno}: invalid JSON ({exc.msg})") from None
    features = data.get("features") if isinstance(data, dict) else None
    if not isinstance(features, list):
        raise ScenarioError(path, "not a GeoJSON FeatureCollection (no 'features' list)")
    points: dict[str, tuple[float, float]] = {}
    for i, feature in enumerate(features):
        where = f"features[{i}]"
        properties = feature.get("properties") if isinstance(feature, dict) else None
        geometry = feature.get("geometry") if isinstance(feature, dict) else None
        raw_id = (properties or {}).get("id", (properties or {}).get("node"))
        if raw_id is None:
            raise ScenarioError(path, f"{where}: no properties.id (the node id)")
        node = _node_id(str(raw_id))
        if node not in nodes:
            raise ScenarioError(path, f"{where}: unknown node {raw_id!r} (not a node of the "
                                "network file)")
        coordinates = (geometry or {}).get("coordinates")
        if ((geometry or {}).get("type") != "Point" or not isinstance(coordinates, list)
                or len(coordinates) < 2
                or not all(isinstance(c, int | float) and math.isfinite(c)
                           for c in coordinates[:2])):
            raise ScenarioError(path, f"{where} (node {node}): geometry must be a Point with "
                                "finite [longitude, latitude]")
        if node in points:
            raise ScenarioError(path, f"{where}: node {node} is listed twice")
        points[node] = (float(coordinates[0]), float(coordinates[1]))
    return points


def _text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ScenarioError(path, "not UTF-8 text") from None
    except OSError as exc:
        raise ScenarioError(path, f"cannot read it ({exc.strerror or exc})") from None


def _node_id(text: str) -> str:
    """``"17"``, ``"17.0"`` -> ``"17"`` (TNTP ids are integers)."""
    try:
        value = float(text)
    except ValueError:
        return text
    return str(int(value)) if value.is_integer() else text


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _coordinate(path: Path, number: int, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise ScenarioError(path, f"line {number}: coordinate {text!r} is not a finite number")
    return value
