"""Bundled scenarios and the resolution of "a bundled name or a path to a scenario directory".

Bundled scenarios are looked up in ``$TRANSRL_SUMO_NETWORKS`` if set, else in the ``networks/``
folder shipped inside the installed package (``transrl_sumo/networks``), else in the
``networks/`` folder of a source checkout.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

from transrl_sumo.errors import UsageError
from transrl_sumo.scenario.load import SCENARIO_FILE, load_scenario
from transrl_sumo.scenario.model import Scenario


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


def bundled_networks() -> tuple[BundledNetwork, ...]:
    """All bundled scenarios, sorted by name, with the one-line description of each."""
    root = networks_root()
    found = []
    for directory in sorted(p for p in root.iterdir() if (p / SCENARIO_FILE).is_file()) \
            if root.is_dir() else ():
        with open(directory / SCENARIO_FILE, "rb") as handle:
            data = tomllib.load(handle)
        found.append(BundledNetwork(name=directory.name,
                                    description=str(data.get("description", "")),
                                    directory=directory))
    return tuple(found)


def scenario_directory(name_or_path: str | Path) -> Path:
    """Directory of a bundled scenario name, or the given path if it is a directory.

    Raises:
        UsageError: if it is neither a bundled name nor an existing directory.
    """
    path = Path(name_or_path)
    if path.is_dir():
        return path
    for network in bundled_networks():
        if network.name == str(name_or_path):
            return network.directory
    names = ", ".join(n.name for n in bundled_networks()) or "none found"
    raise UsageError(f"unknown network {str(name_or_path)!r}: not a directory and not a bundled "
                     f"network (bundled: {names})")


def resolve_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario given a bundled name or a path to a scenario directory."""
    return load_scenario(scenario_directory(name_or_path))
