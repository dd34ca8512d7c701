"""Read SUMO demand files (routes, trips, flows) into vehicle releases per edge pair.

Used by ``import sumo`` and ``import osm --routes``. One or more files are read in order, with
route and route-distribution definitions shared between them (as ``sumo -r a,b`` does). What is
read (SUMO's route-file format, https://sumo.dlr.de/docs/Definition_of_Vehicles,_Vehicle_Types,_and_Routes.html):

- ``<vehicle depart=T>`` with a ``<route edges>`` child, a ``route`` attribute naming a
  ``<route>`` or a ``<routeDistribution>``, or ``from``/``to`` edges (then it is a trip);
- ``<trip depart=T from to>`` (``via`` is ignored: a trip gets its shortest path);
- ``<flow begin end>`` with exactly one of ``number`` (equally spaced over [begin, end)),
  ``vehsPerHour`` or ``period`` (a vehicle at begin, begin + period, ... before end, at most
  ``number`` if also given), ``probability`` or ``period="exp(r)"`` (random: r vehicles per s on
  average over [begin, end), counted as that mean), and a route as for a vehicle;
- ``<routeDistribution>`` whose ``<route>`` children give ``edges`` (or ``refId``) and
  ``probability``: a vehicle using it counts as a share of one vehicle on each member route.

``vType`` definitions and each vehicle's ``type`` are read (:func:`read_demand`; the importer
carries the most used type into ``[vehicle]``: :func:`dominant_vehicle_type`); ``person``,
``container``, stops and other vehicle attributes are ignored (every vehicle counts as one
car). TAZ and junction trips (``fromTaz``, ``fromJunction``),
triggered departures, nested distributions and any other element (``<interval>``,
``<include>``, ...) are refused. Times are seconds, or
``[[d:]h:]m:s``. Every problem is a one-line :class:`~transrl_sumo.errors.ScenarioError` naming
the file and line.
"""

from __future__ import annotations

import gzip
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any
from xml.parsers import expat

from transrl_sumo.errors import ScenarioError
from transrl_sumo.scenario.model import VEHICLE_KEYS

#: SUMO's default end of a flow without ``end``, s (24 hours).
FLOW_DEFAULT_END_S = 86400.0
#: Most vehicles one ``<flow>`` may release (a typo in ``end`` must not allocate forever).
MAX_FLOW_VEHICLES = 10_000_000
#: SUMO's type of a vehicle without ``type``.
DEFAULT_VTYPE = "DEFAULT_VEHTYPE"
#: Elements that are skipped with their content (a ``vType``'s attributes are kept first).
_SKIPPED = {"vType", "vTypeDistribution", "person", "personFlow", "container",
            "containerFlow", "param", "stop"}
#: Root elements of a file holding vehicles.
_ROOTS = ("routes", "additional")
_EXP = re.compile(r"exp\(\s*([^)]+)\s*\)")


@dataclass(frozen=True)
class Release:
    """Vehicles of one source element on one route (or one trip).

    Attributes:
        origin, destination: first and last edge ids.
        route: the edges driven, None for a trip (from/to only: its shortest path).
        first, period, count: ``count`` vehicles depart at ``first + i * period`` s.
        rate_begin, rate_end, rate: or, for a random flow, ``rate`` veh/s on average over
            [rate_begin, rate_end) s (``count`` is then 0).
        weight: vehicles per departure (a route distribution's share; 1 otherwise).
        where: (file, "line N") of the element.
    """

    origin: str
    destination: str
    route: tuple[str, ...] | None
    where: tuple[Path, str]
    first: float = 0.0
    period: float = 1.0
    count: int = 0
    rate_begin: float = 0.0
    rate_end: float = 0.0
    rate: float = 0.0
    weight: float = 1.0
    vtype: str = DEFAULT_VTYPE

    def vehicles_between(self, start: float, end: float) -> float:
        """Vehicles (mean for a random flow) departing in [start, end) s."""
        if self.count:
            return self.weight * (_index_at(self, end) - _index_at(self, start))
        overlap = min(end, self.rate_end) - max(start, self.rate_begin)
        return self.weight * self.rate * max(0.0, overlap)

    @property
    def vehicles(self) -> float:
        """All its vehicles (mean for a random flow)."""
        return self.vehicles_between(-math.inf, math.inf)

    @property
    def first_departure(self) -> float:
        """s: the earliest departure (start of the span of a random flow)."""
        return self.first if self.count else self.rate_begin

    def shifted(self, offset: float) -> Release:
        """The same release with every departure time moved by ``offset`` s."""
        return replace(self, first=self.first + offset, rate_begin=self.rate_begin + offset,
                       rate_end=self.rate_end + offset)

    @property
    def last_departure(self) -> float:
        """s: the latest departure (end of the span of a random flow)."""
        if self.count:
            return self.first + (self.count - 1) * self.period
        return self.rate_end if self.rate > 0 else 0.0


def _index_at(release: Release, t: float) -> int:
    """Number of the release's departures before ``t`` s."""
    if t == math.inf:
        return release.count
    if t == -math.inf:
        return 0
    if release.count == 1:
        return int(release.first < t)
    return min(release.count, max(0, math.ceil((t - release.first) / release.period - 1e-9)))


def read_demand_files(files: tuple[Path, ...]) -> tuple[Release, ...]:
    """Every vehicle release of ``files``, in file order (:func:`read_demand`'s releases)."""
    return read_demand(files)[0]


def read_demand(files: tuple[Path, ...]
                ) -> tuple[tuple[Release, ...], dict[str, dict[str, str]]]:
    """Every vehicle release of ``files``, in file order, and the ``vType`` definitions
    (id -> attributes, the last definition of an id wins).

    Raises:
        ScenarioError: a missing or unreadable file, bad XML, or an element that cannot be read
            (file and line).
    """
    routes: dict[str, tuple[tuple[tuple[str, ...], float], ...]] = {}
    vtypes: dict[str, dict[str, str]] = {}
    releases: list[Release] = []
    for file in files:
        reader = _RouteFile(file, routes)
        releases += reader.read()
        vtypes.update(reader.vtypes)
    return tuple(releases), vtypes


class _RouteFile:
    """Streaming reader of one routes file (expat, for line numbers)."""

    def __init__(self, file: Path, routes: dict[str, tuple[tuple[tuple[str, ...], float], ...]]
                 ) -> None:
        self.file = file
        self.routes = routes  # route or distribution id -> ((edges, share), ...)
        self.releases: list[Release] = []
        self.stack: list[tuple[str, dict[str, str], int]] = []
        self.child_routes: list[tuple[tuple[str, ...], float]] = []
        self.vtypes: dict[str, dict[str, str]] = {}
        self.skip_depth = 0
        self.parser = expat.ParserCreate()
        self.parser.StartElementHandler = self.start
        self.parser.EndElementHandler = self.end

    def fail(self, line: int, problem: str) -> None:
        raise ScenarioError(self.file, f"line {line}: {problem}")

    def read(self) -> list[Release]:
        if not self.file.is_file():
            raise ScenarioError(self.file, "no such file")
        opener: Callable[..., Any] = gzip.open if self.file.suffix == ".gz" else open
        try:
            with opener(self.file, "rb") as handle:
                self.parser.ParseFile(handle)
        except expat.ExpatError as exc:
            raise ScenarioError(self.file, f"line {exc.lineno}: not valid XML "
                                f"({expat.ErrorString(exc.code)})") from None
        except (OSError, EOFError) as exc:
            raise ScenarioError(self.file, f"cannot read it ({exc})") from None
        return self.releases

    def start(self, tag: str, attrs: dict[str, str]) -> None:
        line = self.parser.CurrentLineNumber
        if not self.skip_depth and tag == "vType" and attrs.get("id"):
            self.vtypes[attrs["id"]] = dict(attrs)
        if self.skip_depth or tag in _SKIPPED:
            self.skip_depth += 1
            return
        parent = self.stack[-1][0] if self.stack else None
        self.stack.append((tag, attrs, line))
        if tag == "route" and parent in ("vehicle", "flow", "routeDistribution"):
            self.child_routes.append(self._member(attrs, line, parent))
        elif tag == "routeDistribution" and parent in ("vehicle", "flow"):
            self.fail(line, "a <routeDistribution> inside a vehicle or flow is not supported "
                      "(define it at the top level and refer to it by id)")
        elif tag not in (*_ROOTS, "route", "routeDistribution", "vehicle", "trip", "flow"):
            self.fail(line, f"unexpected element <{tag}> in a SUMO routes file")

    def end(self, tag: str) -> None:
        if self.skip_depth:
            self.skip_depth -= 1
            return
        _, attrs, line = self.stack.pop()
        parent = self.stack[-1][0] if self.stack else None
        if tag == "route" and parent in (None, *_ROOTS):
            self._define(attrs.get("id"), ((self._edges(attrs, line), 1.0),), line)
        elif tag == "routeDistribution":  # a nested one was refused in start()
            members, self.child_routes = self.child_routes, []
            if not members:
                self.fail(line, "<routeDistribution> without <route> children")
            self._define(attrs.get("id"), _normalised(members, self, line), line)
        elif tag in ("vehicle", "trip", "flow"):
            members, self.child_routes = self.child_routes, []
            self._release(tag, attrs, line, members)

    def _define(self, route_id: str | None, members: tuple[tuple[tuple[str, ...], float], ...],
                line: int) -> None:
        if not route_id:
            self.fail(line, "a top-level <route> or <routeDistribution> needs an id")
        self.routes[route_id] = members

    def _edges(self, attrs: dict[str, str], line: int) -> tuple[str, ...]:
        edges = tuple(attrs.get("edges", "").split())
        if not edges:
            self.fail(line, "<route> without edges")
        return edges

    def _member(self, attrs: dict[str, str], line: int, parent: str
                ) -> tuple[tuple[str, ...], float]:
        """(edges, probability) of a <route> child."""
        if "refId" in attrs:
            known = self.routes.get(attrs["refId"])
            if known is None or len(known) != 1:
                self.fail(line, f"unknown route {attrs['refId']!r}")
            edges = known[0][0]
        else:
            edges = self._edges(attrs, line)
        probability = _number(self, attrs, "probability", line, 1.0) if parent == \
            "routeDistribution" else 1.0
        if probability < 0:
            self.fail(line, f"probability must be >= 0, got {probability:g}")
        return edges, probability

    def _release(self, tag: str, attrs: dict[str, str], line: int,
                 members: list[tuple[tuple[str, ...], float]]) -> None:
        name = f"{tag} {attrs.get('id', '?')!r}"
        for refused in ("fromTaz", "toTaz", "fromJunction", "toJunction", "fromXY", "toXY",
                        "fromLonLat", "toLonLat"):
            if refused in attrs:
                self.fail(line, f"{name}: {refused} is not supported (give from/to edges or a "
                          "route)")
        routes = self._routes_of(name, tag, attrs, line, members)
        timing = (_flow_timing(self, name, attrs, line) if tag == "flow"
                  else _vehicle_timing(self, name, attrs, line))
        where = (self.file, f"line {line}")
        for route, share in routes:
            if share <= 0:
                continue
            origin, destination = ((route[0], route[-1]) if route is not None
                                   else (attrs["from"], attrs["to"]))
            self.releases.append(Release(origin=origin, destination=destination, route=route,
                                         where=where, weight=share,
                                         vtype=attrs.get("type", DEFAULT_VTYPE), **timing))

    def _routes_of(self, name: str, tag: str, attrs: dict[str, str], line: int,
                   members: list[tuple[tuple[str, ...], float]]
                   ) -> tuple[tuple[tuple[str, ...] | None, float], ...]:
        """((edges or None for a trip, share), ...) of a vehicle, trip or flow."""
        if members:
            return tuple(members[-1:])  # a vehicle has one route child
        if "route" in attrs and tag != "trip":
            known = self.routes.get(attrs["route"])
            if known is None:
                self.fail(line, f"{name}: unknown route {attrs['route']!r} (routes must be "
                          "defined before use)")
            return known
        if "from" in attrs and "to" in attrs:
            return ((None, 1.0),)
        self.fail(line, f"{name}: needs a route (child or attribute) or from and to edges")
        raise AssertionError  # unreachable


def _normalised(members: list[tuple[tuple[str, ...], float]], reader: _RouteFile, line: int
                ) -> tuple[tuple[tuple[str, ...], float], ...]:
    total = sum(p for _, p in members)
    if total <= 0:
        reader.fail(line, "<routeDistribution> probabilities add up to 0")
    return tuple((edges, p / total) for edges, p in members)


def parse_time(text: str) -> float:
    """Seconds from ``"12.5"`` or ``"[[d:]h:]m:s"``; ValueError otherwise."""
    parts = text.strip().split(":")
    if len(parts) > 4:
        raise ValueError(text)
    seconds = 0.0
    for value, unit in zip(reversed(parts), (1, 60, 3600, 86400), strict=False):
        seconds += float(value) * unit
    if not math.isfinite(seconds):
        raise ValueError(text)
    return seconds


def _number(reader: _RouteFile, attrs: dict[str, str], key: str, line: int,
            default: float | None = None, time: bool = False) -> float:
    if key not in attrs:
        if default is None:
            reader.fail(line, f"missing attribute {key!r}")
        return float(default)
    try:
        return parse_time(attrs[key]) if time else float(attrs[key])
    except ValueError:
        reader.fail(line, f"{key}={attrs[key]!r} is not a number")
        raise AssertionError from None  # unreachable


def _vehicle_timing(reader: _RouteFile, name: str, attrs: dict[str, str], line: int
                    ) -> dict[str, float]:
    depart = attrs.get("depart")
    if depart is None:
        reader.fail(line, f"{name}: missing attribute 'depart'")
    if depart in ("triggered", "containerTriggered", "split", "begin", "now"):
        reader.fail(line, f"{name}: depart={depart!r} is not supported (give a time)")
    t = _number(reader, attrs, "depart", line, time=True)
    if t < 0:
        reader.fail(line, f"{name}: depart must be >= 0, got {t:g}")
    return {"first": t, "period": 1.0, "count": 1}


def _flow_timing(reader: _RouteFile, name: str, attrs: dict[str, str], line: int
                 ) -> dict[str, float]:
    begin = _number(reader, attrs, "begin", line, 0.0, time=True)
    given = [k for k in ("vehsPerHour", "period", "probability") if k in attrs]
    if len(given) > 1 or (not given and "number" not in attrs):
        reader.fail(line, f"{name}: give exactly one of vehsPerHour, period, probability (or "
                    "number alone)")
    number = int(_number(reader, attrs, "number", line, 0)) if "number" in attrs else None
    if number is not None and number < 0:
        reader.fail(line, f"{name}: number must be >= 0, got {number}")
    default_end = begin + FLOW_DEFAULT_END_S if number is None or not given else math.inf
    end = _number(reader, attrs, "end", line, default_end, time=True) if "end" in attrs \
        else default_end
    if end < begin or begin < 0:
        reader.fail(line, f"{name}: needs 0 <= begin <= end, got begin {begin:g}, end {end:g}")
    exp = _EXP.fullmatch(attrs.get("period", "").strip())
    if given == ["probability"] or exp:
        rate = float(exp.group(1)) if exp else _number(reader, attrs, "probability", line)
        if not (math.isfinite(rate) and rate >= 0) or (not exp and rate > 1):
            reader.fail(line, f"{name}: the probability (per second) must be in [0, 1], got "
                        f"{rate:g}")
        if end == math.inf:
            reader.fail(line, f"{name}: a random flow needs an end")
        return {"rate_begin": begin, "rate_end": end, "rate": rate}
    if not given:  # number alone: equally spaced over [begin, end)
        assert number is not None
        period = (end - begin) / number if number else 1.0
        count = number
    else:
        period = (3600.0 / _number(reader, attrs, "vehsPerHour", line) if given == ["vehsPerHour"]
                  else _number(reader, attrs, "period", line))
        if not (math.isfinite(period) and period > 0):
            reader.fail(line, f"{name}: {given[0]} must be positive")
        count = math.ceil((end - begin) / period - 1e-9) if end < math.inf else number or 0
        count = min(count, number) if number is not None else count
    if count > MAX_FLOW_VEHICLES:
        reader.fail(line, f"{name}: releases {count} vehicles, at most {MAX_FLOW_VEHICLES} are "
                    "allowed (check begin, end and the rate)")
    return {"first": begin, "period": period, "count": count}


#: vType attribute -> ``[vehicle]`` key of scenario.toml.
VTYPE_KEYS = {attribute: key for key, (attribute, *_) in VEHICLE_KEYS.items()}


def dominant_vehicle_type(releases: tuple[Release, ...], vtypes: dict[str, dict[str, str]]
                          ) -> tuple[dict[str, float], str]:
    """The ``[vehicle]`` values of the type most vehicles of ``releases`` use (empty: SUMO's
    default car) and one sentence for the scenario's README saying what was carried.

    Only a passenger car is carried (another ``vClass`` has other defaults than the copy of
    SUMO's default car the scenario inserts), and only the attributes of :data:`VTYPE_KEYS`
    (a car-following model other than Krauss is named in the sentence, not carried).
    """
    counts: dict[str, float] = {}
    for release in releases:
        counts[release.vtype] = counts.get(release.vtype, 0.0) + release.vehicles
    total = sum(counts.values())
    if not counts or total <= 0:
        return {}, "No vehicle type: SUMO's default car."
    name = max(sorted(counts), key=lambda k: counts[k])
    share = f"{counts[name]:.0f} of {total:.0f} vehicles"
    definition = vtypes.get(name)
    if definition is None:
        return {}, f"Vehicles: SUMO's default car ({share} use it)."
    vclass = definition.get("vClass", "passenger")
    if vclass != "passenger":
        return {}, (f"Vehicles: the most used type {name!r} ({share}) is a {vclass}; the "
                    "scenario inserts SUMO's default passenger car instead.")
    values: dict[str, float] = {}
    left_out = []
    for attribute, key in VTYPE_KEYS.items():
        if attribute not in definition:
            continue
        _, low, high, _ = VEHICLE_KEYS[key]
        try:
            value = float(definition[attribute])
        except ValueError:
            value = math.nan
        if low <= value <= high:
            values[key] = value
        else:
            left_out.append(f"{attribute}={definition[attribute]}")
    carried = ", ".join(f"{a}={definition[a]}" for a in VTYPE_KEYS
                        if a in definition and VTYPE_KEYS[a] in values)
    model = definition.get("carFollowModel", "Krauss")
    sentence = (f"Vehicles: the most used type {name!r} ({share}) as `[vehicle]`"
                + (f" ({carried})" if carried else " (SUMO's default values)") + "; every "
                "vehicle of the scenario is that car")
    if model != "Krauss":
        sentence += f" (its car-following model {model} is not carried: Krauss)"
    if left_out:
        sentence += ("; left at SUMO's defaults, out of the scenario's bounds: "
                     + ", ".join(left_out))
    return values, sentence + "."
