"""Training checkpoints: one directory per checkpoint, committed by replacing a pointer file.

Layout under ``<run>/checkpoints/``::

    latest                    name of the checkpoint in force (one line), e.g. episodes-000004
    episodes-000004/          the state after 4 training episodes
        model.zip             SB3 model: weights, optimisers, counters (num_timesteps, ...)
        replay_buffer.pkl     off-policy learners (SAC, TransRL) only
        reward.json           the run's stationary reward baseline Fbar and scale N
                              (policies.reward_reference.RewardReference.as_record)
        rng.pkl               torch, numpy (global), python ``random`` and action-space RNGs
        episodes.csv          the training episodes so far, one row each
        state.json            episodes, timesteps, and the size and SHA-256 of every file above

A checkpoint is a unit: it is written into ``.partial-episodes-NNNNNN/`` (every file
fsync'd), renamed to ``episodes-NNNNNN/`` and committed by atomically replacing ``latest``;
older checkpoints are removed only after that. A crash or exception at any point leaves the
previous checkpoint in force. Reading verifies every file against ``state.json``; anything
missing, truncated or inconsistent raises :class:`CheckpointError` (one line, naming the file).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import random
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from transrl_sumo.cache import file_digest
from transrl_sumo.errors import TransRLError
from transrl_sumo.io import atomic_path

LATEST = "latest"
STATE = "state.json"
MODEL = "model.zip"
REPLAY_BUFFER = "replay_buffer.pkl"
REWARD = "reward.json"
RNG = "rng.pkl"
EPISODES = "episodes.csv"
_NAME = re.compile(r"episodes-(\d{6,})")


class CheckpointError(TransRLError):
    """A checkpoint (or the run record beside it) is damaged or inconsistent."""

    def __init__(self, path: Path | str, problem: str) -> None:
        self.path = Path(path)
        super().__init__(f"{self.path}: {problem}")


@dataclass(frozen=True)
class Checkpoint:
    """A verified checkpoint directory (see the module docstring)."""

    directory: Path
    episodes: int
    timesteps: int

    @property
    def model_path(self) -> Path:
        return self.directory / MODEL

    @property
    def replay_buffer_path(self) -> Path | None:
        path = self.directory / REPLAY_BUFFER
        return path if path.exists() else None

    def rows(self) -> list[dict]:
        """The training episodes recorded up to this checkpoint."""
        path = self.directory / EPISODES
        rows = pd.read_csv(path).to_dict("records")
        if len(rows) != self.episodes:
            raise CheckpointError(path, f"has {len(rows)} rows, state.json says "
                                        f"{self.episodes} episodes")
        return rows

    def reward(self) -> dict:
        """The run's reward record (Fbar, N and their origin) the model was trained with."""
        return json.loads((self.directory / REWARD).read_text())

    def rng_state(self) -> dict:
        return pickle.loads((self.directory / RNG).read_bytes())


def capture_rng(model: Any) -> dict:
    """Every generator SB3 draws from in the learner process: torch (sampling, dropout-free
    policy noise), numpy's global one (replay and minibatch sampling), python ``random``, and
    the action space's (SAC's warm-up ``action_space.sample()``)."""
    import torch as th

    return {"torch": th.get_rng_state().numpy().copy(), "numpy": np.random.get_state(),
            "python": random.getstate(),
            "action_space": model.action_space.np_random.bit_generator.state}


def restore_rng(model: Any, state: dict) -> None:
    """Undo SB3's re-seeding on ``load``: put back the generators of :func:`capture_rng`."""
    import torch as th

    th.set_rng_state(th.from_numpy(np.asarray(state["torch"], dtype=np.uint8)))
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    model.action_space.np_random.bit_generator.state = state["action_space"]


def _write_part(path: Path, data: bytes) -> None:
    """Write one file of a checkpoint (atomically, fsync'd before it is renamed into place)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())


def _fsync_directory(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _model_bytes(model: Any) -> bytes:
    buffer = io.BytesIO()
    model.save(buffer)
    return buffer.getvalue()


def _replay_buffer_bytes(model: Any) -> bytes:
    buffer = io.BytesIO()
    model.save_replay_buffer(buffer)
    return buffer.getvalue()


class CheckpointStore:
    """The checkpoints of one run, under ``root`` (``<run>/checkpoints``)."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    @property
    def pointer(self) -> Path:
        return self.root / LATEST

    def exists(self) -> bool:
        """Whether a checkpoint has been committed (not checked for damage)."""
        return self.pointer.exists()

    def clear(self) -> None:
        shutil.rmtree(self.root, ignore_errors=True)

    def write(self, model: Any, episodes: int, reward: dict, rows: list[dict]) -> Checkpoint:
        """Write and commit the checkpoint after ``episodes`` episodes (see module docstring).

        ``model`` must be at a consistent point (all workers between episodes; PPO between
        rollouts): its ``num_timesteps`` is recorded as the checkpoint's timesteps.
        """
        if len(rows) != episodes:
            raise ValueError(f"{len(rows)} episode rows for a checkpoint of {episodes}")
        name = f"episodes-{episodes:06d}"
        self.root.mkdir(parents=True, exist_ok=True)
        partial = self.root / f".partial-{name}"
        shutil.rmtree(partial, ignore_errors=True)
        partial.mkdir()
        parts = {MODEL: _model_bytes(model)}
        if getattr(model, "replay_buffer", None) is not None:
            parts[REPLAY_BUFFER] = _replay_buffer_bytes(model)
        parts[REWARD] = json.dumps(reward).encode()
        parts[RNG] = pickle.dumps(capture_rng(model))
        parts[EPISODES] = pd.DataFrame(rows).to_csv(index=False).encode()
        for part, data in parts.items():
            _write_part(partial / part, data)
        state = {"episodes": episodes, "timesteps": int(model.num_timesteps),
                 "files": {part: {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
                           for part, data in parts.items()}}
        _write_part(partial / STATE, json.dumps(state, indent=2).encode())
        _fsync_directory(partial)
        final = self.root / name
        shutil.rmtree(final, ignore_errors=True)  # an uncommitted one from an earlier attempt
        os.replace(partial, final)
        _write_part(self.pointer, f"{name}\n".encode())
        _fsync_directory(self.root)
        self._remove_all_but(name)
        return Checkpoint(final, episodes, state["timesteps"])

    def _remove_all_but(self, keep: str) -> None:
        for entry in self.root.iterdir():
            if entry.is_dir() and entry.name != keep:
                shutil.rmtree(entry, ignore_errors=True)

    def latest(self) -> Checkpoint | None:
        """The committed checkpoint, verified; None if there is none.

        Raises:
            CheckpointError: if the pointer, ``state.json`` or any file it lists is missing,
                truncated or inconsistent.
        """
        if not self.pointer.exists():
            return None
        name = self.pointer.read_text(errors="replace").strip()
        match = _NAME.fullmatch(name)
        if match is None:
            raise CheckpointError(self.pointer, f"damaged: expected a checkpoint name like "
                                                f"episodes-000004, found {name[:40]!r}")
        directory = self.root / name
        state = _read_state(directory / STATE)
        if state["episodes"] != int(match.group(1)):
            raise CheckpointError(directory / STATE, f"says {state['episodes']} episodes, "
                                                     f"the directory name {name}")
        for part, expected in state["files"].items():
            _verify_file(directory / part, expected)
        return Checkpoint(directory, state["episodes"], state["timesteps"])


def _read_state(path: Path) -> dict:
    if not path.is_file():
        raise CheckpointError(path, "missing (the checkpoint directory is incomplete)")
    try:
        state = json.loads(path.read_text())
        files = state["files"]
        if not (isinstance(state["episodes"], int) and isinstance(state["timesteps"], int)
                and isinstance(files, dict) and MODEL in files and EPISODES in files):
            raise ValueError("wrong types")
        for expected in files.values():
            int(expected["bytes"]), str(expected["sha256"])
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        raise CheckpointError(path, f"damaged ({type(exc).__name__}: "
                                    f"{' '.join(str(exc).split())[:80]})") from None
    return state


def _verify_file(path: Path, expected: dict) -> None:
    if not path.is_file():
        raise CheckpointError(path, "missing from the checkpoint")
    size = path.stat().st_size
    if size != int(expected["bytes"]):
        raise CheckpointError(path, f"damaged: {size} bytes, the checkpoint recorded "
                                    f"{expected['bytes']}")
    if file_digest(path) != expected["sha256"]:
        raise CheckpointError(path, "damaged: its SHA-256 differs from the one recorded")
