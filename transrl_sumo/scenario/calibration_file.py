"""``calibration.toml``: CTM parameters measured in SUMO (``transrl-sumo calibrate``).

Schema (units and bounds as in scenario.toml)::

    [calibration]             # metadata, informative only (deterministic: no date)
    network = "two-route"
    sumo = "1.28.0"
    ...
    [links."e_r1b"]           # like scenario.toml's [links.ID]: capacity (veh/h/lane),
    capacity = 1780.0         # jam_density (veh/km/lane), free_flow_speed (m/s),
    free_flow_speed = 25.2    # discharge_capacity (veh/h/lane)

    [[movements]]             # turn capacities, veh/h over all lanes of the movement,
    from = "e_r1a"            # and merge weights, parsed by scenario.load.read_movement_tables
    to = "e_r1b"
    capacity = 1780.0

    [[movements]]             # a merge weight alone: each vehicle of 7_6 uses 1.5 vehicles
    from = "7_6"              # of 6_8's supply
    to = "6_8"
    weight = 1.5

**Where it is found** (:func:`find_calibration`, used by :func:`apply_calibration`, which the
scenario loader calls): ``calibration.toml`` beside ``scenario.toml``; else, for a scenario
whose directory cannot be written (a bundled network in a read-only install), the cache entry
``<cache root>/calibrations/<key>/calibration.toml`` (:mod:`transrl_sumo.cache`), ``<key>``
hashing the network sources (as the network build does) and the ``[simulation]`` settings:
what the measurements depend on. ``calibrate`` writes to the first of these places that it can
write (:func:`default_location`); a file written anywhere else (``--out``) is not loaded.

**Precedence**, per field: a value given in scenario.toml (``[links.ID]`` field, or a
``[[movements]]`` pair's capacity or weight) wins over calibration.toml's. The file found
enters the scenario's fingerprint (:attr:`Scenario.calibration_file`), so every
model-dependent cache key follows it; without one the keys are what they were.

A file that does not parse or fit the network is a one-line
:class:`~transrl_sumo.errors.ScenarioError` naming it (``calibrate`` does not read it: it loads
the scenario without it and replaces it); a file measured for another network or other
``[simulation]`` settings loads, with one warning line.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from transrl_sumo.cache import cache_key, cache_root
from transrl_sumo.errors import ScenarioError, UsageError
from transrl_sumo.io import atomic_write_text, writable_directory
from transrl_sumo.scenario.build import NetworkSources, sources_hash
from transrl_sumo.scenario.load import (
    _Reader,
    read_link_tables,
    read_movement_tables,
    read_scenario_toml,
)
from transrl_sumo.scenario.model import LinkModelParams, RoadNetwork, SimulationSettings

log = logging.getLogger(__name__)

#: File name beside scenario.toml.
CALIBRATION_FILE = "calibration.toml"
#: Cache kind of calibrations of read-only scenarios.
CACHE_KIND = "calibrations"
_TOP_KEYS = {"calibration", "links", "movements"}


@dataclass(frozen=True)
class Calibration:
    """The content of a calibration file.

    Attributes:
        file: where it was read.
        links: per link, the calibrated parameters (None: not calibrated).
        movements: (from, to) -> capacity, veh/h.
        weights: (from, to) -> merge weight.
        metadata: the ``[calibration]`` table.
    """

    file: Path
    links: Mapping[str, LinkModelParams]
    movements: Mapping[tuple[str, str], float]
    weights: Mapping[tuple[str, str], float]
    metadata: Mapping[str, Any]


def measurement_key(sources: NetworkSources, simulation: SimulationSettings) -> str:
    """What a calibration depends on: the built network and the simulation settings."""
    return cache_key(CACHE_KIND, {"network": sources_hash(sources),
                                  "simulation": asdict(simulation)})


def cache_location(sources: NetworkSources, simulation: SimulationSettings) -> Path:
    """The cache entry of a read-only scenario's calibration (module docstring)."""
    return cache_root() / CACHE_KIND / measurement_key(sources, simulation) / CALIBRATION_FILE


def default_location(directory: Path, sources: NetworkSources,
                     simulation: SimulationSettings) -> Path:
    """Where ``calibrate`` writes without ``--out``: beside scenario.toml if that directory
    can be written, else the cache entry."""
    try:
        writable_directory(directory, str(directory))
    except UsageError:
        return cache_location(sources, simulation)
    return directory / CALIBRATION_FILE


def find_calibration(directory: Path, sources: NetworkSources,
                     simulation: SimulationSettings) -> Path | None:
    """The calibration file the loader uses (module docstring), None if there is none."""
    beside = directory / CALIBRATION_FILE
    if beside.exists():
        return beside
    cached = cache_location(sources, simulation)
    return cached if cached.is_file() else None


def read_calibration(file: Path, network: RoadNetwork) -> Calibration:
    """Parse and check a calibration file against ``network``.

    Raises:
        ScenarioError: naming the file and the key (invalid TOML, unknown key or edge, a
            number out of its bound, a bad movement).
    """
    top = _Reader(file, read_scenario_toml(file), "", _TOP_KEYS)
    metadata = top.raw("calibration", {})
    if not isinstance(metadata, dict):
        top.fail("calibration must be a table of metadata")
    links = read_link_tables(file, top, network)
    movements, weights = read_movement_tables(file, top.raw("movements", []), network)
    return Calibration(file=file, links=links, movements=movements, weights=weights,
                       metadata=metadata)


def merge_links(explicit: Mapping[str, LinkModelParams], calibrated: Mapping[str, LinkModelParams],
                file: Path) -> dict[str, LinkModelParams]:
    """Per link and field, the explicit (scenario.toml) value if given, else the calibrated.

    Raises:
        ScenarioError: naming ``file`` (calibration.toml), if a merged link's
            discharge_capacity exceeds its capacity.
    """
    merged = dict(explicit)
    for link, params in calibrated.items():
        own = explicit.get(link, LinkModelParams())
        values = {f.name: getattr(own, f.name) if getattr(own, f.name) is not None
                  else getattr(params, f.name) for f in fields(LinkModelParams)}
        merged[link] = LinkModelParams(**values)
        drop, cap = merged[link].discharge_capacity, merged[link].capacity
        if drop is not None and cap is not None and drop > cap:
            raise ScenarioError(file, f"links.{link}: capacity {cap:g} is below the "
                                f"discharge_capacity {drop:g} (scenario.toml and this file "
                                "together); give both in one file")
    return merged


def merge_movements(explicit: Mapping[tuple[str, str], float],
                    calibrated: Mapping[tuple[str, str], float]) -> dict[tuple[str, str], float]:
    """Calibrated turn capacities (or merge weights), replaced by the explicit ones where
    given."""
    return {**calibrated, **explicit}


def apply_calibration(directory: Path, sources: NetworkSources, simulation: SimulationSettings,
                      network: RoadNetwork, link_params: Mapping[str, LinkModelParams],
                      movement_params: Mapping[tuple[str, str], float],
                      movement_weights: Mapping[tuple[str, str], float],
                      ) -> tuple[dict[str, LinkModelParams], dict[tuple[str, str], float],
                                 dict[tuple[str, str], float], Path | None]:
    """The scenario loader's hook: ``(link_params, movement_params, movement_weights, file)``
    with the scenario's calibration merged in (explicit values win), or unchanged and None
    without one. Warns once when the file was measured for another network or simulation."""
    file = find_calibration(directory, sources, simulation)
    if file is None:
        return dict(link_params), dict(movement_params), dict(movement_weights), None
    calibration = read_calibration(file, network)
    measured = calibration.metadata.get("measured_for")
    if measured is not None and measured != measurement_key(sources, simulation):
        log.warning("%s was measured for another network or [simulation] settings; "
                    "recompute it with `transrl-sumo calibrate`", file)
    return (merge_links(link_params, calibration.links, file),
            merge_movements(movement_params, calibration.movements),
            merge_movements(movement_weights, calibration.weights), file)


# --------------------------------------------------------------------------- writing


def _string(text: str) -> str:
    """A TOML basic string (JSON's escapes are TOML's)."""
    return json.dumps(text, ensure_ascii=False)


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write {value!r} to TOML")
        return repr(value)
    if isinstance(value, str):
        return _string(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def render_calibration(metadata: Mapping[str, Any], links: Mapping[str, Mapping[str, float]],
                       movements: Sequence[tuple[str, str, float, str]],
                       header: Sequence[str] = (),
                       weights: Sequence[tuple[str, str, float, str]] = ()) -> str:
    """The text of a calibration file: ``header`` comment lines, ``[calibration]``,
    ``[links."ID"]`` tables (in the given order, fields sorted) and ``[[movements]]`` entries
    (from, to, capacity veh/h, a comment or ""), and ``weights`` (from, to, merge weight, a
    comment or ""), into the same entry where a movement has both. Deterministic for the
    same input."""
    lines = [f"# {line}" if line else "#" for line in header]
    lines += ["", "[calibration]"]
    lines += [f"{key} = {_value(value)}" for key, value in metadata.items()]
    for link, values in links.items():
        if not values:
            continue
        lines += ["", f"[links.{_string(link)}]"]
        lines += [f"{key} = {_value(float(values[key]))}" for key in sorted(values)]
    entries: dict[tuple[str, str], tuple[dict[str, float], list[str]]] = {}
    for source, target, capacity, comment in movements:
        entries[(source, target)] = ({"capacity": float(capacity)}, [comment] if comment else [])
    for source, target, weight, comment in weights:
        values, comments = entries.setdefault((source, target), ({}, []))
        values["weight"] = float(weight)
        comments += [comment] if comment else []
    for (source, target), (values, comments) in entries.items():
        lines += ["", "[[movements]]" + (f"  # {'; '.join(comments)}" if comments else ""),
                  f"from = {_string(source)}", f"to = {_string(target)}"]
        lines += [f"{key} = {_value(value)}" for key, value in values.items()]
    return "\n".join(lines) + "\n"


def write_calibration(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (a reader sees the old or the new file)."""
    atomic_write_text(path, text)
    return path

