"""The stored user-equilibrium baseline of a scenario: ``ue_baseline.json`` beside scenario.toml.

``transrl-sumo baseline NETWORK`` (:func:`transrl_sumo.assignment.solve_ue_baseline`) solves
a dynamic user equilibrium over every OD that follows a baseline (controlled ODs and the
uncontrolled ones without an explicit ``baseline`` in scenario.toml) and stores per OD and
demand interval the path ratios here. :func:`attach_ue_baseline` (called by the scenario
loader) gives those ODs :attr:`ODPair.baseline_by_interval`, so uncontrolled ODs follow the
equilibrium split of each interval wherever the static ``baseline`` was used.

Precedence: an explicit ``baseline`` of an OD in scenario.toml wins (the OD is then held at
it by the solve and is not in the file). Where it lives: beside scenario.toml if that
directory is writable, else (a bundled network in a read-only install) in the cache, kind
``ue_baselines``, keyed by the content of scenario.toml and the network sources.

Document (JSON)::

    {"format": 1, "scenario": <content digest of scenario.toml + sources when computed>,
     "settings": {...}, "gap": relative gap, "ttt": veh·s, "iterations": n,
     "best_iteration": i, "seconds": s, "intervals": K,
     "ods": {"<od id>": {"paths": <digest of its path set>, "ratios": [[r_0, ...], ...]}}}

A file that does not fit the scenario (not JSON, unknown OD, an OD missing, wrong interval
or path count, ratios negative or not summing to 1, an OD whose paths changed since it was
computed) is a one-line :class:`~transrl_sumo.errors.ScenarioError` naming the file. A file
computed for other contents of scenario.toml or the network (demand edited, say) still
loads, with one warning line.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from transrl_sumo.cache import cache_key, entry_path, file_digest, read_json, write_json
from transrl_sumo.errors import ScenarioError, UsageError
from transrl_sumo.io import atomic_write_text, writable_directory
from transrl_sumo.scenario.build import find_sources
from transrl_sumo.scenario.model import ODPair

log = logging.getLogger(__name__)

#: File name beside scenario.toml.
UE_BASELINE_FILE = "ue_baseline.json"
#: Version of the document; another one is refused.
FORMAT = 1
#: Cache kind of baselines of read-only scenarios.
CACHE_KIND = "ue_baselines"
#: Tolerance on the sum of one interval's ratios.
SUM_TOLERANCE = 1e-6


@dataclass(frozen=True)
class StoredBaseline:
    """What the file holds.

    Attributes:
        scenario: :func:`source_digest` of the scenario when it was computed.
        settings: the settings of the solve (model, iterations, seed, ...).
        gap: relative gap of the stored iterate (over the equilibrated ODs).
        ttt: its total travel time in the model, veh·s.
        iterations: loadings run; best_iteration: the stored one's index.
        seconds: wall time of the solve.
        intervals: demand intervals.
        ratios: per OD id, (intervals x paths) ratios.
        paths: per OD id, :func:`paths_digest` of its path set.
    """

    scenario: str
    settings: Mapping[str, Any]
    gap: float
    ttt: float
    iterations: int
    best_iteration: int
    seconds: float
    intervals: int
    ratios: Mapping[str, tuple[tuple[float, ...], ...]]
    paths: Mapping[str, str]

    def as_json(self) -> dict[str, Any]:
        return {"format": FORMAT, "scenario": self.scenario, "settings": dict(self.settings),
                "gap": self.gap, "ttt": self.ttt, "iterations": self.iterations,
                "best_iteration": self.best_iteration, "seconds": self.seconds,
                "intervals": self.intervals,
                "ods": {od: {"paths": self.paths[od], "ratios": [list(r) for r in ratios]}
                        for od, ratios in self.ratios.items()}}


def follows_ue_baseline(od: ODPair) -> bool:
    """Whether the UE baseline covers ``od``: every OD without an explicit ``baseline``."""
    return not od.baseline_explicit


def paths_digest(paths: tuple[tuple[str, ...], ...]) -> str:
    """SHA-256 (hex, 16 chars) of an OD's path set, to notice a changed path set."""
    return hashlib.sha256(json.dumps([list(p) for p in paths]).encode()).hexdigest()[:16]


def source_digest(scenario_file: Path) -> str:
    """Content digest of scenario.toml and the network sources beside it (names and
    SHA-256): the same as the fingerprint of the scenario without a baseline file."""
    files = (scenario_file, *find_sources(scenario_file.parent).files())
    return cache_key("scenario", {"files": [[p.name, file_digest(p)] for p in files]})


def _cache_key(scenario_file: Path) -> str:
    return cache_key(CACHE_KIND, {"scenario": source_digest(scenario_file)})


def write_ue_baseline(scenario_file: Path, stored: StoredBaseline) -> Path:
    """Store ``stored`` beside ``scenario_file`` (atomically), or in the cache if that
    directory cannot be written; return the path written."""
    text = json.dumps(stored.as_json(), indent=1) + "\n"
    try:
        writable_directory(scenario_file.parent, str(scenario_file.parent))
    except UsageError:
        return write_json(CACHE_KIND, _cache_key(scenario_file), stored.as_json())
    target = scenario_file.parent / UE_BASELINE_FILE
    atomic_write_text(target, text)
    return target


def attach_ue_baseline(scenario_file: Path, ods: tuple[ODPair, ...], intervals: int,
                       ) -> tuple[tuple[ODPair, ...], Path | None]:
    """``ods`` with the stored UE baseline's ratios (``baseline_by_interval``) on every OD
    that follows it, and the file they came from; ``ods`` unchanged and None without one.

    Raises:
        ScenarioError: naming the file, if it does not fit ``ods`` (module docstring).
    """
    beside = scenario_file.parent / UE_BASELINE_FILE
    if beside.exists():
        try:
            data = json.loads(beside.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise ScenarioError(beside, "not a readable JSON UE baseline ("
                                + " ".join(str(exc).split()) + ")") from None
        try:
            ratios = decode(data, ods, intervals)
        except (ValueError, KeyError, TypeError) as exc:
            raise ScenarioError(beside, f"{_problem(exc)}; recompute it with "
                                "`transrl-sumo baseline`") from None
        if data.get("scenario") != source_digest(scenario_file):
            log.warning("%s was computed for other contents of scenario.toml or the network "
                        "sources; recompute it with `transrl-sumo baseline`", beside)
        return _with_ratios(ods, ratios), beside
    key = _cache_key(scenario_file)
    ratios = read_json(CACHE_KIND, key, lambda data: decode(data, ods, intervals))
    if ratios is None:
        return ods, None
    return _with_ratios(ods, ratios), entry_path(CACHE_KIND, key)


def _problem(exc: Exception) -> str:
    """One line for a decoding error (a KeyError's message is the bare key)."""
    if isinstance(exc, KeyError):
        return f"missing key {exc.args[0]!r}"
    return " ".join(str(exc).split())


def _with_ratios(ods: tuple[ODPair, ...],
                 ratios: Mapping[str, tuple[tuple[float, ...], ...]]) -> tuple[ODPair, ...]:
    return tuple(replace(od, baseline_by_interval=ratios[od.id]) if od.id in ratios else od
                 for od in ods)


def decode(data: Any, ods: tuple[ODPair, ...], intervals: int,
           ) -> dict[str, tuple[tuple[float, ...], ...]]:
    """Per OD id following the baseline, its (intervals x paths) ratios from the document.

    Raises:
        ValueError, KeyError, TypeError: with the problem, if the document does not fit.
    """
    if not isinstance(data, dict):
        raise ValueError("not a JSON object")
    if data.get("format") != FORMAT:
        raise ValueError(f"format {data.get('format')!r}, expected {FORMAT}")
    entries = data["ods"]
    if not isinstance(entries, dict):
        raise ValueError("'ods' must be an object of OD ids")
    by_id = {od.id: od for od in ods}
    for od_id in entries:
        if od_id not in by_id:
            raise ValueError(f"od {od_id!r} is not in scenario.toml")
    ratios = {}
    for od in ods:
        if not follows_ue_baseline(od):
            continue  # an explicit baseline wins
        if od.id not in entries:
            raise ValueError(f"od {od.id!r} (without an explicit baseline) is missing")
        ratios[od.id] = _od_ratios(od, entries[od.id], intervals)
    return ratios


def _od_ratios(od: ODPair, entry: Any, intervals: int) -> tuple[tuple[float, ...], ...]:
    where = f"od {od.id!r}"
    if not isinstance(entry, dict):
        raise ValueError(f"{where}: must be an object with 'paths' and 'ratios'")
    if entry["paths"] != paths_digest(od.paths):
        raise ValueError(f"{where}: its paths changed since the baseline was computed")
    rows = entry["ratios"]
    if not isinstance(rows, list) or len(rows) != intervals:
        count = len(rows) if isinstance(rows, list) else "no list of"
        raise ValueError(f"{where}: {count} intervals of ratios, timing.intervals is "
                         f"{intervals}")
    result = []
    for k, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != od.n_paths:
            count = len(row) if isinstance(row, list) else "no list of"
            raise ValueError(f"{where}: interval {k}: {count} ratios for {od.n_paths} paths")
        if not all(isinstance(r, int | float) and not isinstance(r, bool) and math.isfinite(r)
                   and r >= 0 for r in row):
            raise ValueError(f"{where}: interval {k}: ratios must be finite numbers >= 0, "
                             f"got {row}")
        if abs(sum(row) - 1.0) > SUM_TOLERANCE:
            raise ValueError(f"{where}: interval {k}: ratios sum to {sum(row):.9g}, not 1")
        result.append(tuple(float(r) for r in row))
    return tuple(result)
