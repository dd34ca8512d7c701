"""A trained SB3 model (TransRL, SAC or PPO) used as a routing policy, and the parser of every
policy specification (the model-free ones of :mod:`transrl_sumo.policies` plus ``PATH/model.zip``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from transrl_sumo.actions import ActionMap
from transrl_sumo.errors import UsageError
from transrl_sumo.policies import (
    POLICY_SPECS,
    SOLVED_POLICIES,
    AssignmentContext,
    RoutingPolicy,
    UnknownPolicyError,
    make_policy,
)
from transrl_sumo.rl.baselines import ALGORITHMS
from transrl_sumo.scenario.model import Scenario

#: Every policy specification :func:`policy_from_spec` understands.
ALL_POLICY_SPECS = {**POLICY_SPECS, "PATH/model.zip": "a model trained by `transrl-sumo train`"}


def policy_from_spec(spec: str, scenario: Scenario,
                     context: AssignmentContext | None = None) -> RoutingPolicy:
    """Any policy: ``PATH/model.zip`` (a trained model) or a spec of :func:`make_policy`.

    Raises:
        UsageError: for an unknown or malformed specification, or an unusable model file.
    """
    if spec.endswith(".zip"):
        return LearnedPolicy(spec, scenario)
    try:
        return make_policy(spec, scenario, context)
    except UnknownPolicyError:
        raise UsageError(f"unknown policy {spec!r} (known: {', '.join(ALL_POLICY_SPECS)})") \
            from None


def read_model_config(config_file: Path) -> tuple[dict[str, Any], str]:
    """The ``config.json`` written by ``transrl-sumo train`` and the algorithm it names.

    Raises:
        UsageError: (one line) if the file cannot be read, is not JSON, or names no known
            algorithm under ``train.algo``.
    """
    try:
        config = json.loads(config_file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{config_file}: cannot read it ({exc})") from None
    except json.JSONDecodeError as exc:
        raise UsageError(f"{config_file}: not valid JSON (line {exc.lineno}, column "
                         f"{exc.colno}: {exc.msg}); it should be the config.json written by "
                         "`transrl-sumo train`") from None
    train = config.get("train") if isinstance(config, dict) else None
    algo = train.get("algo") if isinstance(train, dict) else None
    if algo not in ALGORITHMS:
        raise UsageError(f"{config_file}: train.algo must be one of {', '.join(ALGORITHMS)}, "
                         f"got {algo!r}")
    return config, algo


def check_policy_spec(spec: str, scenario: Scenario) -> None:
    """Validate a policy specification without solving or simulating anything: names are known,
    ``constant:`` ratios parse and fit the scenario, a model file exists, its ``config.json``
    is readable and the model loads and fits the scenario.

    Raises:
        UsageError: naming the specification and the problem.
    """
    if spec.endswith(".zip"):
        LearnedPolicy(spec, scenario)
    elif spec not in SOLVED_POLICIES and spec != "dso":  # those are solved on first use
        policy_from_spec(spec, scenario)  # shortest, constant:...: cheap; unknown: raises


class LearnedPolicy:
    """Deterministic actions of a saved model (``.../model.zip`` with ``config.json`` beside it,
    as written by ``transrl-sumo train``)."""

    def __init__(self, path: Path | str, scenario: Scenario) -> None:
        path = Path(path)
        config_file = path.parent / "config.json"
        if not path.is_file():
            raise UsageError(f"{path}: no such model file")
        if not config_file.is_file():
            raise UsageError(f"{config_file}: missing (a model needs the config.json written "
                             "by `transrl-sumo train` next to it)")
        config, algo = read_model_config(config_file)
        self.name = str(config.get("label", algo))
        try:
            self.model: Any = ALGORITHMS[algo].load(path, device="cpu")
        except Exception as exc:  # corrupt zip, wrong format
            raise UsageError(f"{path}: cannot load {algo} model ({exc})") from None
        self.action_map = ActionMap(scenario.controlled_ods)
        if self.model.observation_space.shape[0] != 1 + 2 * len(scenario.observed_links) or \
                self.model.action_space.shape[0] != self.action_map.size:
            raise UsageError(f"{path}: model was trained for another scenario "
                             f"({config.get('scenario')})")

    def reset(self, scenario: Scenario, info: dict[str, Any]) -> None:
        pass

    def ratios(self, interval: int, observation: np.ndarray) -> list[np.ndarray]:
        action, _ = self.model.predict(observation, deterministic=True)
        return self.action_map.to_ratios(action)
