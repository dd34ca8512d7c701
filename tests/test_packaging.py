"""Packaging facts that can be checked without a Docker engine or a fresh install."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_every_subpackage_is_listed_for_installation() -> None:
    listed = set(_pyproject()["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts)
             for p in (ROOT / "transrl_sumo").rglob("__init__.py")}
    assert found | {"transrl_sumo.networks"} == listed


def test_sumo_packages_share_one_version_range() -> None:
    deps = _pyproject()["project"]["dependencies"]
    pattern = re.compile(r"^(eclipse-sumo|libsumo|sumolib)\s*([<>=!~].*)$")
    ranges = {m.group(1): m.group(2) for d in deps if (m := pattern.match(d))}
    assert len(ranges) == 3 and len(set(ranges.values())) == 1


def test_dockerfile_copies_existing_paths_and_runs_the_console_script() -> None:
    text = (ROOT / "docker" / "Dockerfile").read_text()
    assert re.search(r"^FROM python:3\.11-slim", text, re.M)
    for source in re.findall(r"^COPY (.+?) \S+$", text, re.M):
        for path in source.split():
            assert (ROOT / path).exists(), path
    torch_at = text.index("torch==2.13.0")
    assert torch_at < text.index('pip install ".[ray]"')  # CPU torch before the package
    assert "--entrypoint ray" in text  # documented: the image as a Ray head or worker
    script = next(iter(_pyproject()["project"]["scripts"]))
    assert f'ENTRYPOINT ["{script}"]' in text
    # the libraries libsumo links against that the wheels do not bundle
    for library in ("libx11-6", "libxext6", "libxrender1", "libgl1"):
        assert library in text


def test_ci_runs_exactly_the_readme_test_command() -> None:
    readme = (ROOT / "README.md").read_text()
    match = re.search(r"Run the tests[^\n]*\n+```(?:sh|bash)?\n(.+?)\n```", readme, re.S)
    assert match, "README needs a 'Run the tests' code block"
    command = match.group(1).strip()
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()
    assert ci[-1].strip() == command


def test_bundled_networks_install_every_kind_of_scenario_file() -> None:
    """What find_sources reads (signal programs and types too) is installed with a network."""
    from fnmatch import fnmatch

    patterns = _pyproject()["tool"]["setuptools"]["package-data"]["transrl_sumo.networks"]
    for name in ("net.nod.xml", "net.edg.xml", "net.con.xml", "net.tll.xml", "net.typ.xml",
                 "scenario.toml", "README.md", "ue_baseline.json"):
        assert any(fnmatch(f"anaheim/{name}", p) for p in patterns), name


def test_every_file_of_the_bundled_networks_is_installed() -> None:
    from fnmatch import fnmatch

    patterns = _pyproject()["tool"]["setuptools"]["package-data"]["transrl_sumo.networks"]
    files = [p.relative_to(ROOT / "networks").as_posix()
             for p in (ROOT / "networks").rglob("*") if p.is_file()
             and "__pycache__" not in p.parts]
    assert "anaheim/net.con.xml" in files and "anaheim/scenario.toml" in files
    assert [f for f in files if not any(fnmatch(f, p) for p in patterns)] == []
