"""No module imports from a higher layer, not even lazily inside a function.

LAYERS is the one table of the layer order (docs/architecture.md explains it): a module belongs to
the layer of the longest prefix that names it. A module may import its own layer and the layers
below; cycles inside a layer are caught by Python itself at import time when they matter.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

LAYERS: dict[str, int] = {
    # 0: the foundations, importing nothing of swarmwall above them
    "swarmwall": 0, "swarmwall.errors": 0, "swarmwall.io": 0, "swarmwall.runtime": 0, "swarmwall.rng": 0,
    "swarmwall.config": 0, "swarmwall.budget": 0, "swarmwall.spatial": 0,
    # 1: the parts of a world and what is measured on it
    "swarmwall.world": 1, "swarmwall.controllers": 1, "swarmwall.metrics": 1,
    # 2: the step kernel by stage (sense, decide, physics, measure) and the one block loop
    "swarmwall.kernel": 2,
    # 3: the stepper
    "swarmwall.simulation": 3,
    # 4: learning; one robot's controller (numpy only; takes its numbers from the config lazily)
    "swarmwall.rl": 4, "swarmwall.robot": 4,
    # 5: experiments on stored results
    "swarmwall.experiments": 5, "swarmwall.benchmark": 5,
    # 6: figures, scene, viewer, video; the environments (front ends that draw with the scene)
    "swarmwall.viz": 6, "swarmwall.env": 6,
    # 7: the command line
    "swarmwall.commands": 7, "swarmwall.cli": 7,
}


def layer(module: str) -> int | None:
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        name = ".".join(parts[:n])
        if name in LAYERS:
            return LAYERS[name]
    return None


def module_name(path: Path) -> str:
    rel = path.relative_to(SRC).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module) of every swarmwall import in ``path``."""
    return imports_of(path.read_text(), module_name(path), path.name == "__init__.py")


def imports_of(source: str, module: str, is_package: bool = False) -> list[tuple[int, str]]:
    """(line, absolute module) of every swarmwall import in ``source``, at any depth (inside
    functions too); for ``from X import y`` both X and X.y (y may be a submodule)."""
    package = module if is_package else module.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                target = ".".join(parts[: len(parts) - node.level + 1] + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            out.append((node.lineno, target))
            out += [(node.lineno, f"{target}.{a.name}") for a in node.names]
    return [(line, m) for line, m in out if m == "swarmwall" or m.startswith("swarmwall.")]


MODULES = sorted((SRC / "swarmwall").rglob("*.py"))


def test_every_module_has_a_layer():
    assert MODULES
    assert [module_name(p) for p in MODULES if layer(module_name(p)) is None] == []


@pytest.mark.parametrize("path", MODULES, ids=lambda p: module_name(p))
def test_no_import_from_a_higher_layer(path):
    own = layer(module_name(path))
    bad = [f"{path.relative_to(SRC)}:{line} imports {m} (layer {layer(m)} > {own})"
           for line, m in imports(path) if (layer(m) or 0) > own]
    assert bad == []


def test_the_checker_sees_lazy_and_relative_imports():
    source = "def f():\n    from ..viz import figures\n    import swarmwall.commands.common\n"
    found = [m for _, m in imports_of(source, "swarmwall.metrics.probe")]
    assert found == ["swarmwall.viz", "swarmwall.viz.figures", "swarmwall.commands.common"]
    assert all(layer(m) > layer("swarmwall.metrics") for m in found)
