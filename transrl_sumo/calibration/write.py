"""Writing the calibration: where (``--out`` or the scenario's default place) and what."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from transrl_sumo.calibration.estimate import LinkEstimate, MergeEstimate, MovementEstimate
from transrl_sumo.errors import UsageError
from transrl_sumo.scenario.calibration_file import render_calibration

HEADER = (
    "written by `transrl-sumo calibrate`: CTM parameters measured in SUMO on this network.",
    "Loaded with the scenario when it sits beside scenario.toml; a value given in scenario.toml",
    "wins, per field. Links: free_flow_speed = length / mean time on the link at light demand",
    "(junction delay included); no capacity (a junction's limit is in its movements, at the",
    "stop line). Movements: discharge at the stop line of a standing queue, veh/h over all",
    "lanes, when below what the link delivers alone (the junction binds). Merge weights: the",
    "supply of the merge's outgoing link one vehicle of a minor stream uses, fitted with the",
    "major stream saturated and the minor one fed at fixed rates.",
)


def check_out(out: Path | str, label: str = "--out") -> Path:
    """An output file path that can be written, checked before any simulation.

    Raises:
        UsageError: ``"<label> <path>: ..."`` if it is a directory, its directory does not
            exist or cannot be written.
    """
    path = Path(out)
    if path.is_dir():
        raise UsageError(f"{label} {path}: is a directory, not a file")
    parent = path.parent
    if not parent.is_dir():
        raise UsageError(f"{label} {path}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{label} {path}: directory {parent} is not writable")
    return path


def calibration_text(metadata: Mapping[str, Any], links: Mapping[str, LinkEstimate],
                     movements: Mapping[tuple[str, str], MovementEstimate],
                     merges: Mapping[tuple[str, str], MergeEstimate] | None = None) -> str:
    """calibration.toml's text: links in sorted order with their measured fields, the
    saturated movements with their per-seed values as comments, the merge weights written
    with their probe points, the others listed as comments at the end (lower bounds, not
    constraints; weights not written, with the reason)."""
    tables = {}
    floors: list[str] = []
    for link in sorted(links):
        estimate = links[link]
        values = {}
        if estimate.free_flow_speed is not None:
            values["free_flow_speed"] = estimate.free_flow_speed
        if estimate.measured_speed is not None:
            floors.append(f"  {link}: {estimate.measured_speed:g} m/s measured (mean time "
                          f"{estimate.travel_time:g} s), written {estimate.free_flow_speed:g}")
        tables[link] = values
    entries: list[tuple[str, str, float, str]] = []
    unsaturated: list[str] = []
    for (i, j) in sorted(movements):
        m = movements[(i, j)]
        seeds = ", ".join(f"{f:g}" for f in m.per_seed)
        if m.saturated and m.flow > 0:
            entries.append((i, j, m.flow, f"per seed: {seeds} veh/h"))
        else:
            reason = ("nothing passed" if m.saturated
                      else f"about what {i} delivers alone, {m.reference:g} veh/h")
            unsaturated.append(f"  {i} -> {j}: {m.flow:g} veh/h ({reason}; per seed {seeds})")
    weights: list[tuple[str, str, float, str]] = []
    unwritten: list[str] = []
    for (i, j), merge in sorted((merges or {}).items()):
        points = "; ".join(f"fed {rate:g}: {minor:g} + {major:g} major" for rate, minor, major
                           in merge.points)
        if merge.written:
            weights.append((i, j, merge.weight, f"merge into {merge.supply:g} veh/h: {points}"))
        else:
            fitted = "" if merge.weight is None else f"w {merge.weight:g}, "
            unwritten.append(f"  {i} -> {j}: {fitted}{merge.reason} ({points} veh/h)")
    footer: list[str] = []
    if unsaturated:
        footer += ["", "# movements not written (their discharge is a lower bound, not a",
                   "# constraint):", *(f"#{line}" for line in unsaturated)]
    if unwritten:
        footer += ["", "# merge weights not written:", *(f"#{line}" for line in unwritten)]
    if floors:
        footer += ["", "# free-flow speeds floored at 2 Q / kj (below it the diagram is "
                   "unusable; the", "# time is waiting at the junction):",
                   *(f"#{line}" for line in floors)]
    return render_calibration(metadata, tables, entries, header=HEADER,
                              weights=weights) + "\n".join(footer) + ("\n" if footer else "")
