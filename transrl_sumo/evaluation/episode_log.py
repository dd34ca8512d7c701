"""A durable record of finished evaluation episodes, so that a re-run skips them.

``<out>/episode_log.jsonl`` holds one JSON object per line, ``{"key": ..., "row": {...}}``,
appended (flushed and fsync'd) as each (policy, episode) finishes. The key is a hash of
everything the row depends on (:func:`episode_keys`): the content of the scenario's files, beta,
incidents, the SUMO mode and guidance overrides (when given), the assignment settings (the SO
solver only for the policies that use it), the policy specification (for a trained model also
the SHA-256 of its model.zip and config.json), the episode index and its seed. The
scenario's calibration file is left out of the keys of the policies that do not use the CTM
(UE and SO in SUMO, fixed splits, DP, trained models), so re-calibrating keeps their rows.
A re-run of an evaluation reuses the rows whose keys it needs and simulates only the others;
a torn last line (a crash while writing) is dropped. Lines of other evaluations into the same
directory stay in the file, unused. Not in the key: the toolkit's own code (after changing
it, delete the file).

A moved or copied study (its models now at another path) keeps its rows: a model's key also
holds the path it had (its ``spec``), so a task whose key is missing takes a logged row of the
same episode and seed whose key is exactly the one the task would have with that row's old path
(:func:`relocated_rows`): the same model.zip and config.json contents, scenario, settings,
episode and seed; only the directory differs.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType
from typing import Any

from transrl_sumo.assignment import so_solver_key
from transrl_sumo.cache import cache_key, file_digest
from transrl_sumo.io import atomic_write_text
from transrl_sumo.policies import uses_physics_model, uses_so_solver
from transrl_sumo.scenario.calibration_file import CALIBRATION_FILE

EPISODE_LOG = "episode_log.jsonl"


def _scenario_digest(directory: Path) -> dict[str, str]:
    return {p.name: file_digest(p) for p in sorted(Path(directory).iterdir()) if p.is_file()}


def _model_free_common(common: dict[str, Any]) -> dict[str, Any]:
    """``common`` without the calibration file, which only the CTM reads (a re-calibration
    keeps the rows of the policies that do not use it)."""
    scenario = {name: digest for name, digest in common["scenario"].items()
                if name != CALIBRATION_FILE}
    return {**common, "scenario": scenario}


def _is_model(spec: str) -> bool:
    return spec.endswith(".zip")


def _policy_identity(spec: str, so_solver: str) -> dict[str, Any]:
    """``so_solver``: the context's, in the identity of the policies that use it unless MSA
    (:func:`~transrl_sumo.policies.uses_so_solver`; the keys of before the option existed)."""
    if not _is_model(spec):
        identity = {"spec": spec, "so_solver": so_solver}
        return so_solver_key(identity, "so_solver") if uses_so_solver(spec) else {"spec": spec}
    model = Path(spec)
    return {"spec": spec, "model": file_digest(model),
            "config": file_digest(model.parent / "config.json")}


def _common(scenario_dir: Path, config: Any) -> dict[str, Any]:
    context = json.loads(json.dumps(config.context.key_settings(uses_so_solver=False),
                                    default=str))
    common = {"scenario": _scenario_digest(scenario_dir), "beta": config.beta,
              "incidents": list(config.incidents), "context": context}
    for name in ("sumo_mode", "guidance"):  # an override; none (the scenario's own) adds
        if getattr(config, name, None) is not None:  # nothing: earlier keys stay valid
            common[name] = getattr(config, name)
    return common


def _key(common: dict[str, Any], identity: dict[str, Any], episode: int, seed: int) -> str:
    return cache_key("evaluation_episode", {**common, "policy": identity, "episode": episode,
                                            "seed": seed})


def episode_keys(scenario_dir: Path, config: Any, tasks: Iterable[tuple[str, int, int]]
                 ) -> list[str]:
    """One key per (spec, episode, seed) task of an evaluation ``config`` (see module)."""
    common = _common(scenario_dir, config)
    commons = {False: common, True: _model_free_common(common)}  # the files read once
    identities: dict[str, dict[str, Any]] = {}
    keys = []
    for spec, episode, seed in tasks:
        if spec not in identities:
            identities[spec] = _policy_identity(spec, config.context.so_solver)
        keys.append(_key(commons[_model_free(spec)], identities[spec], episode, seed))
    return keys


def _model_free(spec: str) -> bool:
    """Whether the rows of ``spec`` do not depend on the CTM's calibration (a trained model:
    its files stand for its training)."""
    return _is_model(spec) or not uses_physics_model(spec)


def relocated_rows(scenario_dir: Path, config: Any, tasks: list[tuple[str, int, int]],
                   missing: Iterable[int], logged: dict[str, dict]) -> dict[int, dict]:
    """Rows for the ``missing`` task indices of a model whose directory moved (see module).

    A logged row of a model (its ``spec`` another path ending in ``.zip``) with the task's
    episode and seed is taken when its key equals the task's key computed with the row's old
    ``spec`` and the files now at the task's path; its ``spec`` becomes the task's.

    Returns:
        Task index -> row, for the missing tasks found.
    """
    candidates: dict[tuple[int, int], list[tuple[str, dict]]] = {}
    for key, row in logged.items():
        old = row.get("spec")
        if isinstance(old, str) and _is_model(old) and "episode" in row and "seed" in row:
            candidates.setdefault((int(row["episode"]), int(row["seed"])), []).append((key, row))
    if not candidates:
        return {}
    common = _model_free_common(_common(scenario_dir, config))  # models only
    identities: dict[str, dict[str, Any]] = {}
    found: dict[int, dict] = {}
    for i in missing:
        spec, episode, seed = tasks[i]
        if not _is_model(spec):
            continue
        for key, row in candidates.get((episode, seed), []):
            if row["spec"] == spec:
                continue
            if spec not in identities:
                identities[spec] = _policy_identity(spec, config.context.so_solver)
            if _key(common, {**identities[spec], "spec": row["spec"]}, episode, seed) == key:
                found[i] = {**row, "spec": spec}
                break
    return found


def read_episode_log(path: Path) -> dict[str, dict]:
    """Key -> row of every complete line of the log (none if it does not exist).

    A torn or garbled line ends the log: it and anything after it are removed from the file,
    so later appends start on a clean line.
    """
    if not path.exists():
        return {}
    rows: dict[str, dict] = {}
    good: list[str] = []
    lines = path.read_text(encoding="utf-8", errors="replace").split("\n")
    complete, tail = lines[:-1], lines[-1]  # the text after the last newline is torn
    for line in complete:
        try:
            entry = json.loads(line)
            rows[str(entry["key"])] = dict(entry["row"])
        except (ValueError, KeyError, TypeError):
            tail = "torn"
            break
        good.append(line)
    if tail:
        atomic_write_text(path, "".join(f"{line}\n" for line in good))
    return rows


class EpisodeLogWriter:
    """Appends rows to the log, each one flushed and fsync'd before :meth:`append` returns."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._handle: Any = None

    def __enter__(self) -> EpisodeLogWriter:
        self._handle = open(self.path, "a", encoding="utf-8")
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self._handle.close()

    def append(self, key: str, row: dict) -> None:
        self._handle.write(json.dumps({"key": key, "row": row}) + "\n")
        self._handle.flush()
        os.fsync(self._handle.fileno())
