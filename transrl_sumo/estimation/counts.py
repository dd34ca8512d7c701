"""Observed link counts and speeds: the CSV formats, their readers and writers, and SUMO output.

Counts CSV, one row per count, header ``link,begin,end,count``: a road link (edge) id of the
scenario, the count interval [begin, end) in s from the start of the demand horizon, and the
vehicles counted in it (non-negative). Count intervals need not equal demand intervals, need
not be contiguous and may overlap. :func:`counts_from_detectors` turns SUMO induction-loop
output (``<interval begin end id nVehContrib>``, one loop per lane) into that format, summing a
link's lanes.

Speeds CSV, header ``link,begin,end,speed``: the space-mean speed on the link during [begin,
end), m/s (> 0): the distance its vehicles travelled on it divided by the time they spent on it,
which is what SUMO's edge data reports (:func:`speeds_from_edgedata`, micro and meso alike:
``--edgedata-output`` or a ``<edgeData>`` mean-data definition with a period).
"""

from __future__ import annotations

import csv
import io
import math
import xml.etree.ElementTree as ElementTree
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from transrl_sumo.errors import ScenarioError
from transrl_sumo.io import atomic_write_text
from transrl_sumo.scenario.model import Scenario

HEADER = ("link", "begin", "end", "count")
SPEED_HEADER = ("link", "begin", "end", "speed")


@dataclass(frozen=True)
class LinkCount:
    """Vehicles counted on ``link`` during [begin, end) s."""

    link: str
    begin: float
    end: float
    count: float


@dataclass(frozen=True)
class LinkSpeed:
    """Space-mean speed on ``link`` during [begin, end) s, m/s."""

    link: str
    begin: float
    end: float
    speed: float


def read_counts(path: Path | str, scenario: Scenario) -> tuple[LinkCount, ...]:
    """Read a counts CSV, checking every row against ``scenario``.

    Raises:
        ScenarioError: naming the file and row, for a missing file, a wrong header, an unknown
            link, a non-number, a negative count, begin >= end or an interval outside
            [0, horizon + clearance].
    """
    return tuple(LinkCount(*row) for row in _observations(Path(path), scenario, HEADER,
                                                          "counts", positive=False))


def read_speeds(path: Path | str, scenario: Scenario) -> tuple[LinkSpeed, ...]:
    """Read a speeds CSV (module docstring), checked as :func:`read_counts` checks counts; a
    speed must be > 0."""
    return tuple(LinkSpeed(*row) for row in _observations(Path(path), scenario, SPEED_HEADER,
                                                          "speeds", positive=True))


def _observations(path: Path, scenario: Scenario, header: tuple[str, ...], what: str,
                  positive: bool) -> list[tuple[str, float, float, float]]:
    """(link, begin, end, value) of every row of a counts or speeds CSV (``header``), checked."""
    end_of_loading = scenario.timing.horizon + scenario.timing.clearance
    name = header[3]
    rows = []
    for line, row in csv_rows(path, header, what):
        link = row[0].strip()
        if link not in scenario.network.edges:
            raise ScenarioError(f"{path}:{line}", f"link {link!r} is not in scenario "
                                f"{scenario.name!r}")
        try:
            begin, end, value = (float(cell) for cell in row[1:])
        except ValueError:
            raise ScenarioError(f"{path}:{line}", f"begin, end and {name} must be numbers, got "
                                f"{row[1:]}") from None
        if not all(math.isfinite(v) for v in (begin, end, value)):
            raise ScenarioError(f"{path}:{line}", f"begin, end and {name} must be finite")
        if value < 0:
            raise ScenarioError(f"{path}:{line}", f"{name} {value:g} is negative")
        if positive and value == 0:
            raise ScenarioError(f"{path}:{line}", f"{name} must be > 0, got 0")
        if not 0 <= begin < end <= end_of_loading:
            raise ScenarioError(f"{path}:{line}", f"needs 0 <= begin < end <= {end_of_loading:g} s "
                                f"(horizon + clearance), got [{begin:g}, {end:g})")
        rows.append((link, begin, end, value))
    if not rows:
        raise ScenarioError(path, f"no {what}")
    return rows


def csv_rows(path: Path, header: tuple[str, ...], what: str) -> Iterator[tuple[int, list[str]]]:
    """(line number, cells) of every non-blank data row of a CSV whose first line is ``header``.

    Raises:
        ScenarioError: naming the file (and line): unreadable, another header, a row with
            another number of columns.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(path, f"cannot read the {what} ({exc.strerror or exc})") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or tuple(cell.strip() for cell in rows[0]) != header:
        raise ScenarioError(path, f"the first line must be the header {','.join(header)}")
    for line, row in enumerate(rows[1:], start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        if len(row) != len(header):
            raise ScenarioError(f"{path}:{line}", f"expected {len(header)} columns "
                                f"({','.join(header)}), got {len(row)}")
        yield line, row


def counts_csv(counts: Sequence[LinkCount]) -> str:
    """CSV text of ``counts`` (the format :func:`read_counts` reads)."""
    return _observations_csv(HEADER, [(c.link, c.begin, c.end, c.count) for c in counts])


def write_counts(path: Path | str, counts: Sequence[LinkCount]) -> None:
    """Write ``counts`` atomically."""
    atomic_write_text(path, counts_csv(counts))


def speeds_csv(speeds: Sequence[LinkSpeed]) -> str:
    """CSV text of ``speeds`` (the format :func:`read_speeds` reads)."""
    return _observations_csv(SPEED_HEADER, [(v.link, v.begin, v.end, v.speed) for v in speeds])


def write_speeds(path: Path | str, speeds: Sequence[LinkSpeed]) -> None:
    """Write ``speeds`` atomically."""
    atomic_write_text(path, speeds_csv(speeds))


def _observations_csv(header: tuple[str, ...],
                      rows: list[tuple[str, float, float, float]]) -> str:
    lines = [",".join(header)] + [f"{link},{begin:g},{end:g},{value:.6g}"
                                  for link, begin, end, value in rows]
    return "\n".join(lines) + "\n"


def speeds_from_edgedata(output: Path | str, scenario: Scenario) -> tuple[LinkSpeed, ...]:
    """Link speeds from SUMO edge data (``<interval begin end><edge id speed sampledSeconds>``):
    every edge of the scenario with vehicles on it in the interval (``sampledSeconds`` > 0 and a
    ``speed``), other edges skipped; begin and end are taken as s from the demand horizon's
    start (SUMO's simulation time, which starts at 0 in every scenario here).

    Raises:
        ScenarioError: if the file cannot be parsed, or no edge of the scenario has a speed.
    """
    output = Path(output)
    try:
        root = ElementTree.parse(output).getroot()
    except (OSError, ElementTree.ParseError) as exc:
        raise ScenarioError(output, f"not readable edge data ({exc})") from None
    speeds = []
    for interval in root.iter("interval"):
        begin, end = float(interval.get("begin", "nan")), float(interval.get("end", "nan"))
        for edge in interval.iter("edge"):
            link, speed = edge.get("id", ""), edge.get("speed")
            if (link in scenario.network.edges and speed is not None
                    and float(edge.get("sampledSeconds", "0")) > 0 and float(speed) > 0):
                speeds.append(LinkSpeed(link, begin, end, float(speed)))
    if not speeds:
        raise ScenarioError(output, f"no edge of scenario {scenario.name!r} has a speed in it "
                            "(edge data of another network, or no vehicles)")
    return tuple(sorted(speeds, key=lambda v: (v.link, v.begin, v.end)))


def counts_from_detectors(output: Path | str, lane_of_detector: dict[str, str],
                          scenario: Scenario) -> tuple[LinkCount, ...]:
    """Link counts from SUMO induction-loop output: per interval element, ``nVehContrib`` of
    detector ``id`` on lane ``lane_of_detector[id]`` (lane ids are ``EDGE_INDEX``), summed over
    a link's lanes per (begin, end). Detectors on lanes of links outside the scenario are
    skipped.

    Raises:
        ScenarioError: if the file cannot be parsed, a detector has no lane or no loop lies on
            a link of the scenario.
    """
    output = Path(output)
    try:
        root = ElementTree.parse(output).getroot()
    except (OSError, ElementTree.ParseError) as exc:
        raise ScenarioError(output, f"not readable detector output ({exc})") from None
    totals: dict[tuple[str, float, float], float] = {}
    for element in root.iter("interval"):
        detector = element.get("id", "")
        if detector not in lane_of_detector:
            raise ScenarioError(output, f"detector {detector!r} has no lane in the mapping")
        link = lane_of_detector[detector].rsplit("_", 1)[0]
        if link not in scenario.network.edges:
            continue
        key = (link, float(element.get("begin", "nan")), float(element.get("end", "nan")))
        totals[key] = totals.get(key, 0.0) + float(element.get("nVehContrib", "0"))
    if not totals:
        raise ScenarioError(output, f"no loop lies on a link of scenario {scenario.name!r} "
                            "(nothing to count)")
    return tuple(LinkCount(link, begin, end, count)
                 for (link, begin, end), count in sorted(totals.items()))


def detector_lanes(additional: Path | str) -> dict[str, str]:
    """Detector id -> lane id of every ``inductionLoop`` (E1) in a SUMO additional file.

    Raises:
        ScenarioError: if the file cannot be parsed.
    """
    additional = Path(additional)
    try:
        root = ElementTree.parse(additional).getroot()
    except (OSError, ElementTree.ParseError) as exc:
        raise ScenarioError(additional, f"not a readable additional file ({exc})") from None
    return {e.get("id", ""): e.get("lane", "") for e in root.iter("inductionLoop")}
