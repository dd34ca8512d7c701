"""Routing policies and the parser of policy specifications (``shortest``, ``constant:...``)."""

from __future__ import annotations

from transrl_sumo.errors import UsageError
from transrl_sumo.policies.base import RoutingPolicy
from transrl_sumo.policies.fixed import ConstantPolicy, constant_policy, shortest_path_policy
from transrl_sumo.scenario.model import Scenario

#: Policy specifications understood by :func:`make_policy`, with a one-line description.
POLICY_SPECS = {
    "shortest": "everyone on the free-flow shortest path",
    "constant:R1,R2,...": "fixed path ratios (';' separates controlled ODs)",
}


def make_policy(spec: str, scenario: Scenario) -> RoutingPolicy:
    """Build a policy from its specification.

    Raises:
        UsageError: for an unknown or malformed specification.
    """
    if spec == "shortest":
        return shortest_path_policy(scenario)
    if spec.startswith("constant:"):
        return constant_policy(scenario, spec.removeprefix("constant:"))
    known = ", ".join(POLICY_SPECS)
    raise UsageError(f"unknown policy {spec!r} (known: {known})")


__all__ = ["POLICY_SPECS", "ConstantPolicy", "RoutingPolicy", "constant_policy", "make_policy",
           "shortest_path_policy"]
