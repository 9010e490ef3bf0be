"""What the report, the figures and the parameter-sweep summary share: reading a results directory's
manifest, finding a cell, and the settled level (``metrics.settling.settled_level``).

Everything here reads stored results; nothing simulates.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from swarmwall.errors import ExperimentError
from swarmwall.experiments.plan import SWEEP, Cell
from swarmwall.experiments.results import cell_array
from swarmwall.io import MANIFEST, read_manifest
from swarmwall.metrics.settling import settled_level

# The paper's three metrics, in this order wherever they are stacked.
HULL = ["coverage_a", "coverage_b", "mixing"]
LABELS = {"coverage_a": "coverage A", "coverage_b": "coverage B", "mixing": "mixing"}


def load_manifest(out: Path) -> tuple[dict, list[Cell]]:
    """The manifest of a ``reproduce`` directory and the cells of its plan."""
    from swarmwall.experiments.integrity import check_readable, manifest_cells

    if not (Path(out) / MANIFEST).exists():
        raise ExperimentError(f"{out} holds no {MANIFEST} (not a reproduce output directory)")
    check_readable(out)
    manifest = read_manifest(out)
    return manifest, manifest_cells(manifest)


def complete_cells(manifest: dict, cells: list[Cell]) -> list[Cell]:
    """The cells of ``cells`` whose every chunk is stored."""
    return [c for c in cells if manifest["cells"].get(c.id, {}).get("complete")]


def find_cell(cells: list[Cell], kind: str, controller: str, case: int, timer: float | None = None) -> Cell | None:
    """The first cell of ``kind``, ``controller`` and ``case`` (and walling timer, unless None)."""
    for c in cells:
        if c.kind == kind and c.controller == controller and c.case == case and (
                timer is None or math.isclose(c.timer_s, timer)):
            return c
    return None


def sweep_levels(out: Path, cells: list[Cell], controller: str, tail: float
                 ) -> tuple[list[int], list[int], np.ndarray] | None:
    """(sizes A, sizes B, levels (len A, len B, 3)) of a controller's size sweep: per cell, the mean
    over runs of the settled level of coverage A, coverage B and mixing, as fractions."""
    sw = [c for c in cells if c.kind == SWEEP and c.controller == controller]
    if not sw:
        return None
    sa = sorted({c.robots_a for c in sw})
    sb = sorted({c.robots_b for c in sw})
    levels = np.full((len(sa), len(sb), 3), np.nan)
    for c in sw:
        _, vals = cell_array(out, c.id, HULL)
        levels[sa.index(c.robots_a), sb.index(c.robots_b)] = settled_level(vals, tail).mean(axis=0)
    return sa, sb, levels


__all__ = ["HULL", "LABELS", "complete_cells", "find_cell", "load_manifest", "settled_level", "sweep_levels"]
