"""Verified reads of a results directory: every stored chunk proves it is whole and belongs to its
plan before it is skipped by a rerun, drawn in a figure or counted in the report.

Atomic writes protect against our own crashes, not against a full disk, a copy interrupted by the
user, bit rot or a file copied in from elsewhere. So each chunk's meta records the size and
SHA-256 of its Parquet file (and of the cell's ``snapshot.npz`` for the chunk that writes it), and
names its cell, chunk and replications; a chunk is usable only when all of these match the plan
and the bytes on disk.

Directories written before checksums existed (metas without ``files``) are verified by reading:
the Parquet file must parse, hold exactly the chunk's rows (every row's ``cell`` is the chunk's
cell, its replications and steps are the chunk's, in order) and a snapshot must load. The runner
then adds the checksums to the meta, so the next read is a plain checksum comparison.
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path
from typing import Any

import numpy as np

from swarmwall.experiments.plan import Cell, Chunk, Plan
from swarmwall.experiments.results import CELLS, SNAPSHOT, OutputDir
from swarmwall.io import MANIFEST, read_manifest


def record(data: bytes) -> dict[str, Any]:
    """What a meta stores about a file's bytes: size and SHA-256."""
    return {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def table_bytes(table) -> bytes:
    """A ``pyarrow.Table`` as zstd-compressed Parquet bytes (what ``io.write_table`` writes)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd")
    return sink.getvalue().to_pybytes()


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def file_problem(path: Path, rec: Any) -> str | None:
    """Why ``path`` does not hold the bytes ``rec`` describes (None: it does)."""
    if not isinstance(rec, dict) or not isinstance(rec.get("bytes"), int) or not isinstance(rec.get("sha256"), str):
        return "its meta holds no valid checksum of it"
    try:
        if path.is_symlink() or not path.is_file():
            return "missing" if not path.is_symlink() else "a symbolic link, not a file the runner wrote"
        size = path.stat().st_size
        if size != rec["bytes"]:
            return f"{size} bytes, its meta says {rec['bytes']}"
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError as err:
        return f"unreadable ({err.strerror or err})"
    return None if h.hexdigest() == rec["sha256"] else "checksum mismatch"


def legacy_problem(d: OutputDir, ch: Chunk) -> str | None:
    """For a meta without checksums: why the chunk's files do not hold exactly its rows."""
    import pyarrow.parquet as pq

    cell_id, start, stop, steps = ch.cell.id, ch.start, ch.stop, ch.cell.steps
    parquet = d.chunk_paths(ch)[0]
    try:
        if parquet.is_symlink():
            return "a symbolic link, not a file the runner wrote"
        t = pq.read_table(parquet, columns=["cell", "rep", "step"])
    except Exception as err:  # noqa: BLE001 - any failure to parse is damage
        return f"unreadable Parquet ({type(err).__name__})"
    n = (stop - start) * (steps + 1)
    if t.num_rows != n:
        return f"{t.num_rows} rows, the chunk has {n}"
    cells = set(t.column("cell").to_pylist())
    if cells != {cell_id}:
        return f"rows of another cell ({sorted(map(str, cells))[0]})"
    reps = np.repeat(np.arange(start, stop), steps + 1)
    stps = np.tile(np.arange(steps + 1), stop - start)
    if not (np.array_equal(t.column("rep").to_numpy(), reps) and np.array_equal(t.column("step").to_numpy(), stps)):
        return "rows of other replications or steps"
    if ch.has_snapshot:
        try:
            with np.load(d.snapshot_path(cell_id)) as z:
                z["positions"], z["steps"]
        except Exception as err:  # noqa: BLE001
            return f"unreadable {SNAPSHOT} ({type(err).__name__})"
    return None


def chunk_problem(d: OutputDir, ch: Chunk, meta: Any) -> str | None:
    """Why the stored chunk ``ch`` (its Parquet file, and the cell's snapshot when the chunk writes
    it) cannot be used, as ``"cells/<cell>/<file>: why"`` (None: it can). ``meta`` is its parsed
    JSON meta (None when missing or not JSON)."""
    where = f"{CELLS}/{ch.cell.id}"
    parquet, meta_path = d.chunk_paths(ch)
    if meta is None or not isinstance(meta, dict):
        return f"{where}/{meta_path.name}: {'missing or not JSON' if meta is None else 'not a JSON object'}"
    if meta.get("cell") != ch.cell.id or meta.get("chunk") != ch.id or meta.get("reps") != [ch.start, ch.stop]:
        return f"{where}/{meta_path.name}: names another cell or chunk"
    files = meta.get("files")
    if files is None:
        why = legacy_problem(d, ch)
        return None if why is None else f"{where}/{parquet.name}: {why}"
    if not isinstance(files, dict):
        return f"{where}/{meta_path.name}: no valid checksum record"
    why = file_problem(parquet, files.get("parquet"))
    if why is not None:
        return f"{where}/{parquet.name}: {why}"
    if ch.has_snapshot:
        why = file_problem(d.snapshot_path(ch.cell.id), files.get("snapshot"))
        if why is not None:
            return f"{where}/{SNAPSHOT}: {why}"
    return None


def read_meta(path: Path) -> Any:
    """The parsed JSON of a chunk meta, or None when missing or not JSON."""
    import json

    try:
        if path.is_symlink():
            return None
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def manifest_problem(manifest: Any) -> str | None:
    """Why a parsed ``manifest.json`` is not a results manifest (None: it is)."""
    if not isinstance(manifest, dict):
        return "not a JSON object"
    plan = manifest.get("plan")
    if (not isinstance(plan, dict) or not isinstance(plan.get("cells"), list)
            or not isinstance(plan.get("chunk_reps"), int) or not isinstance(manifest.get("cells"), dict)
            or not isinstance(manifest.get("config"), dict)):
        return "not a results manifest (no plan, cells or config)"
    return None


def manifest_cells(manifest: dict[str, Any]) -> list[Cell]:
    """The cells of a results manifest's plan (grid, size-sweep or parameter-sweep cells)."""
    from swarmwall.experiments.param_sweep import ParamCell

    return [ParamCell(**c) if "param" in c else Cell(**c) for c in manifest["plan"]["cells"]]


def damaged_files(root: Path) -> list[str]:
    """Every damaged file of the results directory ``root``, as ``"relative/path: why"`` (empty:
    every chunk the manifest lists as done is whole and belongs to its plan)."""
    root = Path(root)
    try:
        manifest = read_manifest(root)
    except Exception:  # noqa: BLE001 - unreadable or not JSON
        return [f"{MANIFEST}: unreadable or not JSON"]
    if manifest is None:
        return [f"{MANIFEST}: missing"]
    why = manifest_problem(manifest)
    if why is not None:
        return [f"{MANIFEST}: {why}"]
    try:
        cells = manifest_cells(manifest)
        # chunking a stored plan needs only its cells and chunk size, not its base config
        plan = Plan(None, tuple(cells), manifest["plan"]["chunk_reps"])  # type: ignore[arg-type]
    except Exception:  # noqa: BLE001
        return [f"{MANIFEST}: its plan cannot be read"]
    d = OutputDir(root)
    out = []
    for cell in cells:
        done = (manifest["cells"].get(cell.id) or {}).get("chunks") or {}
        if not isinstance(done, dict):
            out.append(f"{MANIFEST}: cell {cell.id} has no chunk list")
            continue
        for ch in plan.chunks(cell):
            if ch.id in done:
                why = chunk_problem(d, ch, read_meta(d.chunk_paths(ch)[1]))
                if why is not None:
                    out.append(why)
        # the readers take every chunk file of a cell: one that is no chunk of the plan would add rows
        known = {ch.id for ch in plan.chunks(cell)}
        cell_dir = d.cell_dir(cell.id)
        if cell_dir.is_dir() and not cell_dir.is_symlink():
            out += [f"{CELLS}/{cell.id}/{f.name}: not a chunk of the plan"
                    for f in sorted(cell_dir.glob("r*.parquet")) if f.stem not in known]
    return out


def repair_hint(root: Path) -> str:
    """The command that repairs ``root``: the one that wrote it, with the same options."""
    try:
        manifest = read_manifest(root)
        command = manifest.get("command", "reproduce") if isinstance(manifest, dict) else "reproduce"
    except Exception:  # noqa: BLE001
        command = "reproduce"
    return (f"rerun `swarmwall {command} --out {root}` with the options that wrote it "
            "(it redoes only the damaged chunks)")


def check_readable(root: Path) -> None:
    """Raise ``ExperimentError`` (one line naming the damaged files and the repair) unless every
    result of ``root`` verifies."""
    from swarmwall.errors import ExperimentError

    bad = damaged_files(root)
    if bad:
        shown = "; ".join(bad[:3]) + (f"; and {len(bad) - 3} more" if len(bad) > 3 else "")
        raise ExperimentError(f"{root} is damaged ({len(bad)} file{'s' if len(bad) > 1 else ''}: {shown}); "
                              f"{repair_hint(root)}")
