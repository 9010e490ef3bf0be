"""Run a :class:`~swarmwall.experiments.plan.Plan` into an output directory, resumably.

The directory's layout and readers are in ``experiments.results``, chunk simulation in
``experiments.chunks``, the RL policy's identity in ``experiments.policy_id``.

A chunk is written snapshot -> meta -> Parquet, each file atomically (temporary name + rename), and
counts as done only when its Parquet file exists and its meta's digest matches the plan. So a kill
at any instant loses at most the chunk being simulated, and a rerun redoes exactly that one. The
manifest is derived data (it is rebuilt from the chunk metas), so losing its last update loses
nothing.

Threads: the local executor runs one chunk at a time in this process; the numba kernels run the
chunk's replications in parallel on all cores, and the RL policy's torch inference runs between
kernel calls (never at the same time), so the two thread pools take turns instead of competing.
"""

from __future__ import annotations

import contextlib
import errno
import os
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Protocol

from swarmwall import records
from swarmwall.controllers import get_controller
from swarmwall.errors import RecordError
from swarmwall.experiments.chunks import ChunkResult, cpu_seconds
from swarmwall.experiments.integrity import (
    ChunkMeta,
    Manifest,
    chunk_problem,
    npz_bytes,
    record,
    stored_meta,
    stored_plan,
    table_bytes,
)
from swarmwall.experiments.plan import (
    Chunk,
    ExperimentError,
    Plan,
    chunk_digest,
    chunk_identity,
    config_diff,
    identity_difference,
    plan_digest,
)
from swarmwall.experiments.policy_id import PolicyLoader, default_policy_loader, policy_fingerprint, policy_info
from swarmwall.experiments.results import CELLS, FORMAT, MANIFEST, SNAPSHOT, OutputDir, runner_file
from swarmwall.io import atomic_write_bytes, check_dirs, dir_lock, git_commit, versions, write_json
from swarmwall.simulation import Policy


class Executor(Protocol):
    """Runs chunks and yields their results as they complete (in any order)."""

    name: str

    def run(self, plan: Plan, chunks: list[Chunk], policy: Policy | None,
            progress: ChunkProgress) -> Iterable[ChunkResult]: ...


class ChunkProgress:
    """Callbacks of a run; the default does nothing (the CLI draws rich bars)."""

    def start(self, plan: Plan, done: list[Chunk], pending: list[Chunk]) -> None: ...

    def rejected(self, items: list[str]) -> None:
        """Stored chunks that failed verification and are redone ("<chunk> of <cell> (why)")."""

    def chunk_started(self, chunk: Chunk) -> None: ...

    def steps(self, chunk: Chunk, k: int) -> None: ...

    def chunk_done(self, chunk: Chunk, wall_s: float) -> None: ...


def _write_failed(err: OSError, root: Path, n_done: int) -> ExperimentError:
    why = "the disk is full" if err.errno in (errno.ENOSPC, errno.EDQUOT) else (err.strerror or str(err))
    return ExperimentError(f"cannot write results to {root}: {why}; the {n_done} completed chunks are kept, "
                           "rerun the same command to resume")


class Runner:
    """Prepare an output directory for a plan, run what is missing, keep the manifest current."""

    def __init__(self, out: Path, plan: Plan, *, policy: Policy | None = None,
                 policy_loader: PolicyLoader | None = None, force: bool = False, command: str = "reproduce"):
        self.dir = OutputDir(out)
        self.plan = plan
        self.force = force
        self.command = command
        self.policy: Policy | None = None
        self.fingerprint: str | None = None
        if plan.needs_policy:
            # Loaded (and fingerprinted) before anything runs: a missing policy fails in a second.
            self.policy = policy if policy is not None else (policy_loader or default_policy_loader)(plan.base)
            self.fingerprint = policy_fingerprint(self.policy, plan.base.sensing.k)
        self.digest = plan_digest(plan, self.fingerprint)
        self._policy_info = policy_info(self.policy, plan.base.controller.policy) if self.policy else None
        self._walls: dict[tuple[str, str], float | None] = {}
        self._cpus: dict[tuple[str, str], float | None] = {}
        self._clock: tuple[float, float] | None = None  # (wall, CPU) when this invocation started running
        self._started = _now()
        # Timings are only comparable with the machine's load: other jobs share the cores.
        self._load = [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None
        self._commit = git_commit()
        self._versions = versions()
        self.chunk_digests = {(ch.cell.id, ch.id): chunk_digest(plan, ch, self.fingerprint)
                              for ch in plan.all_chunks()}
        self.identities = {(ch.cell.id, ch.id): chunk_identity(plan, ch, self.fingerprint)
                           for ch in plan.all_chunks()}
        self._compatible = False
        self.redone: list[str] = []
        """Stored chunks that failed verification and are simulated again ("<chunk> of <cell> (why)")."""

    # -- preparation ------------------------------------------------------------------------
    def prepare(self) -> tuple[list[Chunk], list[Chunk]]:
        """Check the directory against the plan; return (done, pending) chunks.

        Raises ExperimentError when DIR holds another configuration and ``force`` is off. With
        ``force``, stored chunks that still match are kept and everything else is removed.
        """
        root = self.dir.root
        for cell in self.plan.cells:  # never read or written through a link: refused before anything runs
            check_dirs(root, f"{CELLS}/{cell.id}")
        old = self._stored_manifest()
        ours = old is not None or not (root / CELLS).exists()
        if not ours and not self.force:
            # the manifest is derived data: a lost or damaged one is rebuilt when the chunks
            # themselves prove they are this plan's
            ours = any(self._usable(ch) for ch in self.plan.all_chunks())
            if not ours:
                raise ExperimentError(f"{root} holds cell results but no valid {MANIFEST}, and none of them "
                                      "belongs to this plan; use --force to overwrite")
        why = None if old is None else self.incompatibility(old)
        self._compatible = ours and why is None
        if why is not None and not self.force:
            raise ExperimentError(f"{root} holds results of a different configuration ({why}); rerun with "
                                  "--force to replace them, or choose another --out")
        try:
            root.mkdir(parents=True, exist_ok=True)
            self._clean(force=self.force)
            done, pending = [], []
            self.redone = []
            for ch in self.plan.all_chunks():
                meta = stored_meta(self.dir, ch)
                ok = self._usable(ch, meta, note=True)
                (done if ok else pending).append(ch)
                if ok:
                    self._walls[(ch.cell.id, ch.id)] = meta.wall_time_s
                    self._cpus[(ch.cell.id, ch.id)] = meta.cpu_time_s
            self.write_manifest(done, executor=None)
        except OSError as err:
            raise _write_failed(err, root, 0) from None
        return done, pending

    def incompatibility(self, old: dict[str, Any]) -> str | None:
        """Why a stored manifest's results cannot be continued by this plan (None: they can)."""
        if old.get("digest") == self.digest:
            return None
        diff = config_diff(old.get("config", {}), self.plan.base.to_dict())
        if diff:
            return "config differs in " + ", ".join(diff[:4]) + (" ..." if len(diff) > 4 else "")
        if old.get("plan") != self.plan.to_dict():
            return "different cells, replications, steps or chunking"
        if (old.get("policy") or {}).get("fingerprint") != self.fingerprint:
            return "different RL policy"
        return None

    def _stored_manifest(self) -> dict[str, Any] | None:
        """The stored manifest, or None when there is none or it is damaged: not a results manifest
        (``integrity.Manifest``), or not bound to its own plan (``integrity.stored_plan``: edited).
        A damaged one is rebuilt from the chunk metas, which are the record."""
        try:
            raw = records.load_json(self.dir.manifest_path, MANIFEST)
            if raw is None:
                return None
            stored_plan(records.parse(Manifest, raw, MANIFEST), raw)
        except RecordError:
            return None
        return raw

    def _reusable(self, ch: Chunk, meta: Any) -> bool:
        """Whether a stored meta is of this plan's chunk ``ch`` (its digest, or an identity with no
        difference from this plan's after the config schema grew)."""
        if not isinstance(meta, ChunkMeta):
            return False
        key = (ch.cell.id, ch.id)
        if meta.digest == self.chunk_digests[key]:
            return True
        return identity_difference(meta.identity, self.identities[key]) is None

    def _usable(self, ch: Chunk, meta: Any = False, note: bool = False) -> bool:
        """Whether the stored chunk ``ch`` may be skipped: its meta is this plan's and its files
        verify (``integrity.chunk_problem``). With ``note``, a stored chunk that fails is recorded
        in ``redone`` (it will be simulated again). A chunk that cannot be verified (a meta
        without checksums) is never usable: it is recomputed, never sealed."""
        if meta is False:
            meta = stored_meta(self.dir, ch)
        parquet, _ = self.dir.chunk_paths(ch)
        if meta is None and not parquet.exists() and not parquet.is_symlink():
            return False  # never written: simply pending
        key = (ch.cell.id, ch.id)
        why = chunk_problem(self.dir, ch, meta, self.chunk_digests[key], self.identities[key])
        if why is not None:
            if note:
                self.redone.append(f"{ch.id} of {ch.cell.id} ({why})")
            return False
        return True

    def _clean(self, force: bool) -> None:
        """Remove temporaries a kill left behind, and chunk files of a plan cell that are no chunk
        of the plan; with ``force``, also the runner's files of cells not in the plan and chunks
        whose digest no longer matches. Only names the runner writes are touched, symbolic links
        are never followed (a link is removed as a link, never descended into), and nothing
        outside ``DIR/cells`` is reached."""
        cells_root = self.dir.root / CELLS
        if cells_root.is_symlink() or not cells_root.is_dir():
            return
        wanted = {c.id: {ch.id: ch for ch in self.plan.chunks(c)} for c in self.plan.cells}
        for d in cells_root.iterdir():
            if d.is_symlink() or not d.is_dir():
                continue
            ours = [f for f in d.iterdir() if runner_file(f.name)]
            for f in ours:
                if f.name.startswith("."):  # an atomic writer's temporary
                    f.unlink(missing_ok=True)
            ours = [f for f in ours if not f.name.startswith(".")]
            if d.name not in wanted:
                if force:
                    for f in ours:
                        f.unlink(missing_ok=True)
                    with contextlib.suppress(OSError):  # kept when it holds files of others
                        d.rmdir()
                continue
            for f in ours:
                if f.name == SNAPSHOT:
                    continue
                ch = wanted[d.name].get(f.name.split(".")[0])
                if ch is None or (force and not f.is_symlink() and not self._reusable(ch, stored_meta(self.dir, ch))):
                    f.unlink(missing_ok=True)

    # -- running ----------------------------------------------------------------------------
    def run(self, executor: Executor, progress: ChunkProgress | None = None) -> dict[str, Any]:
        """Run every pending chunk with ``executor``; return the final manifest."""
        with self.lock():
            return self._run(executor, progress or ChunkProgress())

    def lock(self):
        """An exclusive lock on DIR for the whole run: two runs into one directory would each
        redo the other's chunks (harmless, the files are identical, but twice the work)."""
        return dir_lock(self.dir.root, "writing results")

    def _run(self, executor: Executor, progress: ChunkProgress) -> dict[str, Any]:
        self._clock = (time.perf_counter(), cpu_seconds())
        done, pending = self.prepare()
        if self.redone:
            progress.rejected(list(self.redone))
        # Cheap cells first: SM / CRW finish (and can be looked at) long before the RL cells, whose
        # network inference dominates the run time.
        pending.sort(key=lambda ch: (get_controller(ch.cell.controller).needs_policy, ch.cell.kind != "grid"))
        progress.start(self.plan, list(done), list(pending))
        n_done = len(done)
        try:
            for res in executor.run(self.plan, pending, self.policy, progress):
                self.write_chunk(res, executor.name)
                n_done += 1
                progress.chunk_done(res.chunk, res.wall_s)
                done.append(res.chunk)
                self.write_manifest(done, executor=executor.name)
        except OSError as err:
            raise _write_failed(err, self.dir.root, n_done) from None
        return self.write_manifest(done, executor=executor.name)

    def write_chunk(self, res: ChunkResult, executor: str) -> None:
        ch = res.chunk
        root = self.dir.root
        parquet, meta = self.dir.chunk_paths(ch)
        for p in (parquet, meta, self.dir.snapshot_path(ch.cell.id)):
            if p.is_symlink():  # damage at a name the runner owns: the link goes, its target is untouched
                p.unlink()
        data = table_bytes(res.table)
        files = {"parquet": record(data)}
        if res.snapshot is not None:
            snap = npz_bytes(res.snapshot)
            files["snapshot"] = record(snap)
            atomic_write_bytes(self.dir.snapshot_path(ch.cell.id), snap, root)
        write_json(meta, {"cell": ch.cell.id, "chunk": ch.id, "reps": [ch.start, ch.stop],
                          "digest": self.chunk_digests[(ch.cell.id, ch.id)], "rows": res.table.num_rows,
                          "identity": self.identities[(ch.cell.id, ch.id)], "files": files,
                          "wall_time_s": round(res.wall_s, 3), "cpu_time_s": _round(res.cpu_s),
                          "executor": executor}, root)
        atomic_write_bytes(parquet, data, root)
        self._walls[(ch.cell.id, ch.id)] = round(res.wall_s, 3)
        self._cpus[(ch.cell.id, ch.id)] = _round(res.cpu_s)

    def write_manifest(self, done: list[Chunk], executor: str | None) -> dict[str, Any]:
        old = self._stored_manifest() or {}
        now = _now()
        same = old.get("digest") == self.digest or self._compatible
        runs = old.get("runs", []) if same else []
        this = {"started": self._started, "executor": executor, "git_commit": self._commit,
                "versions": self._versions, "cpus": os.cpu_count(), "load_avg_at_start": self._load}
        if self._clock is not None:
            # This invocation's driver process, kernel warm-up included (chunk times exclude it).
            wall, cpu = time.perf_counter() - self._clock[0], cpu_seconds() - self._clock[1]
            this.update(wall_time_s=round(wall, 3), cpu_time_s=round(cpu, 3), cpu_utilisation=_ratio(cpu, wall))
        if runs and runs[-1].get("started") == this["started"]:
            runs[-1] = this
        else:
            runs.append(this)
        done_ids = {(ch.cell.id, ch.id) for ch in done}
        cells: dict[str, Any] = {}
        by_ctrl: dict[str, float] = {}
        parts: dict[str, dict[str, float]] = {}
        for cell in self.plan.cells:
            chunks, cpu, timed_wall = {}, 0.0, 0.0
            for ch in self.plan.chunks(cell):
                key = (cell.id, ch.id)
                if key in done_ids:
                    chunks[ch.id] = self._walls.get(key)
                    if self._cpus.get(key) is not None and chunks[ch.id] is not None:
                        cpu += self._cpus[key]
                        timed_wall += chunks[ch.id]
            wall = sum(w for w in chunks.values() if w is not None)
            complete = len(chunks) == len(self.plan.chunks(cell))
            cells[cell.id] = {"complete": complete, "wall_time_s": round(wall, 3), "cpu_time_s": round(cpu, 3),
                              "chunks": chunks}
            key = f"{cell.kind}/{cell.controller}"
            by_ctrl[key] = round(by_ctrl.get(key, 0.0) + wall, 3)
            p = parts.setdefault(key, {"cells": 0, "wall_time_s": 0.0, "cpu_time_s": 0.0, "timed_wall_s": 0.0})
            p["cells"] += complete  # cells done
            p["wall_time_s"] += wall
            p["cpu_time_s"] += cpu
            p["timed_wall_s"] += timed_wall
        manifest = {
            "format": FORMAT, "command": self.command, "digest": self.digest, "config": self.plan.base.to_dict(),
            "seed": self.plan.base.run.seed, "plan": self.plan.to_dict(),
            "policy": None if self.fingerprint is None else {
                "fingerprint": self.fingerprint, "source": self.plan.base.controller.policy or "shipped",
                "info": self._policy_info},
            "cells": cells, "wall_time_by_kind_controller_s": by_ctrl,
            # CPU time / wall time of each part's chunks (those stored with a CPU time: older
            # chunk files have none); 2.0 = both cores of a 2-core machine busy throughout.
            "parts": {k: {"cells": p["cells"], "wall_time_s": round(p["wall_time_s"], 3),
                          "cpu_time_s": round(p["cpu_time_s"], 3),
                          "cpu_utilisation": _ratio(p["cpu_time_s"], p["timed_wall_s"])}
                      for k, p in parts.items()},
            "complete": all(c["complete"] for c in cells.values()),
            "created": old.get("created", now) if same else now,
            "updated": now, "runs": runs,
        }
        write_json(self.dir.manifest_path, manifest)
        return manifest


def _round(x: float | None) -> float | None:
    return None if x is None else round(x, 3)


def _ratio(cpu: float, wall: float) -> float | None:
    return round(cpu / wall, 3) if wall > 0 else None


def _now() -> str:
    import datetime as _dt

    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


