"""The layout of a results directory and its readers.

Layout of ``DIR``::

    manifest.json                     config, plan, digest, policy, versions, commit, wall times
    cells/<cell id>/<chunk id>.parquet  tidy rows (one per replication and step) of one chunk
    cells/<cell id>/<chunk id>.json     the chunk's meta: what made it, its files' checksums, wall time
    cells/<cell id>/snapshot.npz        positions of replication 0 at the snapshot steps (grid cells)
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from swarmwall.errors import ExperimentError
from swarmwall.experiments.plan import Chunk
from swarmwall.io import MANIFEST, read_manifest

FORMAT = 1
CELLS = "cells"
SNAPSHOT = "snapshot.npz"


_CHUNK_FILE = re.compile(r"r\d{5,}-\d{5,}\.(parquet|json)")


def runner_file(name: str) -> bool:
    """Whether a file name under ``cells/<cell>/`` is one the runner writes: a chunk's Parquet or
    meta, the snapshot, or an atomic writer's temporary of one of them."""
    if name.startswith("."):
        inner = name[1:].rsplit(".", 2)[0]  # ".NAME.<random>.tmp" / ".NAME.<random>.npz"
        return runner_file(inner) and name.endswith((".tmp", ".npz"))
    return name == SNAPSHOT or _CHUNK_FILE.fullmatch(name) is not None


class OutputDir:
    """The files of one output directory (reading and writing)."""

    def __init__(self, root: Path):
        self.root = Path(root)

    @property
    def manifest_path(self) -> Path:
        return self.root / MANIFEST

    def cell_dir(self, cell_id: str) -> Path:
        return self.root / CELLS / cell_id

    def chunk_paths(self, chunk: Chunk) -> tuple[Path, Path]:
        d = self.cell_dir(chunk.cell.id)
        return d / f"{chunk.id}.parquet", d / f"{chunk.id}.json"

    def snapshot_path(self, cell_id: str) -> Path:
        return self.cell_dir(cell_id) / SNAPSHOT

    def read_manifest(self) -> dict[str, Any] | None:
        return read_manifest(self.root)


def read_cell(out: Path, cell_id: str, columns: list[str] | None = None) -> pa.Table:
    """All rows of one cell, sorted by (rep, step)."""
    d = OutputDir(out).cell_dir(cell_id)
    files = sorted(d.glob("r*.parquet"))
    if not files:
        raise ExperimentError(f"no results for cell {cell_id} in {out}")
    table = pa.concat_tables([pq.read_table(f, columns=columns) for f in files])
    if columns is None or ("rep" in columns and "step" in columns):
        table = table.sort_by([("rep", "ascending"), ("step", "ascending")])
    return table


def cell_array(out: Path, cell_id: str, names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(reps (R,), values (R, T + 1, len(names))) of one cell, from its Parquet files."""
    t = read_cell(out, cell_id, ["rep", "step", *names])
    reps = t.column("rep").to_numpy()
    steps = t.column("step").to_numpy()
    uniq = np.unique(reps)
    t1 = int(steps.max()) + 1
    if len(reps) != len(uniq) * t1 or not np.array_equal(steps, np.tile(np.arange(t1), len(uniq))):
        raise ExperimentError(f"cell {cell_id} in {out} has missing or duplicate rows")
    vals = np.stack([t.column(n).to_numpy().astype(np.float64) for n in names], axis=-1)
    return uniq, vals.reshape(len(uniq), t1, len(names))


def read_snapshot(out: Path, cell_id: str) -> dict[str, np.ndarray] | None:
    p = OutputDir(out).snapshot_path(cell_id)
    if not p.exists():
        return None
    with np.load(p) as z:
        return {k: z[k] for k in z.files}
