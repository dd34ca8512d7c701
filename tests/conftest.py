"""Shared fixtures: the five-edge ``tiny`` scenario (tests/data/tiny) and variants of it."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

TINY = Path(__file__).parent / "data" / "tiny"


def worker_pids() -> list[int]:
    """Pids of processes forked by this process's forkserver (the SUMO workers)."""
    def parent(pid: str) -> int:
        try:
            return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError):  # the process ended between listing and reading
            return -1

    pids = [p for p in os.listdir("/proc") if p.isdigit()]
    servers = {int(p) for p in pids if parent(p) == os.getpid()}
    return [int(p) for p in pids if parent(p) in servers]


#: The longest test files (seconds on a quiet 2-core machine, 2026-12-22: 161, 114, 50, 11 +
#: ~90 s of numba compilation on a fresh clone), collected first so that pytest-xdist's
#: ``--dist loadfile`` starts them at once and its two processes finish together.
LONG_FILES = ("test_reproduce_smoke.py", "test_evaluate_reproduce.py", "test_ctm_gradient.py",
              "test_transrl.py")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Long files first (:data:`LONG_FILES`), otherwise the collection order."""
    rank = {name: i for i, name in enumerate(LONG_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONG_FILES)))


@pytest.fixture(autouse=True, scope="session")
def _isolated_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Build networks into a per-run cache, never the user's."""
    import os

    os.environ["TRANSRL_SUMO_CACHE"] = str(tmp_path_factory.mktemp("cache"))


def corridor_as_recorded():
    """The bundled corridor's CTM model before 2026-12-22: scenario.toml's [links.*] values
    with the on-ramp 7_6 at a hand-set 300 veh/h/lane and no calibration.toml (since then the
    corridor ships a calibration: movement capacities and a merge weight on 7_6 -> 6_8). The
    kernel's bit-for-bit references were recorded on it, and the dense reference kernel
    (``tests/ctm_dense_reference.py``) has neither movement capacities nor weights."""
    from dataclasses import replace as replaced

    from transrl_sumo.scenario import scenario_directory
    from transrl_sumo.scenario.load import load_scenario

    corridor = load_scenario(scenario_directory("corridor"), calibration=False)
    params = dict(corridor.link_params)
    params["7_6"] = replaced(params["7_6"], capacity=300.0)
    return replaced(corridor, link_params=params)


def tiny_toml(**replace: str) -> str:
    """The tiny scenario.toml with whole lines replaced: ``key_line_start -> new line``."""
    text = (TINY / "scenario.toml").read_text()
    lines = text.splitlines()
    for prefix, new in replace.items():
        prefix = prefix.replace("__", ".")
        hits = [i for i, line in enumerate(lines) if line.startswith(prefix)]
        assert len(hits) == 1, f"{prefix!r} matches {len(hits)} lines"
        lines[hits[0]] = new
    return "\n".join(lines) + "\n"


@pytest.fixture
def make_scenario(tmp_path: Path):
    """Write a scenario directory with the tiny network and the given scenario.toml text."""
    counter = iter(range(1000))

    def make(toml_text: str | None = None, name: str | None = None) -> Path:
        directory = tmp_path / (name or f"scenario{next(counter)}")
        directory.mkdir()
        for source in TINY.glob("*.xml"):
            shutil.copy(source, directory / source.name)
        (directory / "scenario.toml").write_text(toml_text or tiny_toml())
        return directory

    return make
