"""One step of one row: decide -> move -> walls -> obstacles -> overlaps -> measure (the readings
come from the sense stage, ``kernel.sense``), and the Python entry points of single steps.

Each replication row is computed by one thread from its own counter-keyed
randomness, so a row's trajectory never depends on the batch or the thread count. Few rows of many
robots (``kernel.sense.wide_rows``) run ``advance_row_wide``, parallel over robots, with
bit-identical results. The kernels here call the controller through ``kernel.decide`` and are
specialised per controller (``kernel.specialise``, ``kernel.rollout.kernels``); the Python entry
points are in ``kernel.rollout``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from swarmwall.kernel.decide import decide_row
from swarmwall.kernel.measure import MEASURE, _extras_serial, _metrics_row, _other_gaps, _task_row
from swarmwall.metrics.extra import (
    GAP_CHUNKS,
    gap_chunk,
    gap_setup,
    knn_same_robot,
    metric_grid,
    pair_buffers,
    pair_finish,
    pair_scan_robot,
)
from swarmwall.world.physics import move_row, obstacles_row, resolve_overlaps, restore_inside, walls_row
from swarmwall.world.sensing import chunk_span, n_chunks


@njit(cache=True, error_model="numpy")
def _physics_row(b, pos, heading, vel, p, start):
    """Move, walls, obstacles, overlaps for row ``b``; ``start`` (N, 2) is the row's positions at
    the start of the step (where a robot left inside an obstacle is put back). The order, and why
    obstacles come twice: world/physics.py's docstring."""
    has_obstacles = p.obstacle_sides.shape[0] > 0
    move_row(b, pos, vel, p.dt)
    walls_row(b, pos, heading, vel, p.radius, p.arena)
    if has_obstacles:
        obstacles_row(b, pos, heading, vel, p.obstacles, p.obstacle_sides, p.radius, p.arena, True)
    resolve_overlaps(b, pos, p)
    if has_obstacles:
        restore_inside(b, pos, heading, vel, start, p.obstacles, p.obstacle_sides)


@njit(cache=True, error_model="numpy")
def advance_row(b, rep, seed, step, pos, heading, vel, ctrl, timer, moving, still, swarm, target, trips,
                nbr, dist, aoa, same, mov, valid, actions, p, cp, mp, extra, metrics, later=False):
    """Advance row ``b`` (replication ``rep``) one step in place from its readings; writes
    ``metrics[b]`` (the extra metrics only when ``extra``; with ``later`` those of
    ``kernel.measure.finish_extras`` as 0; the plug-in metrics, records ``mp``, from
    ``kernel.columns.PLUGIN_COL``). ``target`` and ``trips`` (B, N) are the task state
    (``WorldState``), changed only with a task."""
    vel0 = vel[b].copy()
    prev = pos[b].copy()
    moving0 = moving[b].copy()
    decide_row(b, 0, heading.shape[1], rep, seed, step, pos, heading, vel, vel0, ctrl, timer, moving, still,
               swarm, target, actions, nbr, dist, aoa, same, mov, valid, p, cp)
    _physics_row(b, pos, heading, vel, p, prev)
    knn_frac, clusters, contacts, gap = _extras_serial(b, pos, swarm, p, extra, later)
    _metrics_row(b, pos, prev, True, ctrl, swarm, p, extra, knn_frac, clusters, contacts, gap, metrics)
    MEASURE(b, pos, prev, heading, vel, ctrl, swarm, p, mp, metrics)
    _task_row(b, pos, swarm, moving, moving0, target, trips, p, metrics)


@njit(parallel=True, cache=True, error_model="numpy")
def advance_kernel(reps, seed, step, pos, heading, vel, ctrl, timer, moving, still, swarm, target, trips,
                   nbr, dist, aoa, same, mov, valid, actions, p, cp, mp, extra, metrics):
    """Advance every row one step in place, one thread per row. ``actions`` (B, N) int8 is read by
    controllers with a policy only; ``cp`` is the controller's parameter record, ``mp`` the tuple
    of the plug-in metrics' records; ``metrics`` (B, N_METRICS + len(mp)) receives the step's
    metrics (the extra ones only when ``extra``)."""
    for b_ in prange(heading.shape[0]):
        b = np.int64(b_)  # prange's index is uint64: as int64, one compiled signature serves both loop kinds
        advance_row(b, reps[b], seed, step, pos, heading, vel, ctrl, timer, moving, still, swarm, target,
                    trips, nbr, dist, aoa, same, mov, valid, actions, p, cp, mp, extra, metrics)


@njit(cache=True, error_model="numpy")
def advance_kernel_wide(reps, seed, step, pos, heading, vel, ctrl, timer, moving, still, swarm, target,
                        trips, nbr, dist, aoa, same, mov, valid, actions, p, cp, mp, extra, metrics):
    """``advance_kernel`` for few replications of many robots: rows in turn, each by
    ``advance_row_wide``."""
    for b in range(heading.shape[0]):
        advance_row_wide(b, reps[b], seed, step, pos, heading, vel, ctrl, timer, moving, still, swarm,
                         target, trips, nbr, dist, aoa, same, mov, valid, actions, p, cp, mp, extra, metrics)


@njit(parallel=True, cache=True, error_model="numpy")
def advance_row_wide(b, rep, seed, step, pos, heading, vel, ctrl, timer, moving, still, swarm, target, trips,
                     nbr, dist, aoa, same, mov, valid, actions, p, cp, mp, extra, metrics):
    """``advance_row`` with the per-robot parts (decisions, neighbour scans of the metrics) in
    parallel, the rest serial. Every robot's decision reads only the step's snapshot, every
    per-robot result has its own slot, and reductions are taken in index order, so the result is
    bit-identical to ``advance_row``'s whatever the thread count."""
    n = heading.shape[1]
    vel0 = vel[b].copy()
    prev = pos[b].copy()
    moving0 = moving[b].copy()
    for c in prange(n_chunks(n)):
        lo, hi = chunk_span(c, n)
        decide_row(b, lo, hi, rep, seed, step, pos, heading, vel, vel0, ctrl, timer, moving, still, swarm,
                   target, actions, nbr, dist, aoa, same, mov, valid, p, cp)
    _physics_row(b, pos, heading, vel, p, prev)
    knn_frac = np.zeros(n)
    clusters = 0
    contacts = 0
    gap = 0.0
    if extra:
        g = metric_grid(pos, b, p)
        links, nlinks, over, cont = pair_buffers(n)
        c2 = p.cluster_dist * p.cluster_dist
        k2 = (2.0 * p.radius + p.contact_tol) ** 2
        dtf, dmin = gap_setup(pos, b, swarm, g)
        bests = np.full(GAP_CHUNKS, np.inf)
        # one parallel region for all scans (each robot, then the gap chunks): fewer barriers
        for t_ in prange(n + GAP_CHUNKS):
            t = np.int64(t_)  # prange's index is uint64: as int64, one compiled signature serves both loop kinds
            if t < n:
                best_d2 = np.empty(p.knn)
                best_j = np.empty(p.knn, np.int64)
                knn_frac[t] = knn_same_robot(pos, b, t, swarm, g, best_d2, best_j)
                pair_scan_robot(pos, b, t, swarm, g, c2, k2, links, nlinks, over, cont)
            elif dmin >= 0:
                bests[t - n] = gap_chunk(pos, b, swarm, g, dtf, dmin, t - n)
        clusters, contacts = pair_finish(pos, b, swarm, g, c2, links, nlinks, over, cont)
        gap = _other_gaps(pos, b, swarm, g, p, np.sqrt(bests.min()))
    _metrics_row(b, pos, prev, True, ctrl, swarm, p, extra, knn_frac, clusters, contacts, gap, metrics)
    MEASURE(b, pos, prev, heading, vel, ctrl, swarm, p, mp, metrics)
    _task_row(b, pos, swarm, moving, moving0, target, trips, p, metrics)
