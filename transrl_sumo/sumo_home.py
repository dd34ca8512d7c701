"""Locate the SUMO installation that ships with the PyPI ``eclipse-sumo`` wheel.

Importing ``sumo`` sets ``SUMO_HOME`` and ``PROJ_DATA`` (netconvert warns about proj.db without
it). Import is deferred to call time so that importing :mod:`transrl_sumo` never fails just
because SUMO is missing.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from transrl_sumo.errors import SimulationError


def sumo_home() -> Path:
    """The SUMO installation directory (from the ``eclipse-sumo`` package, else ``$SUMO_HOME``)."""
    try:
        import sumo  # noqa: F401  (sets SUMO_HOME and PROJ_DATA)

        home = sumo.SUMO_HOME
    except ImportError:
        home = os.environ.get("SUMO_HOME")
    if not home:
        raise SimulationError("SUMO not found: install eclipse-sumo or set SUMO_HOME")
    os.environ.setdefault("SUMO_HOME", str(home))
    return Path(home)


def sumo_binary(name: str) -> str:
    """Full path of a SUMO executable such as ``sumo``, ``sumo-gui`` or ``netconvert``."""
    candidate = sumo_home() / "bin" / name
    if candidate.exists():
        return str(candidate)
    found = shutil.which(name)
    if found is None:
        raise SimulationError(f"SUMO executable {name!r} not found under {sumo_home()}")
    return found
