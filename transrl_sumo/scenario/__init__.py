"""Scenario model, ``scenario.toml`` loading and validation, network build and path sets."""

from transrl_sumo.scenario.load import load_scenario
from transrl_sumo.scenario.model import (
    Edge,
    Incident,
    LinkModelParams,
    ODPair,
    RoadNetwork,
    Scenario,
    Timing,
)
from transrl_sumo.scenario.registry import bundled_networks, resolve_scenario, scenario_directory

__all__ = [
    "Edge", "Incident", "LinkModelParams", "ODPair", "RoadNetwork", "Scenario", "Timing",
    "bundled_networks", "load_scenario", "resolve_scenario", "scenario_directory",
]
