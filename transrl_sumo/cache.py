"""The on-disk cache shared by every run: one root, one key recipe, entries verified on read.

Layout under :func:`cache_root` (one folder per *kind*)::

    nets/<key>/network.net.xml          netconvert output (scenario.build)
    nets/<key>/network.net.xml.sha256   its SHA-256, written after it
    solutions/<key>.json                DTA solutions (assignment)
    ue_episodes/<key>.json              UE TTT per episode seed (policies.ue_reference)
    teacher_checks/<key>.json           a teacher candidate's TTT per check seed
                                        (rl.teacher_choice, same format)
    reward_baselines/<key>.json         reward baseline Fbar (policies.reward_reference)

Keys come from :func:`cache_key` only: the SHA-256 of canonical JSON holding the kind,
:data:`FORMAT_VERSION` and a payload that names everything the entry depends on.

Entries are verified whenever they are read. A file made by a tool (:func:`cached_file`) must
match the SHA-256 stored beside it; a JSON entry (:func:`read_json`, :func:`update_json`) must
parse, carry its own kind and key, and pass the caller's ``decode`` (which raises
``ValueError``/``KeyError``/``TypeError`` on a wrong shape). A damaged entry (truncated,
edited, garbage) is reported in ONE warning line on this module's logger and rebuilt, so a
bad entry costs one recomputation instead of failing every later run.

Several processes may share the cache (parallel workers, sweeps on many machines mounting one
directory). Entries are always replaced whole through :func:`transrl_sumo.io.atomic_path`, so a
reader sees the old or the new entry, never half of one. Every write holds an exclusive
``fcntl.flock`` on a sidecar ``<entry>.lock`` file (never deleted), so a read-modify-write
(:func:`update_json`) loses no concurrent update, and a file build runs once while concurrent
callers wait for it and then use the same file. (On Linux, ``flock`` on NFS is carried out as
a POSIX byte-range lock, which NFSv4 servers honour.)
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import re
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, TypeVar

from transrl_sumo.errors import UsageError
from transrl_sumo.io import atomic_path, atomic_write_text, writable_directory

try:
    import fcntl
except ImportError:  # pragma: no cover  (not POSIX: entries stay atomic, writes are not locked)
    fcntl = None  # type: ignore[assignment]

#: Bump when the layout or envelope of entries changes: every key changes with it.
FORMAT_VERSION = 1

#: Environment variable naming the cache directory.
CACHE_ENV = "TRANSRL_SUMO_CACHE"

#: What a ``decode`` function raises on content of the wrong shape.
DECODE_ERRORS: tuple[type[Exception], ...] = (KeyError, IndexError, TypeError, ValueError)

T = TypeVar("T")

log = logging.getLogger(__name__)

_KIND = re.compile(r"[a-z][a-z0-9_]*")
_KEY = re.compile(r"[0-9a-f]{8,64}")


def cache_root() -> Path:
    """Directory holding every cache, created if needed.

    ``$TRANSRL_SUMO_CACHE`` if set (and not empty), else ``$XDG_CACHE_HOME/transrl_sumo``
    (default ``~/.cache/transrl_sumo``).

    Raises:
        UsageError: naming the variable, if the path is a file, lies under a file or cannot be
            created.
    """
    configured = os.environ.get(CACHE_ENV)
    if configured:
        return writable_directory(Path(configured), f"{CACHE_ENV}={configured}")
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    path = Path(base) / "transrl_sumo"
    return writable_directory(path, f"cache directory {path} (set {CACHE_ENV} to use another)")


def cache_key(kind: str, payload: Mapping[str, Any]) -> str:
    """The key of an entry: SHA-256 (hex, 32 chars) of canonical JSON of kind, format, payload.

    ``payload`` must be JSON-serialisable (tuples count as lists) and name everything the entry
    depends on: content hashes of input files, settings, solver versions.
    """
    text = json.dumps({"kind": _checked_kind(kind), "format": FORMAT_VERSION,
                       "payload": payload}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def file_digest(path: Path | str) -> str:
    """SHA-256 (hex, 64 chars) of a file's content."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _checked_kind(kind: str) -> str:
    if not _KIND.fullmatch(kind):
        raise ValueError(f"cache kind must be a lower-case identifier, got {kind!r}")
    return kind


def _checked_key(key: str) -> str:
    if not _KEY.fullmatch(key):
        raise ValueError(f"cache key must be lower-case hex, got {key!r}")
    return key


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


@contextlib.contextmanager
def entry_lock(entry: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``entry`` (through ``<entry>.lock``) across processes.

    Raises:
        UsageError: if the lock file cannot be created (the cache directory is not writable).
    """
    lock = entry.with_name(entry.name + ".lock")
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
        # read-only is enough for flock, so a lock file made by another user still works
        fd = os.open(lock, os.O_RDONLY | os.O_CREAT, 0o666)
    except OSError as exc:
        raise UsageError(f"cache entry {entry}: cannot write there ({exc.strerror or exc}); "
                         f"set {CACHE_ENV} to a writable directory") from None
    try:
        if fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


# --------------------------------------------------------------------------- files from a tool


def cached_file(kind: str, key: str, name: str, build: Callable[[Path], None]) -> Path:
    """Path of the verified file ``<root>/<kind>/<key>/<name>``, built if missing or damaged.

    ``build(tmp)`` must write the file at ``tmp`` (a temporary path in the entry's directory
    ending like ``name``, e.g. ``.net.xml``); it runs under the entry's lock, so concurrent
    callers build once and all return the same complete file. The file's SHA-256 is stored in
    ``<name>.sha256``; a file that no longer matches it is rebuilt with one warning. An
    exception from ``build`` propagates and leaves the cache as it was.
    """
    target = cache_root() / _checked_kind(kind) / _checked_key(key) / name
    if _file_problem(target) is None:
        return target
    with entry_lock(target):
        problem = _file_problem(target)  # another process may have built it meanwhile
        if problem is None:
            return target
        if problem != "missing":
            log.warning("rebuilding damaged cache entry %s (%s)", target, problem)
        with atomic_path(target, suffix="".join(Path(name).suffixes)) as tmp:
            build(tmp)
            digest = file_digest(tmp)
        atomic_write_text(_digest_file(target), digest + "\n")
    return target


def _digest_file(target: Path) -> Path:
    return target.with_name(target.name + ".sha256")


def _file_problem(target: Path) -> str | None:
    """None if ``target`` matches its stored SHA-256, else what is wrong ("missing" if absent)."""
    if not target.is_file():
        return "missing"
    try:
        stored = _digest_file(target).read_text(encoding="ascii").strip()
    except FileNotFoundError:
        return "no content hash stored beside it"
    except (OSError, ValueError) as exc:
        return f"unreadable content hash: {_one_line(exc)}"
    try:
        actual = file_digest(target)
    except OSError as exc:
        return f"unreadable: {_one_line(exc)}"
    if actual != stored:
        return "content does not match its stored SHA-256: truncated or changed"
    return None


# --------------------------------------------------------------------------- JSON entries


def entry_path(kind: str, key: str) -> Path:
    """Where the JSON entry ``key`` of ``kind`` lives."""
    return cache_root() / _checked_kind(kind) / f"{_checked_key(key)}.json"


def read_json(kind: str, key: str, decode: Callable[[Any], T]) -> T | None:
    """``decode(data)`` of the stored entry, or None if there is none.

    A damaged entry (not JSON, not an entry of this kind and key, or rejected by ``decode``)
    is removed with one warning and None is returned, so the caller recomputes it.
    """
    path = entry_path(kind, key)
    value, problem = _load(path, kind, key, decode)
    if problem is None:
        return value
    with entry_lock(path):
        value, problem = _load(path, kind, key, decode)  # a writer may have replaced it
        if problem is not None:
            log.warning("recomputing damaged cache entry %s (%s)", path, problem)
            path.unlink(missing_ok=True)
    return value


def write_json(kind: str, key: str, data: Any) -> Path:
    """Store ``data`` (JSON-serialisable) as the entry ``key`` of ``kind``, replacing it whole."""
    path = entry_path(kind, key)
    text = _envelope(kind, key, data)
    with entry_lock(path):
        atomic_write_text(path, text)
    return path


def update_json(kind: str, key: str, update: Callable[[T | None], Any],
                decode: Callable[[Any], T]) -> T:
    """Read-modify-write an entry under its lock; return ``decode`` of what was stored.

    ``update`` receives the decoded entry (None if there is none or it was damaged, which is
    reported in one warning line) and returns the new JSON data. Concurrent updates from any
    number of processes are applied one after the other, none is lost. Keep ``update`` quick:
    compute first, then merge.
    """
    path = entry_path(kind, key)
    with entry_lock(path):
        current, problem = _load(path, kind, key, decode)
        if problem is not None:
            log.warning("rebuilding damaged cache entry %s (%s)", path, problem)
        data = update(current)
        stored = decode(json.loads(json.dumps(data)))
        atomic_write_text(path, _envelope(kind, key, data))
    return stored


def _envelope(kind: str, key: str, data: Any) -> str:
    return json.dumps({"format": FORMAT_VERSION, "kind": kind, "key": key, "data": data})


def _load(path: Path, kind: str, key: str,
          decode: Callable[[Any], T]) -> tuple[T | None, str | None]:
    """(decoded entry or None, None if fine or missing else what is wrong with it)."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None, None
    except (OSError, UnicodeDecodeError) as exc:
        return None, f"unreadable: {_one_line(exc)}"
    try:
        envelope = json.loads(text)
    except ValueError as exc:
        return None, f"invalid JSON: {_one_line(exc)}"
    expected = {"format": FORMAT_VERSION, "kind": kind, "key": key}
    if not isinstance(envelope, dict) or "data" not in envelope \
            or any(envelope.get(k) != v for k, v in expected.items()):
        return None, "not an entry of this kind, key and format"
    try:
        return decode(envelope["data"]), None
    except DECODE_ERRORS as exc:
        return None, f"unexpected content: {_one_line(exc) or type(exc).__name__}"
