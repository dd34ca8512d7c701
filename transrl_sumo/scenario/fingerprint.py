"""A content hash of a scenario directory (its scenario.toml and network sources)."""

from __future__ import annotations

from transrl_sumo.cache import cache_key, file_digest
from transrl_sumo.scenario.build import find_sources
from transrl_sumo.scenario.load import SCENARIO_FILE
from transrl_sumo.scenario.model import Scenario


def scenario_fingerprint(scenario: Scenario) -> str:
    """Hash (hex, 32 chars) of the content of scenario.toml and the node/edge/connection files.

    Made with :func:`transrl_sumo.cache.cache_key`, for the keys of cached results that depend
    on the scenario (solutions, UE episodes). File names count too, contents by SHA-256.
    """
    files = (scenario.directory / SCENARIO_FILE, *find_sources(scenario.directory).files())
    return cache_key("scenario", {"files": [[p.name, file_digest(p)] for p in files]})
