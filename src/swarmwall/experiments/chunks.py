"""Simulating one chunk of a plan (its replications of one cell) into a results table, and the
warm-up that compiles the kernels before the first timed chunk."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pyarrow as pa

from swarmwall.controllers import get_controller
from swarmwall.errors import ExperimentError
from swarmwall.experiments.plan import Chunk, Plan
from swarmwall.experiments.store import metrics_table
from swarmwall.simulation import Policy, Session


@dataclass
class ChunkResult:
    """What simulating a chunk produces; the driver writes it (executors never touch DIR)."""

    chunk: Chunk
    table: pa.Table
    snapshot: dict[str, np.ndarray] | None
    wall_s: float
    cpu_s: float | None = None  # CPU time of the simulating process (all its threads) and its children


def cpu_seconds() -> float:
    """CPU time so far of this process (every thread) and its waited-for children, s. The
    process's own part comes from ``time.process_time`` (nanosecond clock): ``os.times`` counts in
    clock ticks of 10 ms, which rounded a small chunk's CPU time to 0."""
    t = os.times()
    return time.process_time() + t.children_user + t.children_system


def simulate_chunk(plan: Plan, chunk: Chunk, policy: Policy | None,
                   progress: Callable[[int], None] | None = None) -> ChunkResult:
    """Simulate one chunk: tidy rows (label columns, rep, step, metrics) and, for the chunk holding
    replication 0 of a grid cell, positions of that replication at the plan's snapshot steps.

    ``progress(k)`` is called after every ``k`` steps of the chunk.
    """
    cell = chunk.cell
    cfg = cell.config(plan.base)
    if not get_controller(cell.controller).needs_policy:
        policy = None
    elif policy is None:
        raise ExperimentError(f"cell {cell.id} needs an RL policy")
    t0, c0 = time.perf_counter(), cpu_seconds()
    snapshot = None
    if chunk.has_snapshot:
        frames = plan.snapshot_frames(cell.steps)
        # Kept frames of the full run come from ``save_every``; step 1 (and any other early frame)
        # comes from a short run of replication 0 alone, which is the same trajectory because a
        # replication depends only on (seed, rep).
        late = [f for f in frames if f > 1]
        every = int(np.gcd.reduce(late)) if late else 0
        roll = Session(cfg, chunk.rep_ids, policy).run(save_every=every, progress=progress)
        kept = {int(t): roll.positions[0, j] for j, t in enumerate(roll.frames)} if every else {}
        early = [f for f in frames if f not in kept]
        if early:
            head = Session(cfg, np.array([chunk.start], np.int64), policy).run(max(max(early), 1), save_every=1)
            kept.update({int(t): head.positions[0, j] for j, t in enumerate(head.frames)})
        snapshot = {"steps": np.array(frames, np.int64),
                    "positions": np.stack([kept[f] for f in frames]).astype(np.float32),
                    "swarm": roll.swarm, "rep": np.int64(chunk.start)}
    else:
        roll = Session(cfg, chunk.rep_ids, policy).run(progress=progress)
    table = metrics_table(roll.metrics, roll.names, roll.reps, cell.labels())
    return ChunkResult(chunk, table, snapshot, time.perf_counter() - t0, cpu_seconds() - c0)


def warm_up(plan: Plan, chunks: list[Chunk], policy: Policy | None) -> None:
    """Compile / load the kernels of every controller among ``chunks`` (one step of one replication),
    so that the first chunk's wall time measures simulation, not JIT."""
    seen = set()
    for ch in chunks:
        if ch.cell.controller in seen:
            continue
        seen.add(ch.cell.controller)
        cell = replace(ch.cell, steps=2, reps=1)
        simulate_chunk(plan, Chunk(cell, 0, 1), policy)
