"""Gymnasium ids (namespaced, string entry points; SUMO is imported only when an env is made)."""

from __future__ import annotations

import gymnasium as gym

ENTRY_POINT = "transrl_sumo.sumo.env:RoutingEnv"

#: id -> bundled scenario name
BUNDLED_IDS = {
    "transrl_sumo/TwoRoute-v0": "two-route",
    "transrl_sumo/Corridor-v0": "corridor",
    "transrl_sumo/Anaheim-v0": "anaheim",
}
#: generic id: ``gym.make("transrl_sumo/Routing-v0", scenario="path/to/dir")``
GENERIC_ID = "transrl_sumo/Routing-v0"


def register_envs() -> None:
    """Register the ids once (idempotent)."""
    for env_id, scenario in BUNDLED_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=ENTRY_POINT, kwargs={"scenario": scenario})
    if GENERIC_ID not in gym.registry:
        gym.register(id=GENERIC_ID, entry_point=ENTRY_POINT)
