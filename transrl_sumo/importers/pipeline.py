"""``transrl-sumo import``: read a source, plan the scenario, write it atomically into ``--out``.

Order: the output directory is checked first (an existing, non-empty ``--out`` is refused unless
an earlier import wrote it); the source is read and checked; the network (with virtual edges) is
written into a temporary sibling directory and built by netconvert (into the cache, as the
scenario loader would); paths are searched on the built network; ``scenario.toml`` and
``README.md`` are written; the directory is validated by loading it with the scenario loader and
only then renamed to ``--out``. On any error nothing is left in ``--out`` (an earlier import there
stays as it was), and parent directories of ``--out`` that the import created are removed again.
"""

from __future__ import annotations

import os
import shlex
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TypeVar

from transrl_sumo.errors import ScenarioError, UsageError
from transrl_sumo.importers.check import check_source
from transrl_sumo.importers.config import ImportConfig
from transrl_sumo.importers.connections import CONNECTIONS_NOTE, single_lane_connections
from transrl_sumo.importers.network import plan_network
from transrl_sumo.importers.plain import PlainSource, plan_plain
from transrl_sumo.importers.plan import ImportPlan, plan_scenario
from transrl_sumo.importers.registry import FORMATS
from transrl_sumo.importers.writer import MARKER, WRITTEN_FILES, write_network, write_scenario
from transrl_sumo.io import removed_on_failure, writable_directory
from transrl_sumo.scenario.build import build_network, find_sources
from transrl_sumo.scenario.load import SCENARIO_FILE
from transrl_sumo.scenario.network import read_network
from transrl_sumo.scenario.registry import resolve_scenario
from transrl_sumo.settings import settings_of

T = TypeVar("T")


@dataclass(frozen=True)
class ImportSummary:
    """What an import wrote.

    Attributes:
        out: the scenario directory.
        plan: the scenario written (counts: nodes, links, ODs, paths, vehicles).
        seconds: wall time of the import (reading, planning, writing, validation), s.
    """

    out: Path
    plan: ImportPlan
    seconds: float

    @property
    def paths(self) -> int:
        return sum(len(od.paths) for od in self.plan.ods)


def import_network(format_name: str, sources: tuple[Path | str, ...], options: Any,
                   config: ImportConfig, out: Path | str) -> ImportSummary:
    """Import ``sources`` of format ``format_name`` into the scenario directory ``out``.

    Raises:
        UsageError: an unknown format, a wrong number of sources, an ``--out`` that may not be
            replaced, a horizon cutting off demand.
        ScenarioError: bad input (naming its file and line) or a scenario failing validation.
    """
    started = time.perf_counter()
    if format_name not in FORMATS:
        raise UsageError(f"unknown import format {format_name!r} (formats: "
                         f"{', '.join(FORMATS)})")
    entry = FORMATS[format_name]
    sources = tuple(Path(s) for s in sources)
    if len(sources) != len(entry.sources):
        raise UsageError(f"import {format_name} takes {' '.join(entry.sources)}, got "
                         f"{len(sources)} source(s)")
    out = Path(out)
    with removed_on_failure(out.resolve().parent):  # the parents created, if left empty
        check_out(out)
        return _import_checked(format_name, sources, options, config, out, started)


def _import_checked(format_name: str, sources: tuple[Path, ...], options: Any,
                    config: ImportConfig, out: Path, started: float) -> ImportSummary:
    """:func:`import_network` once the format, the sources' count and ``out`` are checked."""
    source = FORMATS[format_name].read(sources, options)
    if not isinstance(source, PlainSource):
        check_source(source)
    temporary = Path(tempfile.mkdtemp(prefix=f".{out.name}.import-", dir=out.resolve().parent))
    try:
        os.chmod(temporary, 0o777 & ~_umask())
        if isinstance(source, PlainSource):
            notes = source.convert(temporary)
        else:
            network = plan_network(source)
            write_network(network, temporary)
        built_file = _in_place_of(temporary, out, lambda: build_network(
            find_sources(temporary)))
        connections = (single_lane_connections(built_file)
                       if getattr(source, "single_lane_connections", False) else None)
        if connections is not None:  # rebuilt with one target lane per lane and next edge
            (temporary / "net.con.xml").write_text(connections[0], encoding="utf-8")
            built_file = _in_place_of(temporary, out, lambda: build_network(
                find_sources(temporary)))
        built = _in_place_of(temporary, out, lambda: read_network(built_file))
        plan = (plan_plain(source, notes, built, temporary, config)
                if isinstance(source, PlainSource) else
                plan_scenario(source, network, built, config))
        if connections is not None:
            plan = replace(plan, notes=(*plan.notes, CONNECTIONS_NOTE.format(connections[1])))
        write_scenario(plan, temporary, command_line(format_name, sources, options, config, out))
        _in_place_of(temporary, out, lambda: resolve_scenario(temporary))
        _move_into_place(temporary, out)
    finally:
        shutil.rmtree(temporary, ignore_errors=True)
    return ImportSummary(out=out, plan=plan, seconds=time.perf_counter() - started)


def check_out(out: Path) -> None:
    """``--out`` must be absent, empty, or written by an earlier import; its parent writable.

    Raises:
        UsageError: naming ``--out`` and the problem.
    """
    label = f"--out {out}"
    if out.exists() and not out.is_dir():
        raise UsageError(f"{label}: is a file, not a directory")
    if out.is_dir() and any(out.iterdir()) and not written_by_import(out):
        raise UsageError(f"{label}: not empty and not written by `transrl-sumo import` "
                         "(refusing to replace it)")
    writable_directory(out.resolve().parent, label)


def written_by_import(directory: Path) -> bool:
    """Whether ``directory`` holds only files an import writes, with its marker line."""
    names = {p.name for p in directory.iterdir()}
    scenario = directory / SCENARIO_FILE
    if not names <= set(WRITTEN_FILES) or not scenario.is_file():
        return False
    with open(scenario, encoding="utf-8", errors="replace") as handle:
        return handle.readline().rstrip("\n") == MARKER


def command_line(format_name: str, sources: tuple[Path, ...], options: Any,
                 config: ImportConfig, out: Path) -> str:
    """The ``transrl-sumo import`` command that repeats this import, every option explicit."""
    words = ["transrl-sumo", "import", format_name, *map(str, sources)]
    for instance in (options, config):
        if instance is None:
            continue
        for name, (_, meta) in settings_of(type(instance)).items():
            value = getattr(instance, name)
            if value is None or isinstance(value, bool):
                continue  # None: the option's default; no boolean options so far
            flag = "--" + name.replace("_", "-")
            if meta.repeat:  # a repeatable option (--routes)
                words += [word for item in value for word in (flag, str(item))]
            elif isinstance(value, tuple):  # a list option (--road-classes)
                words += [flag, ",".join(map(str, value))]
            else:
                words += [flag, str(value)]
    return shlex.join([*words, "--out", str(out)])


def _in_place_of(directory: Path, out: Path, check: Callable[[], T]) -> T:
    """``check()`` (build or load the written files); its ScenarioError names the file under
    its final place in ``out`` and says that nothing was written."""
    try:
        return check()
    except ScenarioError as exc:
        try:
            where = out / exc.path.relative_to(directory)
        except ValueError:
            where = exc.path
        raise ScenarioError(where, f"{exc.problem} (the imported scenario failed validation; "
                            "nothing was written)") from None


def _move_into_place(temporary: Path, out: Path) -> None:
    """Rename ``temporary`` to ``out``, replacing an empty or earlier imported ``out``."""
    if not out.exists():
        os.replace(temporary, out)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
    os.rmdir(old)
    os.replace(out, old)
    try:
        os.replace(temporary, out)
    except OSError:
        os.replace(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask

