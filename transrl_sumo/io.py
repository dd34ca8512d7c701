"""Atomic file output and output-location checks.

Results are written to a temporary file in the target's directory and renamed into place
(``os.replace``), so an interrupted run never leaves a half-written file and never destroys
an earlier complete one. This is the one place that does it: :func:`atomic_path` for writers
that want a path (SB3 ``save``, ``torch.save``, ``savefig``, netconvert), and
:func:`atomic_write_text` / :func:`atomic_write_bytes` for content in memory.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from transrl_sumo.errors import UsageError


@contextlib.contextmanager
def atomic_path(path: Path | str, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success it replaces ``path`` atomically.

    ``suffix`` is given to the temporary file (some writers insist on an extension, e.g.
    ``.zip`` for SB3 or ``.net.xml`` for netconvert). On any exception the temporary file is
    removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or ".tmp",
                               dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; results are shared files
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _umask() -> int:
    """The process's file-creation mask (read by setting and restoring it)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_text(path: Path | str, text: str) -> None:
    """Write ``text`` (UTF-8, newlines as given) to ``path`` atomically."""
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as handle:
        handle.write(text)


def atomic_write_bytes(path: Path | str, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def check_output_dir(path: Path | str, option: str = "out") -> Path:
    """Make sure ``path`` is (or can become) a writable directory, before any work starts.

    Creates the directory if needed. Raises :class:`UsageError` naming ``option`` and the path
    if it is a file, lies under a file, or cannot be written.
    """
    path = Path(path)
    return writable_directory(path, f"{option} {path}")


@contextlib.contextmanager
def removed_on_failure(path: Path | str, keep: Callable[[], bool] | None = None
                       ) -> Iterator[None]:
    """If the block raises, the directories it created on the way to ``path`` (``path`` and
    any parents missing when the block started) are removed again, innermost first, each only
    while empty, so a failed command leaves no empty folder behind (anything written there
    stays); not when ``keep()`` says so (something worth resuming is there)."""
    created = missing_directories(path)
    try:
        yield
    except BaseException:
        if keep is None or not keep():
            remove_empty_directories(created)
        raise


@contextlib.contextmanager
def output_directory(path: Path | str, option: str = "out") -> Iterator[Path]:
    """:func:`check_output_dir` for the block, :func:`removed_on_failure` around it."""
    with removed_on_failure(path):
        yield check_output_dir(path, option)


def missing_directories(path: Path | str) -> list[Path]:
    """``path`` and those of its parents that do not exist yet, innermost first (what
    creating ``path`` would create)."""
    path = Path(path)
    missing = []
    for directory in (path, *path.parents):
        if directory.exists():
            break
        missing.append(directory)
    return missing


def remove_empty_directories(directories: list[Path]) -> None:
    """Remove ``directories`` (innermost first, as from :func:`missing_directories`),
    stopping at the first one that is not empty or cannot be removed."""
    for directory in directories:
        try:
            directory.rmdir()
        except OSError:
            return


def writable_directory(path: Path, label: str) -> Path:
    """Create ``path`` if needed and check that a file can be written in it.

    Raises:
        UsageError: ``"<label>: is a file ..."``, ``"... lies under the file ..."`` or
            ``"... cannot write there (...)"``.
    """
    for parent in (path, *path.parents):
        if parent.exists() and not parent.is_dir():
            what = "is a file" if parent == path else f"lies under the file {parent}"
            raise UsageError(f"{label}: {what}, not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=path, prefix=".write-check.", delete=True)
        probe.close()
    except OSError as exc:
        raise UsageError(f"{label}: cannot write there ({exc.strerror or exc})") from None
    return path
