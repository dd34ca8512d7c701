"""Policies that need no model and no learning: constant ratios and free-flow shortest path."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from transrl_sumo.errors import UsageError
from transrl_sumo.scenario.model import Scenario

#: Largest tolerated deviation of a user's ratio list from summing to 1: rounding of typed
#: decimals only (0.3333,0.3333,0.3334); within it the ratios are divided by their sum, beyond
#: it the list is refused (a typo such as 0.995,0 is not silently renormalised).
RATIO_SUM_TOLERANCE = 1e-6


@dataclass(frozen=True)
class ConstantPolicy:
    """The same path ratios for every interval (one ratio vector per controlled OD)."""

    per_od: tuple[tuple[float, ...], ...]
    name: str = "constant"

    def reset(self, scenario: Scenario, info: dict[str, Any]) -> None:
        pass

    def ratios(self, interval: int, observation: np.ndarray) -> list[np.ndarray]:
        return [np.asarray(r, dtype=float) for r in self.per_od]


def constant_policy(scenario: Scenario, spec: str) -> ConstantPolicy:
    """Parse ``"r1,r2,..."`` (one list for every controlled OD, if all have that many paths) or
    ``"r1,r2;r1,r2,r3"`` (one list per controlled OD, in scenario order)."""
    ods = scenario.controlled_ods
    groups = [g for g in spec.split(";")]
    try:
        parsed = [tuple(float(x) for x in g.split(",")) for g in groups]
    except ValueError:
        raise UsageError(f"constant:{spec}: ratios must be numbers like 0.7,0.3") from None
    if len(parsed) == 1 and len(ods) > 1:
        parsed = parsed * len(ods)
    if len(parsed) != len(ods):
        raise UsageError(f"constant:{spec}: {len(parsed)} ratio lists for {len(ods)} controlled "
                         "ODs (separate ODs with ';')")
    per_od = []
    for od, ratios in zip(ods, parsed, strict=True):
        if len(ratios) != od.n_paths:
            raise UsageError(f"constant:{spec}: OD {od.id!r} has {od.n_paths} paths, got "
                             f"{len(ratios)} ratios")
        if any(not np.isfinite(r) or r < 0 for r in ratios):
            raise UsageError(f"constant:{spec}: ratios must be finite and >= 0")
        if abs(sum(ratios) - 1.0) > RATIO_SUM_TOLERANCE:
            raise UsageError(f"constant:{spec}: ratios of OD {od.id!r} sum to {sum(ratios):.10g}, "
                             f"not 1 (tolerance {RATIO_SUM_TOLERANCE:g})")
        per_od.append(tuple(r / sum(ratios) for r in ratios))
    label = "constant:" + ";".join(",".join(f"{r:g}" for r in g) for g in per_od)
    return ConstantPolicy(per_od=tuple(per_od), name=label)


def shortest_path_policy(scenario: Scenario) -> ConstantPolicy:
    """Everybody on the free-flow shortest path of their OD (ties: the first listed)."""
    per_od = []
    for od in scenario.controlled_ods:
        times = [scenario.network.path_free_flow_time(p) for p in od.paths]
        best = int(np.argmin(times))
        per_od.append(tuple(1.0 if p == best else 0.0 for p in range(od.n_paths)))
    return ConstantPolicy(per_od=tuple(per_od), name="shortest")
