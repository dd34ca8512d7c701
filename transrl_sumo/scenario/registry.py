"""Bundled scenarios and the resolution of "a bundled name or a path to a scenario directory".

Bundled scenarios are looked up in ``$TRANSRL_SUMO_NETWORKS`` if set, else in the ``networks/``
folder shipped inside the installed package (``transrl_sumo/networks``), else in the
``networks/`` folder of a source checkout. A scenario there whose ``scenario.toml`` cannot be
read is left out of the list with one warning line; resolving it by name gives its
:class:`~transrl_sumo.errors.ScenarioError`.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

from transrl_sumo.errors import ScenarioError, UsageError
from transrl_sumo.scenario.load import SCENARIO_FILE, load_scenario, read_scenario_toml
from transrl_sumo.scenario.model import Scenario

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BundledNetwork:
    name: str
    description: str
    directory: Path


def networks_root() -> Path:
    """Folder that holds the bundled scenario directories."""
    if "TRANSRL_SUMO_NETWORKS" in os.environ:
        return Path(os.environ["TRANSRL_SUMO_NETWORKS"])
    package_copy = Path(__file__).resolve().parents[1] / "networks"
    if package_copy.is_dir():
        return package_copy
    return Path(__file__).resolve().parents[2] / "networks"


def _scenario_directories() -> list[Path]:
    """Sub-directories of :func:`networks_root` holding a scenario.toml, sorted by name."""
    root = networks_root()
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if (p / SCENARIO_FILE).is_file())


def _describe(directory: Path) -> BundledNetwork:
    """The listing entry of one scenario directory.

    Raises:
        ScenarioError: if its scenario.toml is not readable TOML.
    """
    file = directory / SCENARIO_FILE
    data = read_scenario_toml(file)
    return BundledNetwork(name=directory.name, description=str(data.get("description", "")),
                          directory=directory)


def bundled_networks() -> tuple[BundledNetwork, ...]:
    """All bundled scenarios, sorted by name, with the one-line description of each.

    A scenario whose scenario.toml cannot be read is skipped with one warning line naming it.
    """
    found = []
    for directory in _scenario_directories():
        try:
            found.append(_describe(directory))
        except ScenarioError as exc:
            log.warning("skipping bundled network %r: %s", directory.name, exc)
    return tuple(found)


def scenario_directory(name_or_path: str | Path) -> Path:
    """Directory of a bundled scenario name, or the given path if it is a directory.

    Raises:
        UsageError: if it is neither a bundled name nor an existing directory.
    """
    path = Path(name_or_path)
    if path.is_dir():
        return path
    directories = _scenario_directories()
    for directory in directories:
        if directory.name == str(name_or_path):
            return directory
    names = ", ".join(d.name for d in directories) or "none found"
    raise UsageError(f"unknown network {str(name_or_path)!r}: not a directory and not a bundled "
                     f"network (bundled: {names})")


def resolve_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario given a bundled name or a path to a scenario directory."""
    return load_scenario(scenario_directory(name_or_path))
