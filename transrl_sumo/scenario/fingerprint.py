"""A content hash of a scenario directory (its scenario.toml and network sources)."""

from __future__ import annotations

import hashlib

from transrl_sumo.scenario.build import find_sources
from transrl_sumo.scenario.load import SCENARIO_FILE
from transrl_sumo.scenario.model import Scenario


def scenario_fingerprint(scenario: Scenario) -> str:
    """SHA-256 (hex, 24 chars) of scenario.toml and the node/edge/connection files."""
    digest = hashlib.sha256()
    digest.update((scenario.directory / SCENARIO_FILE).read_bytes())
    for path in find_sources(scenario.directory).files():
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:24]
