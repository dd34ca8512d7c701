"""The house's layers run one way: a module never imports a module of a higher layer.

The order (README, "Layout"), lowest first. A module may import its own layer and any lower one.
A package added later takes its place here (importers and calibration above scenario/ctm and
below sumo's users, a Ray backend beside rl, demand estimation beside calibration: it needs
the CTM and, for its synthetic truth, SUMO).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "transrl_sumo"

LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors", "io", "cache", "settings", "sumo_home"),  # foundation
    ("scenario",),
    ("importers",),
    ("demand", "actions"),
    ("ctm",),
    ("dta",),
    ("sumo",),
    ("calibration", "estimation"),
    ("assignment",),
    ("policies",),
    ("rl", "backends"),
    ("evaluation",),
    ("reproduce",),
    ("cli", "cli_options"),
)
RANK = {name: rank for rank, names in enumerate(LAYERS) for name in names}


def _unit(module: str) -> str:
    """``transrl_sumo.sumo.env`` -> ``sumo``."""
    return module.split(".")[1]


def _modules() -> list[tuple[str, Path]]:
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        relative = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = list(relative.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found.append((".".join(parts), path))
    return found


def _imports(module: str, path: Path) -> list[tuple[int, str]]:
    """Every ``transrl_sumo.*`` module imported anywhere in the file (deferred imports too)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.append((node.lineno, target))
    return [(line, name) for line, name in found if name.startswith("transrl_sumo.")]


def test_every_unit_has_a_layer() -> None:
    units = {_unit(m) for m, _ in _modules() if m != "transrl_sumo"}
    assert units - set(RANK) == set(), "give the new package a place in LAYERS (and README)"


@pytest.mark.parametrize("module,path", _modules(), ids=[m for m, _ in _modules()])
def test_no_upward_import(module: str, path: Path) -> None:
    if module == "transrl_sumo":
        return  # the package root registers the gymnasium ids (sumo.registration)
    rank = RANK[_unit(module)]
    upward = [f"line {line}: {target}" for line, target in _imports(module, path)
              if RANK[_unit(target)] > rank]
    assert upward == [], f"{module} imports a higher layer: {upward}"


def test_the_check_sees_an_upward_import(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from transrl_sumo.rl.training import train\n")
    assert _imports("transrl_sumo.ctm.bad", bad) == [(2, "transrl_sumo.rl.training")]
    assert RANK[_unit("transrl_sumo.rl.training")] > RANK["ctm"]
