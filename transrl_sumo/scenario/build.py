"""Build a scenario's SUMO network with netconvert, cached by a hash of its source files.

The cache lives under ``$TRANSRL_SUMO_CACHE`` if set, else ``$XDG_CACHE_HOME/transrl_sumo``
(default ``~/.cache/transrl_sumo``). A build is written to a temporary file and renamed into
place, so an interrupted build never leaves a half-written network behind.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from transrl_sumo.errors import ScenarioError
from transrl_sumo.sumo_home import sumo_binary

#: netconvert options used for every build (part of the cache key).
NETCONVERT_OPTIONS: tuple[str, ...] = ("--no-turnarounds", "true", "--no-warnings", "true")


@dataclass(frozen=True)
class NetworkSources:
    """The plain-XML sources of a scenario network."""

    nodes: Path
    edges: Path
    connections: Path | None = None

    def files(self) -> tuple[Path, ...]:
        return tuple(p for p in (self.nodes, self.edges, self.connections) if p is not None)


def find_sources(directory: Path) -> NetworkSources:
    """Locate exactly one ``*.nod.xml``, one ``*.edg.xml`` and at most one ``*.con.xml``."""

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
    return NetworkSources(nodes=nodes, edges=edges, connections=one("*.con.xml", False))


def cache_root() -> Path:
    """Directory holding built networks."""
    if "TRANSRL_SUMO_CACHE" in os.environ:
        return Path(os.environ["TRANSRL_SUMO_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "transrl_sumo"


def sources_hash(sources: NetworkSources) -> str:
    """SHA-256 over the netconvert options and the content of every source file."""
    digest = hashlib.sha256()
    digest.update("\0".join(NETCONVERT_OPTIONS).encode())
    parts = (("nod", sources.nodes), ("edg", sources.edges), ("con", sources.connections))
    for kind, path in parts:
        digest.update(kind.encode())
        digest.update(path.read_bytes() if path is not None else b"-")
    return digest.hexdigest()[:24]


def build_network(sources: NetworkSources) -> Path:
    """Return the path of the built ``.net.xml``, running netconvert only if not cached.

    Raises:
        ScenarioError: if netconvert rejects the sources (its first error line is quoted).
    """
    target_dir = cache_root() / "nets" / sources_hash(sources)
    target = target_dir / "network.net.xml"
    if target.exists():
        return target
    target_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(suffix=".net.xml", dir=target_dir)
    os.close(fd)
    command = [sumo_binary("netconvert"), "--node-files", str(sources.nodes),
               "--edge-files", str(sources.edges)]
    if sources.connections is not None:
        command += ["--connection-files", str(sources.connections)]
    command += [*NETCONVERT_OPTIONS, "--output-file", tmp_name]
    try:
        result = subprocess.run(command, capture_output=True, text=True, check=False)
        if result.returncode != 0:
            lines = [ln for ln in (result.stderr + result.stdout).splitlines() if ln.strip()]
            error = next((ln for ln in lines if "Error" in ln), lines[-1] if lines else "")
            raise ScenarioError(sources.edges, f"netconvert failed: {error.strip()}")
        os.replace(tmp_name, target)
    finally:
        if os.path.exists(tmp_name):
            os.unlink(tmp_name)
    return target
