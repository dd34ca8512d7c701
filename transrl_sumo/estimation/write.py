"""Write an estimated demand through the scenario format, and the estimation's tables.

:func:`write_scenario_with_demand` copies a scenario directory and replaces the ``demand``
array (veh/h per interval) of every ``[[od]]`` table of its ``scenario.toml``, leaving every
other line as it was; the copy is loaded back and checked before it is kept.
"""

from __future__ import annotations

import re
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from transrl_sumo.errors import ScenarioError
from transrl_sumo.estimation.counts import LinkCount, LinkSpeed
from transrl_sumo.io import atomic_write_text
from transrl_sumo.scenario.load import SCENARIO_FILE, load_scenario
from transrl_sumo.scenario.model import Scenario

_DEMAND = re.compile(r"^(demand\s*=\s*)\[[^\]]*\]", re.MULTILINE)
_ID = re.compile(r'^id\s*=\s*"([^"]*)"', re.MULTILINE)


def with_demand(toml_text: str, scenario: Scenario, demand_veh_h: np.ndarray) -> str:
    """``scenario.toml`` text with each OD's ``demand`` array replaced by its row of
    ``demand_veh_h`` (n_ods, intervals), the ODs matched by their ``id``.

    Raises:
        ScenarioError: if an OD's table or its demand array cannot be found.
    """
    blocks = re.split(r"(?m)^(?=\[\[od\]\]\s*$)", toml_text)
    rows = {od.id: demand_veh_h[i] for i, od in enumerate(scenario.ods)}
    done: set[str] = set()
    out = []
    for block in blocks:
        if block.startswith("[[od]]"):
            found = _ID.search(block)
            if found and found.group(1) in rows:
                od_id = found.group(1)
                values = ", ".join(f"{v:.6g}" for v in rows[od_id])
                block, n = _DEMAND.subn(lambda m, v=values: f"{m.group(1)}[{v}]", block, count=1)
                if n == 1:
                    done.add(od_id)
        out.append(block)
    missing = [od for od in rows if od not in done]
    if missing:
        raise ScenarioError(scenario.directory / SCENARIO_FILE, f"no demand array found for "
                            f"OD {missing[0]!r}")
    return "".join(out)


def write_scenario_with_demand(scenario: Scenario, demand_veh_h: np.ndarray,
                               directory: Path | str) -> Scenario:
    """Copy ``scenario``'s directory to ``directory`` (which must not exist) with the demand
    replaced; returns the copy, loaded."""
    directory = Path(directory)
    source = scenario.directory
    shutil.copytree(source, directory, ignore=shutil.ignore_patterns("__pycache__"))
    text = (source / SCENARIO_FILE).read_text(encoding="utf-8")
    atomic_write_text(directory / SCENARIO_FILE, with_demand(text, scenario, demand_veh_h))
    written = load_scenario(directory)
    got = np.array([od.demand for od in written.ods])
    if got.shape != demand_veh_h.shape or not np.allclose(got, demand_veh_h, rtol=1e-5,
                                                           atol=1e-9):
        raise ScenarioError(directory / SCENARIO_FILE, "the written demand does not read back")
    return written


def demand_table(scenario: Scenario, prior: np.ndarray, estimate: np.ndarray) -> str:
    """CSV ``od,interval,prior_veh_h,estimated_veh_h``."""
    lines = ["od,interval,prior_veh_h,estimated_veh_h"]
    for i, od in enumerate(scenario.ods):
        for k in range(prior.shape[1]):
            lines.append(f"{od.id},{k},{prior[i, k]:.6g},{estimate[i, k]:.6g}")
    return "\n".join(lines) + "\n"


def counts_table(counts: Sequence[LinkCount | LinkSpeed], prior: np.ndarray,
                 estimate: np.ndarray) -> str:
    """CSV ``link,begin,end,observed,prior,estimated``: counts (vehicles) or speeds (m/s),
    observed and the CTM's of the prior and of the estimate."""
    lines = ["link,begin,end,observed,prior,estimated"]
    lines += [f"{c.link},{c.begin:g},{c.end:g},{_value(c):.6g},{p:.6g},{e:.6g}"
              for c, p, e in zip(counts, prior, estimate, strict=True)]
    return "\n".join(lines) + "\n"


def _value(observation: LinkCount | LinkSpeed) -> float:
    return observation.count if isinstance(observation, LinkCount) else observation.speed
