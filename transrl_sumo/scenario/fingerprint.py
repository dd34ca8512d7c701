"""A content hash of a scenario directory (its scenario.toml and network sources)."""

from __future__ import annotations

from dataclasses import asdict

from transrl_sumo.cache import cache_key, file_digest
from transrl_sumo.scenario.build import find_sources
from transrl_sumo.scenario.load import SCENARIO_FILE
from transrl_sumo.scenario.model import GuidanceSettings, Scenario, SimulationSettings

#: Parts of the fingerprint that only the physics model (the CTM) reads: the turn capacities,
#: merge weights, calibration file and whether the CTM times the scenario's signals. SUMO, the
#: true system, simulates the same scenario whatever they are.
MODEL_PARTS = ("movements", "movement_weights", "calibration", "timed_signals")


def scenario_fingerprint(scenario: Scenario) -> str:
    """Hash (hex, 32 chars) of the content of scenario.toml, the node/edge/connection files
    and the stored UE baseline (``ue_baseline.json``) and calibration (``calibration.toml``)
    if the scenario has them.

    Made with :func:`transrl_sumo.cache.cache_key`, for the keys of cached results that depend
    on the scenario (solutions, UE episodes). File names count too, contents by SHA-256.
    """
    return cache_key("scenario", _content(scenario))


def truth_fingerprint(scenario: Scenario) -> str:
    """The fingerprint of what SUMO simulates: :func:`scenario_fingerprint` without the
    model's parts (:data:`MODEL_PARTS`), for the keys of results that use no CTM (SAC and PPO
    runs, UE episodes, the reward baseline): re-calibrating the model keeps them. (A
    ``[links.*]`` value edited in scenario.toml still changes it: the file is hashed whole.)
    Equal to :func:`scenario_fingerprint` for a scenario without model parts, so their keys
    stay what they were."""
    content = _content(scenario)
    for part in MODEL_PARTS:
        content.pop(part, None)
    return cache_key("scenario", content)


def _content(scenario: Scenario) -> dict:
    """What the fingerprints hash: files by name and digest, then the settings and model
    parts that differ from the defaults."""
    files = (scenario.directory / SCENARIO_FILE, *find_sources(scenario.directory).files())
    content: dict = {"files": [[p.name, file_digest(p)] for p in files]}
    if scenario.simulation != SimulationSettings():
        # the truth simulator's settings as simulated, which a command-line override
        # (Scenario.with_mode) can make differ from the file; the default adds nothing, so
        # the keys of micro scenarios stay what they were
        content["simulation"] = asdict(scenario.simulation)
    if scenario.guidance != GuidanceSettings():
        # likewise the guidance mode as simulated (Scenario.with_guidance can override it)
        content["guidance"] = asdict(scenario.guidance)
    if scenario.movement_params:
        # the turn capacities the CTM uses (scenario.toml or calibration.toml, or set in code);
        # none adds nothing (old keys)
        content["movements"] = sorted([a, b, c] for (a, b), c in
                                      scenario.movement_params.items())
    if scenario.movement_weights:
        # the merge weights the CTM uses; none adds nothing (old keys)
        content["movement_weights"] = sorted([a, b, w] for (a, b), w in
                                             scenario.movement_weights.items())
    if scenario.ue_baseline_file is not None:
        # the stored UE baseline the uncontrolled ODs follow; none adds nothing (old keys)
        content["ue_baseline"] = file_digest(scenario.ue_baseline_file)
    if scenario.calibration_file is not None:
        # the calibration.toml merged into the model's parameters; none adds nothing (old keys)
        content["calibration"] = file_digest(scenario.calibration_file)
    if scenario.network.signals and scenario.simulation.runs_signals:
        # the CTM holds vehicles at these signals' reds (since 2026-12-24): results of the
        # model from before are another model's; a scenario without any keeps its keys
        content["timed_signals"] = 1
    return content

