"""Routing policies and the parser of policy specifications."""

from __future__ import annotations

from transrl_sumo.errors import UsageError
from transrl_sumo.policies.assignment_policies import (
    SOLVED_POLICIES,
    AssignmentContext,
    DSOPolicy,
    OpenLoopPolicy,
    solved_policy,
    uses_physics_model,
    uses_so_solver,
)
from transrl_sumo.policies.base import RoutingPolicy
from transrl_sumo.policies.dp import DPPolicy
from transrl_sumo.policies.fixed import ConstantPolicy, constant_policy, shortest_path_policy
from transrl_sumo.scenario.model import Scenario


class UnknownPolicyError(UsageError):
    """A policy specification no parser of this layer understands."""


#: Policy specifications understood by :func:`make_policy`, with a one-line description.
POLICY_SPECS = {
    "shortest": "everyone on the free-flow shortest path",
    "constant:R1,R2,...": "fixed path ratios (';' separates controlled ODs)",
    "pre-dso": "system optimum on the (mismatched) CTM, mean demand, open loop",
    "dso": "system optimum on the CTM with the episode's realised demand (oracle)",
    "ue": "dynamic user equilibrium in SUMO, mean demand (no-control baseline)",
    "ue-ctm": "dynamic user equilibrium on the CTM, mean demand",
    "so-sumo": "system optimum in SUMO, mean demand (pre-DSO with a perfect model)",
    "dp": "two-route only: DP optimum of a point-queue model under the demand distribution, "
          "reading SUMO's true queue (reference)",
}


def make_policy(spec: str, scenario: Scenario,
                context: AssignmentContext | None = None) -> RoutingPolicy:
    """Build a policy from its specification (trained models are one layer up:
    :func:`transrl_sumo.rl.learned.policy_from_spec` accepts every spec, ``PATH/model.zip`` too).

    Raises:
        UsageError: for an unknown or malformed specification.
    """
    context = context or AssignmentContext()
    if spec == "shortest":
        return shortest_path_policy(scenario)
    if spec.startswith("constant:"):
        return constant_policy(scenario, spec.removeprefix("constant:"))
    if spec in SOLVED_POLICIES:
        return solved_policy(spec, scenario, context)
    if spec == "dso":
        return DSOPolicy(scenario, context)
    if spec == "dp":
        return DPPolicy(scenario)
    known = ", ".join(POLICY_SPECS)
    raise UnknownPolicyError(f"unknown policy {spec!r} (known: {known})")


__all__ = ["POLICY_SPECS", "SOLVED_POLICIES", "AssignmentContext", "ConstantPolicy", "DPPolicy",
           "DSOPolicy",
           "UnknownPolicyError",
           "OpenLoopPolicy", "solved_policy", "RoutingPolicy", "constant_policy", "make_policy",
           "shortest_path_policy", "uses_physics_model", "uses_so_solver"]
