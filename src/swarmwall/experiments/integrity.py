"""Verified reads of a results directory: every stored chunk proves it is whole and was made by
its plan before it is skipped by a rerun, drawn in a figure or counted in the report.

Atomic writes protect against our own crashes, not against a full disk, a copy interrupted by the
user, bit rot or a file copied in from elsewhere. So each chunk's meta records the size and
SHA-256 of its Parquet file (and of the cell's ``snapshot.npz`` for the chunk that writes it),
names its cell, chunk and replications, and records the digest and identity (the complete config
of its cell, seed included, its replications, the policy's fingerprint, the model revision) of
what made it. A chunk is usable only when all of these match the plan and the bytes on disk.

The manifest is bound to its plan the same way: its digest must be that of its own config, plan
and policy, so an edited manifest is refused rather than printed in a report. Every file is read
through a typed model (``swarmwall.records``): a wrong type or an out-of-range value is one line.

Directories written before checksums existed (metas without ``files``) cannot be verified: they
are reported as such, and a rerun recomputes their chunks (it never seals what it cannot check).
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field

from swarmwall import records
from swarmwall.config import MAX_REPS, MAX_STEPS, MAX_SWARM_SIZE, ConfigError, validate
from swarmwall.errors import ExperimentError, RecordError
from swarmwall.experiments.plan import (
    MAX_CHUNKS,
    Cell,
    Chunk,
    Plan,
    chunk_digest,
    chunk_identity,
    identity_difference,
    plan_digest_of,
)
from swarmwall.experiments.results import CELLS, SNAPSHOT, OutputDir
from swarmwall.io import MANIFEST
from swarmwall.records import Name, Record, Sha256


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


def file_problem(path: Path, rec: FileRecord | None) -> str | None:
    """Why ``path`` does not hold the bytes ``rec`` describes (None: it does)."""
    if rec is None:
        return "its meta holds no checksum of it"
    try:
        if path.is_symlink() or not path.is_file():
            return "missing" if not path.is_symlink() else "a symbolic link, not a file the runner wrote"
        size = path.stat().st_size
        if size != rec.bytes:
            return f"{size} bytes, its meta says {rec.bytes}"
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError as err:
        return f"unreadable ({err.strerror or err})"
    return None if h.hexdigest() == rec.sha256 else "checksum mismatch"


class FileRecord(Record):
    """Size and SHA-256 of a file, as a meta stores them."""

    bytes: int = Field(ge=0, le=1 << 50)
    sha256: Sha256


class ChunkFiles(Record):
    parquet: FileRecord
    snapshot: FileRecord | None = None


class ChunkIdentity(Record):
    """What made a chunk's rows (``plan.chunk_identity``)."""

    config: dict[str, Any]
    reps: tuple[Annotated[int, Field(ge=0, le=MAX_REPS)], Annotated[int, Field(ge=1, le=MAX_REPS)]]
    policy: str | None = None
    snapshot: list[Annotated[int, Field(ge=0, le=MAX_STEPS)]] | None = None
    model: int | None = None
    controller: dict[str, Any] | None = None
    metrics: list[dict[str, Any]] | None = None
    layout: dict[str, Any] | None = None


class ChunkMeta(Record):
    """``cells/<cell>/rAAAAA-BBBBB.json``: the chunk's place in its plan, what made it and its files
    (a meta without ``files`` was written before checksums existed)."""

    cell: Name
    chunk: Name
    reps: tuple[Annotated[int, Field(ge=0, le=MAX_REPS)], Annotated[int, Field(ge=1, le=MAX_REPS)]]
    digest: Sha256 | None = None
    identity: ChunkIdentity | None = None
    files: ChunkFiles | None = None
    wall_time_s: float | None = Field(None, ge=0)
    cpu_time_s: float | None = Field(None, ge=0)


class CellSpec(Record):
    """A cell of a stored plan (``plan.Cell``, or ``param_sweep.ParamCell`` with ``param``)."""

    kind: Literal["grid", "sweep", "param"]
    controller: Name
    case: int = Field(ge=1, le=10**6)
    timer_s: float = Field(ge=0, le=3600)
    robots_a: int = Field(ge=1, le=MAX_SWARM_SIZE)
    robots_b: int = Field(ge=1, le=MAX_SWARM_SIZE)
    reps: int = Field(ge=1, le=MAX_REPS)
    steps: int = Field(ge=1, le=MAX_STEPS)
    seed: int = Field(ge=0, lt=2**63)
    param: Annotated[str, Field(max_length=256)] | None = None
    value_json: Annotated[str, Field(max_length=4096)] | None = None

    def cell(self) -> Cell:
        from swarmwall.experiments.param_sweep import ParamCell

        fields = self.model_dump(exclude={"param", "value_json"})
        if self.param is None:
            return Cell(**fields)
        return ParamCell(**fields, param=self.param, value_json=self.value_json or "null")


class PlanSpec(Record):
    chunk_reps: int = Field(ge=1, le=MAX_REPS)
    snapshot_steps: list[Annotated[int, Field(ge=0, le=MAX_STEPS)]] = Field(max_length=1000)
    cells: list[CellSpec] = Field(max_length=MAX_CHUNKS)


class CellDone(Record):
    """A cell's entry in the manifest: which chunks are stored (with their wall times)."""

    complete: bool
    chunks: dict[str, Annotated[float, Field(ge=0)] | None]


class PolicySpec(Record):
    fingerprint: Annotated[str, Field(max_length=64)]


class Manifest(Record):
    """``manifest.json`` of a ``reproduce`` or ``sweep`` directory."""

    format: Literal[1]
    command: Name
    digest: Sha256
    seed: int = Field(ge=0, lt=2**63)
    config: dict[str, Any]
    plan: PlanSpec
    policy: PolicySpec | None = None
    cells: dict[str, CellDone]
    complete: bool
    created: str | None = None
    runs: list[dict[str, Any]] = Field(default_factory=list, max_length=100_000)


def chunk_problem(d: OutputDir, ch: Chunk, meta: ChunkMeta | str | None, digest: str,
                  identity: dict[str, Any]) -> str | None:
    """Why the stored chunk ``ch`` (its Parquet file, and the cell's snapshot when the chunk writes
    it) cannot be used, as ``"cells/<cell>/<file>: why"`` (None: it can). ``meta`` is its typed meta,
    None when missing, or the reason it could not be read; ``digest`` and ``identity`` are what
    this plan expects of the chunk (``plan.chunk_digest`` / ``chunk_identity``)."""
    where = f"{CELLS}/{ch.cell.id}"
    parquet, meta_path = d.chunk_paths(ch)
    if meta is None:
        return f"{where}/{meta_path.name}: missing"
    if isinstance(meta, str):
        return meta
    if meta.cell != ch.cell.id or meta.chunk != ch.id or list(meta.reps) != [ch.start, ch.stop]:
        return f"{where}/{meta_path.name}: names another cell or chunk"
    if meta.files is None:
        return (f"{where}/{meta_path.name}: written before checksums existed, so its rows cannot be "
                "verified (a rerun recomputes them)")
    if meta.digest != digest:
        diff = identity_difference(meta.identity, identity)
        if diff is not None:
            return f"{where}/{meta_path.name}: made by another configuration ({diff})"
    why = file_problem(parquet, meta.files.parquet)
    if why is not None:
        return f"{where}/{parquet.name}: {why}"
    if ch.has_snapshot:
        why = file_problem(d.snapshot_path(ch.cell.id), meta.files.snapshot)
        if why is not None:
            return f"{where}/{SNAPSHOT}: {why}"
    return None


def stored_meta(d: OutputDir, ch: Chunk) -> ChunkMeta | str | None:
    """The chunk's typed meta, None when missing, or why it cannot be read."""
    _, meta_path = d.chunk_paths(ch)
    try:
        return records.read(ChunkMeta, meta_path, f"{CELLS}/{ch.cell.id}/{meta_path.name}")
    except RecordError as err:
        return str(err)


def stored_plan(manifest: Manifest, raw: dict[str, Any]) -> Plan:
    """The plan a typed manifest describes, checked to be the one it was written for: its digest
    must be that of its own config, plan and policy as stored (an edited config, seed, plan or
    policy fingerprint fails), its seed that of its config, and its plan in the form the runner
    writes. RecordError naming the manifest otherwise."""
    fp = manifest.policy.fingerprint if manifest.policy is not None else None
    if plan_digest_of(raw["config"], raw["plan"], fp) != manifest.digest:
        raise RecordError(f"{MANIFEST}: its digest is not that of its config, plan and policy "
                          "(edited or damaged)")
    try:
        base = validate(manifest.config)
    except ConfigError as err:
        raise RecordError(f"{MANIFEST}: its config is not valid: {err}") from None
    if manifest.seed != base.run.seed:
        raise RecordError(f"{MANIFEST}: its seed {manifest.seed} is not its config's ({base.run.seed})")
    n_chunks = sum(-(-c.reps // manifest.plan.chunk_reps) for c in manifest.plan.cells)
    if n_chunks > MAX_CHUNKS:
        raise RecordError(f"{MANIFEST}: its plan has {n_chunks} chunks, more than any plan may ({MAX_CHUNKS})")
    try:
        plan = Plan(base, tuple(c.cell() for c in manifest.plan.cells), manifest.plan.chunk_reps,
                    tuple(manifest.plan.snapshot_steps))
    except ExperimentError as err:
        raise RecordError(f"{MANIFEST}: its plan cannot be read ({err})") from None
    if plan.to_dict() != raw["plan"]:
        raise RecordError(f"{MANIFEST}: its plan is not in the form swarmwall writes")
    return plan


def manifest_cells(manifest: dict[str, Any]) -> list[Cell]:
    """The cells of a results manifest's plan (grid, size-sweep or parameter-sweep cells)."""
    return [c.cell() for c in records.parse(Manifest, manifest, MANIFEST).plan.cells]


def load_manifest(root: Path) -> tuple[Manifest, Plan]:
    """The typed manifest of the results directory ``root`` and the plan it is bound to
    (:func:`stored_plan`); RecordError naming ``manifest.json`` when it is missing or is not one."""
    raw = records.load_json(Path(root) / MANIFEST, MANIFEST)
    if raw is None:
        raise RecordError(f"{MANIFEST}: missing")
    manifest = records.parse(Manifest, raw, MANIFEST)
    return manifest, stored_plan(manifest, raw)


def damaged_files(root: Path) -> list[str]:
    """Every damaged file of the results directory ``root``, as ``"relative/path: why"`` (empty:
    the manifest is bound to its plan, every chunk it lists is stored, and every stored chunk is
    whole and was made by that plan)."""
    root = Path(root)
    try:
        manifest, plan = load_manifest(root)
    except RecordError as err:
        return [str(err)]
    fp = manifest.policy.fingerprint if manifest.policy is not None else None
    d = OutputDir(root)
    out = []
    for cell in plan.cells:
        entry = manifest.cells.get(cell.id)
        if entry is None:
            out.append(f"{MANIFEST}: cell {cell.id} of its plan is not listed")
            continue
        chunks = plan.chunks(cell)
        known = {ch.id for ch in chunks}
        out += [f"{MANIFEST}: cell {cell.id} lists {c}, which is no chunk of its plan"
                for c in sorted(entry.chunks) if c not in known]
        for ch in chunks:
            parquet, meta_path = d.chunk_paths(ch)
            stored = any(p.exists() or p.is_symlink() for p in (parquet, meta_path))
            if ch.id not in entry.chunks and not stored:
                continue
            why = chunk_problem(d, ch, stored_meta(d, ch), chunk_digest(plan, ch, fp), chunk_identity(plan, ch, fp))
            if why is not None:
                out.append(why)
            elif ch.id not in entry.chunks:
                out.append(f"{MANIFEST}: cell {cell.id} does not list its stored chunk {ch.id}")
        if entry.complete != known.issubset(entry.chunks):
            out.append(f"{MANIFEST}: cell {cell.id} is marked {'complete' if entry.complete else 'incomplete'}, "
                       f"but {len(known & set(entry.chunks))} of its {len(known)} chunks are listed")
        # the readers take every chunk file of a cell: one that is no chunk of the plan would add rows
        cell_dir = d.cell_dir(cell.id)
        if cell_dir.is_dir() and not cell_dir.is_symlink():
            out += [f"{CELLS}/{cell.id}/{f.name}: not a chunk of the plan"
                    for f in sorted(cell_dir.glob("r*.parquet")) if f.stem not in known]
    if manifest.complete != all(e.complete for e in manifest.cells.values()):
        out.append(f"{MANIFEST}: marked {'complete' if manifest.complete else 'incomplete'}, unlike its cells")
    return out


def repair_hint(root: Path) -> str:
    """The command that repairs ``root``: the one that wrote it, with the same options."""
    try:
        raw = records.load_json(Path(root) / MANIFEST, MANIFEST)
    except RecordError:
        raw = None
    command = raw.get("command") if isinstance(raw, dict) else None
    command = command if command in ("reproduce", "sweep") else "reproduce"
    return (f"rerun `swarmwall {command} --out {root}` with the options that wrote it "
            "(it redoes only the damaged chunks)")


def check_readable(root: Path) -> None:
    """Raise ``ExperimentError`` (one line naming the damaged files and the repair) unless every
    result of ``root`` verifies."""
    bad = damaged_files(root)
    if bad:
        shown = "; ".join(bad[:3]) + (f"; and {len(bad) - 3} more" if len(bad) > 3 else "")
        raise ExperimentError(f"{root} is damaged ({len(bad)} file{'s' if len(bad) > 1 else ''}: {shown}); "
                              f"{repair_hint(root)}")
