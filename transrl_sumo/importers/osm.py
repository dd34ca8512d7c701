"""``import osm FILE``: an OpenStreetMap extract (``.osm``, ``.osm.xml``, ``.osm.gz``, ``.osm.bz2``,
``.osm.pbf``), read with `osmium <https://osmcode.org/pyosmium/>`_.

1. osmium reads the file (an unreadable file, an empty extract or one without roads of the
   requested classes is a one-line error) and writes a filtered ``.osm.xml`` keeping the ways
   whose ``highway`` tag is one of ``--road-classes`` (each with its ``_link`` class), the nodes
   they use and the turn restrictions (``type=restriction`` relations) among the kept ways.
2. netconvert converts it with the options a SUMO user would give an OSM import
   (:data:`OSM_OPTIONS`: ramps guessed, close junctions joined, signals guessed from OSM's
   ``traffic_signals`` nodes and joined, simple ones discarded, roundabouts guessed, geometry
   nodes removed, isolated edges and all but the largest connected component removed,
   passenger-car edges only, no turnarounds), writing the plain XML and, for the lengths, the
   network (see :mod:`.plain`).

Map data: © OpenStreetMap contributors, ODbL 1.0 (https://www.openstreetmap.org/copyright).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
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
from transrl_sumo.settings import setting, validate

#: Road classes (OSM ``highway`` values) kept by default; each brings its ``_link`` class.
DEFAULT_ROAD_CLASSES = ("motorway", "trunk", "primary", "secondary", "tertiary")
#: netconvert options of the OSM conversion (besides input and output files).
OSM_OPTIONS = ("--ramps.guess", "true", "--junctions.join", "true",
               "--tls.guess-signals", "true", "--tls.discard-simple", "true",
               "--tls.join", "true", "--roundabouts.guess", "true",
               "--geometry.remove", "true", "--remove-edges.isolated", "true",
               "--keep-edges.components", "1", "--keep-edges.by-vclass", "passenger",
               "--no-turnarounds", "true", "--no-warnings", "true")
#: File names osmium reads (by their ending).
SUFFIXES = (".osm", ".osm.xml", ".osm.gz", ".osm.bz2", ".osm.pbf", ".pbf")
#: The attribution of OSM-derived data.
ODBL_NOTICE = ("Map data © OpenStreetMap contributors, ODbL 1.0 "
               "(https://www.openstreetmap.org/copyright).")


def _classes(text: str) -> tuple[str, ...]:
    return tuple(c.strip() for c in text.split(",") if c.strip())


def _classes_problem(value: tuple[str, ...]) -> str | None:
    if not value or not all(isinstance(c, str) and c.isidentifier() for c in value):
        return f"must be a comma-separated list of OSM highway values, got {value!r}"
    return None


@dataclass(frozen=True)
class OsmOptions(PlainOptions):
    """Options of ``import osm``: the demand options and the road classes kept.

    Attributes:
        road_classes: OSM ``highway`` values kept (each with its ``_link`` class).
    """

    road_classes: tuple[str, ...] = setting(
        DEFAULT_ROAD_CLASSES, help="comma-separated OSM highway classes to keep, each with its "
        "_link class", parse=_classes, check=_classes_problem, metavar="LIST")

    def __post_init__(self) -> None:
        validate(self)


def highway_values(classes: tuple[str, ...]) -> frozenset[str]:
    """The ``highway`` tag values kept for ``classes`` (with their ``_link`` classes)."""
    return frozenset(classes) | {f"{c}_link" for c in classes if not c.endswith("_link")}


def read_osm(file: Path, options: OsmOptions | None) -> PlainSource:
    """The :class:`PlainSource` of an OSM extract.

    Raises:
        ScenarioError: a missing, unreadable or empty file, no roads of the classes kept, or a
            demand file that cannot be read.
    """
    import osmium  # deferred: only this format needs it

    options = options or OsmOptions()
    if not file.is_file():
        raise ScenarioError(file, "no such file")
    if not file.name.endswith(SUFFIXES):
        raise ScenarioError(file, f"not an OSM file name (expected one ending in "
                            f"{', '.join(SUFFIXES)})")
    wanted = highway_values(options.road_classes)
    ways, refs, counts = _scan(osmium, file, wanted)
    if not counts[0] and not counts[1]:
        raise ScenarioError(file, "empty extract: no nodes and no ways")
    if not ways:
        raise ScenarioError(file, f"no drivable roads: none of its {counts[1]} ways has a "
                            f"highway class of {', '.join(options.road_classes)} (or their "
                            "_link classes; see --road-classes)")
    releases, vehicle_types = read_demand(options.routes) if options.routes else (None, {})
    name = file.name
    for suffix in SUFFIXES:
        name = name.removesuffix(suffix)

    def convert(directory: Path) -> tuple[str, ...]:
        with tempfile.TemporaryDirectory(prefix="transrl-osm-") as work:
            filtered = Path(work) / f"{name}.osm.xml"
            kept = _write_filtered(osmium, file, filtered, ways, refs)
            net = Path(work) / "full.net.xml"
            run_plain_netconvert(["--osm-files", str(filtered)], directory, file,
                                 [*OSM_OPTIONS, "--output-file", str(net)])
            lengths = lane_lengths(net)
            if not lengths:
                raise ScenarioError(file, "no drivable roads left after netconvert's OSM "
                                    "import (all removed as isolated or not for cars)")
            write_explicit_lengths(directory / "net.edg.xml", lengths)
        return (f"Read with osmium: {counts[0]} nodes, {counts[1]} ways; kept {len(ways)} ways "
                f"of the highway classes {', '.join(sorted(wanted))}, {kept[0]} nodes and "
                f"{kept[1]} turn restrictions.",
                f"Converted by `netconvert {' '.join(OSM_OPTIONS)}`: {len(lengths)} edges.",
                ODBL_NOTICE)

    files = ", ".join(str(f) for f in options.routes) or "fringe-zone demand"
    return PlainSource(name=name, source=f"the OpenStreetMap extract {file} ({files})",
                       convert=convert, releases=releases, options=options,
                       vehicle_types=vehicle_types)


def _scan(osmium, file: Path, wanted: frozenset[str]
          ) -> tuple[set[int], set[int], tuple[int, int]]:
    """(ids of kept ways, node ids they use, (nodes, ways) in the file)."""
    ways: set[int] = set()
    refs: set[int] = set()
    nodes = all_ways = 0
    try:
        for obj in osmium.FileProcessor(str(file), osmium.osm.NODE | osmium.osm.WAY):
            if obj.is_node():
                nodes += 1
                continue
            all_ways += 1
            if obj.tags.get("highway") in wanted:
                ways.add(obj.id)
                refs.update(n.ref for n in obj.nodes)
    except RuntimeError as exc:
        raise ScenarioError(file, f"cannot read it as OSM data ({_first_line(exc)})") from None
    return ways, refs, (nodes, all_ways)


def _write_filtered(osmium, file: Path, out: Path, ways: set[int], refs: set[int]
                    ) -> tuple[int, int]:
    """Write the kept ways, their nodes and turn restrictions; (nodes, restrictions) kept."""
    nodes = restrictions = 0
    writer = osmium.SimpleWriter(str(out))
    try:
        for obj in osmium.FileProcessor(str(file)):
            if obj.is_node() and obj.id in refs:
                writer.add_node(obj)
                nodes += 1
            elif obj.is_way() and obj.id in ways:
                writer.add_way(obj)
            elif (obj.is_relation() and obj.tags.get("type") == "restriction"
                  and all(m.type != "w" or m.ref in ways for m in obj.members)):
                writer.add_relation(obj)
                restrictions += 1
    except RuntimeError as exc:
        raise ScenarioError(file, f"cannot read it as OSM data ({_first_line(exc)})") from None
    finally:
        writer.close()
    return nodes, restrictions


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
