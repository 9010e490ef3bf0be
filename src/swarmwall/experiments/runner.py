"""Run a :class:`~swarmwall.experiments.plan.Plan` into an output directory, resumably.

Layout of ``DIR``::

    manifest.json                     config, plan, digest, policy, versions, commit, wall times
    cells/<cell id>/<chunk id>.parquet  tidy rows (one per replication and step) of one chunk
    cells/<cell id>/<chunk id>.json     the chunk's digest and wall time
    cells/<cell id>/snapshot.npz        positions of replication 0 at the snapshot steps (grid cells)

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

import errno
import hashlib
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from swarmwall.config import Config
from swarmwall.controllers import get_controller
from swarmwall.experiments.plan import (
    Chunk,
    ExperimentError,
    Plan,
    chunk_digest,
    chunk_identity,
    config_diff,
    identity_matches,
    plan_digest,
)
from swarmwall.experiments.store import metrics_table
from swarmwall.io import git_commit, versions, write_json, write_npz, write_table
from swarmwall.simulation import Policy, run

FORMAT = 1
MANIFEST = "manifest.json"
CELLS = "cells"
SNAPSHOT = "snapshot.npz"
LOCK = ".lock"

PolicyLoader = Callable[[Config], Policy]


def default_policy_loader(cfg: Config) -> Policy:
    """The policy of ``cfg.controller.policy`` (None = the shipped one), via ``swarmwall.rl``.

    Any failure is an :class:`ExperimentError` saying how to proceed: RL cells never silently fall
    back to another controller.
    """
    try:
        from swarmwall.rl.policy import load_policy
    except ImportError as err:
        raise ExperimentError(
            f"the RL cells need the trained policy, but swarmwall.rl.policy cannot be imported ({err}); "
            "install the 'rl' extra, or leave RL out with --controllers sm,crw") from None
    try:
        return load_policy(cfg.controller.policy)
    except Exception as err:  # whatever the loader raises (its own errors included), one line
        which = cfg.controller.policy or "the shipped policy"
        raise ExperimentError(f"cannot load RL policy {which}: {err}; pass --policy PATH, or leave RL "
                              "out with --controllers sm,crw") from None


def policy_fingerprint(policy: Policy, k: int, n_obs: int = 512) -> str:
    """A behavioural digest of ``policy``: the hash of its greedy actions on fixed observations.

    It identifies the policy whatever it is (a checkpoint, an injected callable), so a DIR whose RL
    rows came from another policy is refused like any other changed config.
    """
    rng = np.random.Generator(np.random.PCG64(20251022))
    tokens = np.empty((1, n_obs, k, 3), np.float32)
    tokens[..., 0] = rng.uniform(0.0, 1.0, (1, n_obs, k))
    tokens[..., 1] = rng.uniform(-1.0, 1.0, (1, n_obs, k))
    tokens[..., 2] = rng.integers(0, 2, (1, n_obs, k))
    n_valid = rng.integers(0, k + 1, n_obs)
    mask = np.arange(k)[None, None, :] < n_valid[None, :, None]
    tokens[~mask] = 0.0
    actions = np.asarray(policy(tokens, mask)).astype(np.int64).reshape(-1)
    if actions.shape != (n_obs,):
        raise ExperimentError(f"the RL policy returned {actions.size} actions for {n_obs} robots")
    return hashlib.sha256(actions.tobytes()).hexdigest()[:16]


@dataclass
class ChunkResult:
    """What simulating a chunk produces; the driver writes it (executors never touch DIR)."""

    chunk: Chunk
    table: pa.Table
    snapshot: dict[str, np.ndarray] | None
    wall_s: float


def simulate_chunk(plan: Plan, chunk: Chunk, policy: Policy | None,
                   progress: Callable[[int], None] | None = None) -> ChunkResult:
    """Simulate one chunk: tidy rows (label columns, rep, step, metrics) and, for the chunk holding
    replication 0 of a grid cell, positions of that replication at the plan's snapshot steps.

    ``progress(k)`` is called after every ``k`` steps of the chunk.
    """
    cell = chunk.cell
    cfg = cell.config(plan.base)
    if not get_controller(cell.controller).needs_policy:
        policy = None  # simulation.run would otherwise evaluate it every step for nothing
    elif policy is None:
        raise ExperimentError(f"cell {cell.id} needs an RL policy")
    t0 = time.perf_counter()
    snapshot = None
    if chunk.has_snapshot:
        frames = plan.snapshot_frames(cell.steps)
        # Kept frames of the full run come from ``save_every``; step 1 (and any other early frame)
        # comes from a short run of replication 0 alone, which is the same trajectory because a
        # replication depends only on (seed, rep).
        late = [f for f in frames if f > 1]
        every = int(np.gcd.reduce(late)) if late else 0
        roll = run(cfg, reps=chunk.reps, policy=policy, save_every=every, progress=progress)
        kept = {int(t): roll.positions[0, j] for j, t in enumerate(roll.frames)} if every else {}
        early = [f for f in frames if f not in kept]
        if early:
            head = run(cfg.model_copy(update={"run": cfg.run.model_copy(update={"steps": max(max(early), 1)})}),
                       reps=np.array([chunk.start], np.int64), policy=policy, save_every=1)
            kept.update({int(t): head.positions[0, j] for j, t in enumerate(head.frames)})
        snapshot = {"steps": np.array(frames, np.int64),
                    "positions": np.stack([kept[f] for f in frames]).astype(np.float32),
                    "swarm": roll.swarm, "rep": np.int64(chunk.start)}
    else:
        roll = run(cfg, reps=chunk.reps, policy=policy, progress=progress)
    table = metrics_table(roll.metrics, roll.names, roll.reps, cell.labels())
    return ChunkResult(chunk, table, snapshot, time.perf_counter() - t0)


def warm_up(plan: Plan, chunks: list[Chunk], policy: Policy | None) -> None:
    """Compile / load the kernels of every controller among ``chunks`` (one step of one replication),
    so that the first chunk's wall time measures simulation, not JIT."""
    from dataclasses import replace

    seen = set()
    for ch in chunks:
        if ch.cell.controller in seen:
            continue
        seen.add(ch.cell.controller)
        cell = replace(ch.cell, steps=2, reps=1)
        simulate_chunk(plan, Chunk(cell, 0, 1), policy)


class Executor(Protocol):
    """Runs chunks and yields their results as they complete (in any order)."""

    name: str

    def run(self, plan: Plan, chunks: list[Chunk], policy: Policy | None,
            progress: Progress) -> Iterable[ChunkResult]: ...


class Progress:
    """Callbacks of a run; the default does nothing (the CLI draws rich bars)."""

    def start(self, plan: Plan, done: list[Chunk], pending: list[Chunk]) -> None: ...

    def chunk_started(self, chunk: Chunk) -> None: ...

    def steps(self, chunk: Chunk, k: int) -> None: ...

    def chunk_done(self, chunk: Chunk, wall_s: float) -> None: ...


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
        import json

        try:
            return json.loads(self.manifest_path.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as err:
            raise ExperimentError(f"cannot read {self.manifest_path}: {err}") from None

    def chunk_meta(self, chunk: Chunk) -> dict[str, Any] | None:
        import json

        parquet, meta = self.chunk_paths(chunk)
        if not parquet.exists():
            return None
        try:
            return json.loads(meta.read_text())
        except (OSError, ValueError):
            return None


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
        self._policy_info = _policy_info(self.policy, plan.base.controller.policy) if self.policy else None
        self._walls: dict[tuple[str, str], float | None] = {}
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

    # -- preparation ------------------------------------------------------------------------
    def prepare(self) -> tuple[list[Chunk], list[Chunk]]:
        """Check the directory against the plan; return (done, pending) chunks.

        Raises ExperimentError when DIR holds another configuration and ``force`` is off. With
        ``force``, stored chunks that still match are kept and everything else is removed.
        """
        root = self.dir.root
        old = self.dir.read_manifest()
        if old is None and (root / CELLS).exists() and not self.force:
            raise ExperimentError(f"{root} holds cell results but no {MANIFEST}; use --force to overwrite")
        why = None if old is None else self.incompatibility(old)
        self._compatible = old is not None and why is None
        if why is not None and not self.force:
            raise ExperimentError(f"{root} holds results of a different configuration ({why}); rerun with "
                                  "--force to replace them, or choose another --out")
        try:
            root.mkdir(parents=True, exist_ok=True)
            self._clean(force=self.force or old is None)
            done, pending = [], []
            for ch in self.plan.all_chunks():
                meta = self.dir.chunk_meta(ch)
                ok = self._reusable(ch, meta)
                if ok and ch.has_snapshot and not self.dir.snapshot_path(ch.cell.id).exists():
                    ok = False
                (done if ok else pending).append(ch)
                if ok:
                    self._walls[(ch.cell.id, ch.id)] = meta.get("wall_time_s")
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

    def _reusable(self, ch: Chunk, meta: dict[str, Any] | None) -> bool:
        if meta is None:
            return False
        key = (ch.cell.id, ch.id)
        if meta.get("digest") == self.chunk_digests[key]:
            return True
        return identity_matches(meta.get("identity"), self.identities[key])

    def _clean(self, force: bool) -> None:
        """Remove temporaries a kill left behind; with ``force``, also cells not in the plan and
        chunks whose digest no longer matches."""
        cells_root = self.dir.root / CELLS
        if not cells_root.exists():
            return
        wanted = {c.id: {ch.id: ch for ch in self.plan.chunks(c)} for c in self.plan.cells}
        for d in cells_root.iterdir():
            if not d.is_dir():
                continue
            for f in d.iterdir():
                if f.name.startswith("."):  # an atomic writer's temporary
                    f.unlink(missing_ok=True)
            if not force:
                continue
            if d.name not in wanted:
                for f in d.iterdir():
                    f.unlink()
                d.rmdir()
                continue
            for f in d.iterdir():
                stem = f.name.split(".")[0]
                if f.name == SNAPSHOT:
                    continue
                ch = wanted[d.name].get(stem)
                if ch is None:
                    f.unlink()
                    continue
                if not self._reusable(ch, self.dir.chunk_meta(ch)):
                    f.unlink(missing_ok=True)

    # -- running ----------------------------------------------------------------------------
    def run(self, executor: Executor, progress: Progress | None = None) -> dict[str, Any]:
        """Run every pending chunk with ``executor``; return the final manifest."""
        with self.lock():
            return self._run(executor, progress or Progress())

    def lock(self):
        """An exclusive lock on DIR for the whole run: two runs into one directory would each
        redo the other's chunks (harmless, the files are identical, but twice the work)."""
        import contextlib
        import fcntl

        @contextlib.contextmanager
        def held():
            try:
                self.dir.root.mkdir(parents=True, exist_ok=True)
                f = open(self.dir.root / LOCK, "a+")  # held open for the whole run
            except OSError as err:
                raise _write_failed(err, self.dir.root, 0) from None
            try:
                try:
                    fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    raise ExperimentError(f"another run is writing to {self.dir.root} (it holds {LOCK}); "
                                          "wait for it or choose another --out") from None
                yield
            finally:
                f.close()

        return held()

    def _run(self, executor: Executor, progress: Progress) -> dict[str, Any]:
        done, pending = self.prepare()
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
        parquet, meta = self.dir.chunk_paths(ch)
        parquet.parent.mkdir(parents=True, exist_ok=True)
        if res.snapshot is not None:
            write_npz(self.dir.snapshot_path(ch.cell.id), **res.snapshot)
        write_json(meta, {"cell": ch.cell.id, "chunk": ch.id, "reps": [ch.start, ch.stop],
                          "digest": self.chunk_digests[(ch.cell.id, ch.id)], "rows": res.table.num_rows,
                          "identity": self.identities[(ch.cell.id, ch.id)],
                          "wall_time_s": round(res.wall_s, 3), "executor": executor})
        write_table(parquet, res.table)
        self._walls[(ch.cell.id, ch.id)] = round(res.wall_s, 3)

    def write_manifest(self, done: list[Chunk], executor: str | None) -> dict[str, Any]:
        old = self.dir.read_manifest() or {}
        now = _now()
        same = old.get("digest") == self.digest or self._compatible
        runs = old.get("runs", []) if same else []
        this = {"started": self._started, "executor": executor, "git_commit": self._commit,
                "versions": self._versions, "cpus": os.cpu_count(), "load_avg_at_start": self._load}
        if runs and runs[-1].get("started") == this["started"]:
            runs[-1] = this
        else:
            runs.append(this)
        done_ids = {(ch.cell.id, ch.id) for ch in done}
        cells: dict[str, Any] = {}
        by_ctrl: dict[str, float] = {}
        for cell in self.plan.cells:
            chunks = {}
            for ch in self.plan.chunks(cell):
                if (cell.id, ch.id) in done_ids:
                    chunks[ch.id] = self._walls.get((cell.id, ch.id))
            wall = sum(w for w in chunks.values() if w is not None)
            complete = len(chunks) == len(self.plan.chunks(cell))
            cells[cell.id] = {"complete": complete, "wall_time_s": round(wall, 3), "chunks": chunks}
            key = f"{cell.kind}/{cell.controller}"
            by_ctrl[key] = round(by_ctrl.get(key, 0.0) + wall, 3)
        manifest = {
            "format": FORMAT, "command": self.command, "digest": self.digest, "config": self.plan.base.to_dict(),
            "seed": self.plan.base.run.seed, "plan": self.plan.to_dict(),
            "policy": None if self.fingerprint is None else {
                "fingerprint": self.fingerprint, "source": self.plan.base.controller.policy or "shipped",
                "info": self._policy_info},
            "cells": cells, "wall_time_by_kind_controller_s": by_ctrl,
            "complete": all(c["complete"] for c in cells.values()),
            "created": old.get("created", now) if same else now,
            "updated": now, "runs": runs,
        }
        write_json(self.dir.manifest_path, manifest)
        return manifest


def _now() -> str:
    import datetime as _dt

    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _policy_info(policy: Any, source: str | None) -> dict[str, Any]:
    """What identifies the policy beyond its fingerprint: its file and that file's sha256 when it
    came from ``swarmwall.rl`` (an injected callable has none)."""
    info: dict[str, Any] = {"class": type(policy).__name__}
    try:
        from swarmwall.rl.policy import GreedyPolicy, resolve_path

        if isinstance(policy, GreedyPolicy):
            path = resolve_path(source)
            info["file"] = str(path)
            info["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
            info["precision"] = policy.precision
    except Exception:  # informational only; the fingerprint is what the digest uses
        pass
    return info


# -- reading stored results ------------------------------------------------------------------------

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
