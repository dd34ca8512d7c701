"""Observed link counts: the CSV format, its reader and writer, and SUMO detector output.

CSV, one row per count, header ``link,begin,end,count``: a road link (edge) id of the
scenario, the count interval [begin, end) in s from the start of the demand horizon, and the
vehicles counted in it (non-negative). Count intervals need not equal demand intervals, need
not be contiguous and may overlap. :func:`counts_from_detectors` turns SUMO induction-loop
output (``<interval begin end id nVehContrib>``, one loop per lane) into that format, summing a
link's lanes.
"""

from __future__ import annotations

import csv
import io
import math
import xml.etree.ElementTree as ElementTree
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from transrl_sumo.errors import ScenarioError
from transrl_sumo.io import atomic_write_text
from transrl_sumo.scenario.model import Scenario

HEADER = ("link", "begin", "end", "count")


@dataclass(frozen=True)
class LinkCount:
    """Vehicles counted on ``link`` during [begin, end) s."""

    link: str
    begin: float
    end: float
    count: float


def read_counts(path: Path | str, scenario: Scenario) -> tuple[LinkCount, ...]:
    """Read a counts CSV, checking every row against ``scenario``.

    Raises:
        ScenarioError: naming the file and row, for a missing file, a wrong header, an unknown
            link, a non-number, a negative count, begin >= end or an interval outside
            [0, horizon + clearance].
    """
    path = Path(path)
    end_of_loading = scenario.timing.horizon + scenario.timing.clearance
    counts = []
    for line, row in csv_rows(path, HEADER, "counts"):
        link = row[0].strip()
        if link not in scenario.network.edges:
            raise ScenarioError(f"{path}:{line}", f"link {link!r} is not in scenario "
                                f"{scenario.name!r}")
        try:
            begin, end, count = (float(cell) for cell in row[1:])
        except ValueError:
            raise ScenarioError(f"{path}:{line}", f"begin, end and count must be numbers, got "
                                f"{row[1:]}") from None
        if not all(math.isfinite(v) for v in (begin, end, count)):
            raise ScenarioError(f"{path}:{line}", "begin, end and count must be finite")
        if count < 0:
            raise ScenarioError(f"{path}:{line}", f"count {count:g} is negative")
        if not 0 <= begin < end <= end_of_loading:
            raise ScenarioError(f"{path}:{line}", f"needs 0 <= begin < end <= {end_of_loading:g} s "
                                f"(horizon + clearance), got [{begin:g}, {end:g})")
        counts.append(LinkCount(link, begin, end, count))
    if not counts:
        raise ScenarioError(path, "no counts")
    return tuple(counts)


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


def counts_csv(counts: tuple[LinkCount, ...] | list[LinkCount]) -> str:
    """CSV text of ``counts`` (the format :func:`read_counts` reads)."""
    lines = [",".join(HEADER)]
    lines += [f"{c.link},{c.begin:g},{c.end:g},{c.count:.6g}" for c in counts]
    return "\n".join(lines) + "\n"


def write_counts(path: Path | str, counts: tuple[LinkCount, ...] | list[LinkCount]) -> None:
    """Write ``counts`` atomically."""
    atomic_write_text(path, counts_csv(counts))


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
