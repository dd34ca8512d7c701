"""Build a scenario's SUMO network with netconvert, cached by a hash of its source files.

Built networks live in the ``nets`` kind of :mod:`transrl_sumo.cache` (under
``$TRANSRL_SUMO_CACHE``, default ``~/.cache/transrl_sumo``), keyed by the content of the
source files and the netconvert options. The cache verifies a network against its stored
SHA-256 on every read and rebuilds a damaged one; concurrent builds of one network run
netconvert once.
"""

from __future__ import annotations

import subprocess
from dataclasses import dataclass
from pathlib import Path

from transrl_sumo.cache import cache_key, cached_file, file_digest
from transrl_sumo.errors import ScenarioError
from transrl_sumo.sumo_home import sumo_binary

#: netconvert options used for every build (part of the cache key).
NETCONVERT_OPTIONS: tuple[str, ...] = ("--no-turnarounds", "true", "--no-warnings", "true")

#: Cache kind of built networks, and the file name of a network inside its entry.
NETS = "nets"
NET_FILE = "network.net.xml"


@dataclass(frozen=True)
class NetworkSources:
    """The plain-XML sources of a scenario network.

    Attributes:
        nodes, edges: ``*.nod.xml``, ``*.edg.xml``.
        connections: optional ``*.con.xml``.
        tllogics: optional ``*.tll.xml``: signal programs (netconvert's ``--tllogic-files``),
            kept as netconvert's plain output writes them, so signalised junctions stay so.
        types: optional ``*.typ.xml``: edge types the edges refer to (``--type-files``).
    """

    nodes: Path
    edges: Path
    connections: Path | None = None
    tllogics: Path | None = None
    types: Path | None = None

    def files(self) -> tuple[Path, ...]:
        return tuple(p for p in (self.nodes, self.edges, self.connections, self.tllogics,
                                 self.types) if p is not None)


def find_sources(directory: Path) -> NetworkSources:
    """Locate exactly one ``*.nod.xml``, one ``*.edg.xml`` and at most one each of
    ``*.con.xml``, ``*.tll.xml`` and ``*.typ.xml``."""

    def one(pattern: str, required: bool) -> Path | None:
        found = sorted(directory.glob(pattern))
        if len(found) > 1:
            names = ", ".join(p.name for p in found)
            raise ScenarioError(directory, f"expected one {pattern} file, found {names}")
        if not found:
            if required:
                raise ScenarioError(directory, f"no {pattern} file in the scenario directory")
            return None
        return found[0]

    nodes = one("*.nod.xml", True)
    edges = one("*.edg.xml", True)
    assert nodes is not None and edges is not None
    return NetworkSources(nodes=nodes, edges=edges, connections=one("*.con.xml", False),
                          tllogics=one("*.tll.xml", False), types=one("*.typ.xml", False))


def _sumo_version() -> str:
    """Version of the installed SUMO wheels (a new netconvert may build a different net)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("eclipse-sumo")
    except PackageNotFoundError:  # a system SUMO through SUMO_HOME
        return "unknown"


def sources_hash(sources: NetworkSources) -> str:
    """Cache key of a build: the netconvert options and the content of every source file
    (signal programs and types only when present, so that the key of a network without them
    is what it was before they were supported)."""
    payload = {
        "netconvert": list(NETCONVERT_OPTIONS),
        "sumo": _sumo_version(),
        "nodes": file_digest(sources.nodes),
        "edges": file_digest(sources.edges),
        "connections": None if sources.connections is None else file_digest(sources.connections),
    }
    for name, path in (("tllogics", sources.tllogics), ("types", sources.types)):
        if path is not None:
            payload[name] = file_digest(path)
    return cache_key(NETS, payload)


def build_network(sources: NetworkSources) -> Path:
    """Return the path of the built ``.net.xml``, running netconvert only if not cached.

    A cached network whose content no longer matches its stored hash (e.g. truncated) is
    rebuilt, with one warning from :mod:`transrl_sumo.cache`.

    Raises:
        ScenarioError: if netconvert rejects the sources (its first error line is quoted).
    """
    return cached_file(NETS, sources_hash(sources), NET_FILE,
                       lambda output: run_netconvert(sources, output))


def run_netconvert(sources: NetworkSources, output: Path) -> None:
    """Write the network of ``sources`` to ``output`` with netconvert (no cache).

    Raises:
        ScenarioError: if netconvert rejects the sources (its first error line is quoted).
    """
    command = [sumo_binary("netconvert"), "--node-files", str(sources.nodes),
               "--edge-files", str(sources.edges)]
    for option, path in (("--connection-files", sources.connections),
                         ("--tllogic-files", sources.tllogics),
                         ("--type-files", sources.types)):
        if path is not None:
            command += [option, str(path)]
    command += [*NETCONVERT_OPTIONS, "--output-file", str(output)]
    result = subprocess.run(command, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        lines = [ln for ln in (result.stderr + result.stdout).splitlines() if ln.strip()]
        error = next((ln for ln in lines if "Error" in ln), lines[-1] if lines else "")
        raise ScenarioError(sources.edges, f"netconvert failed: {error.strip()}")
