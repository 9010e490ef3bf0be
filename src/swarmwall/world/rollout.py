"""Many steps in one kernel call, for controllers that need no policy.

``rollout_kernel`` runs each replication row from its start step to the end of the block on one
thread, with no barrier between steps and no Python in the loop; the metrics of every step go into a
preallocated (B, T, M) array. Sensing picks the K nearest robots from Verlet candidate lists
(``spatial.neighbours``), which give exactly the robots the per-step search gives, so a block equals
``steps`` calls of ``step.sense`` + ``step.advance`` bit for bit (tests/test_rollout.py), with line of
sight too: the visible robots are picked from the sorted lists (``_visible_from_list``). A step's
extra metrics are completed after the next step's sensing (``finish_extras``; ``extras_later``
says where): its lists hold every pair the cluster links and contacts need, sorted by true
distance, and where a robot has K robots in range they are the knn_same metric's K nearest
(``_knn_from_sensing``), so only the other robots need an all-pairs search.
``rollout_kernel_wide`` is the same for few rows of many robots, parallel over robots within a step.
``run_block`` is the Python entry point.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numba import njit, prange

from swarmwall.controllers import RL_ID
from swarmwall.metrics.extra import GAP, KNN_SAME, N_CLUSTERS, N_CONTACTS, knn_frac_all_pairs, listed_extras
from swarmwall.spatial import neighbours
from swarmwall.world.obstacles import blocked
from swarmwall.world.params import KernelParams
from swarmwall.world.sensing import chunk_span, emit_readings, n_chunks, scratch, sense_grid, sense_robots, sense_row
from swarmwall.world.state import Readings, WorldState
from swarmwall.world.step import EXTRA_COL, N_METRICS, _launch, advance_row, advance_row_wide, wide_rows


@njit(inline="always", cache=True, error_model="numpy")
def _sense_listed(b, i, rep, seed, step, pos, heading, swarm, moving, p, lists, sc,
                  nbr, dist, aoa, same, mov, valid, knn_out):
    start, items, d2 = lists
    r2 = p.uwb_range * p.uwb_range
    best_d2, best_j, _ = sc
    cnt = neighbours.sort_robot(pos, b, i, start, items, d2, r2, best_d2, best_j)
    if knn_out.shape[0] > 0:
        knn_out[i] = _knn_from_sensing(i, swarm, best_j, cnt)
    if p.line_of_sight and p.obstacle_sides.shape[0] > 0:
        cnt = _visible_from_list(pos, b, i, start, items, d2, r2, p, best_d2, best_j)
    emit_readings(b, i, rep, seed, step, pos, heading, swarm, moving, p, sc, cnt,
                  nbr, dist, aoa, same, mov, valid)


@njit(inline="always", cache=True)
def _knn_from_sensing(i, swarm, best_j, cnt):
    """Robot ``i``'s knn_same fraction (``metrics.extra``) from the K nearest robots in range that
    the sensing chose (true distances, before loss, ties by index), or -1 when it chose fewer
    than K: then the K nearest of all may lie out of range. With K of them in range, every robot
    out of range is farther, so they are exactly the K nearest of all (knn == K)."""
    k = best_j.shape[0]
    if cnt < k:
        return -1.0
    mates = 0
    for s in range(k):
        mates += 1 if swarm[best_j[s]] == swarm[i] else 0
    return mates / k


@njit(cache=True)
def extras_later(p, n, extra, lists):
    """Whether the multi-step kernel completes each step's extra metrics after the next step's
    sensing, from its candidate lists (``finish_extras``), instead of the all-pairs pass: every
    metric, candidate lists, the all-pairs regime (N < ``p.grid_min``), knn == K, cluster and
    contact distances below the UWB range, and no line of sight (which can skip a near robot)."""
    los = p.line_of_sight and p.obstacle_sides.shape[0] > 0
    near = max(p.cluster_dist, 2.0 * p.radius + p.contact_tol) < p.uwb_range
    return extra and lists and n < p.grid_min and p.knn == p.k and near and not los


@njit(cache=True)
def later_buffers(n, later):
    """Scratch of ``finish_extras``: knn_out (N,) (empty unless ``later``), d2 (N,), parent (N,) int64."""
    return np.empty(n if later else 0), np.empty(n), np.empty(n, np.int64)


@njit(cache=True, error_model="numpy")
def finish_extras(b, pos, swarm, p, lists, knn_out, d2, parent, m):
    """The extra metrics of row ``b``'s last step that ``advance_row`` left to this (``later``)
    into ``m[b]``, after this step's ``sense_row_listed``: clusters, contacts and gap from its
    lists (``metrics.extra.listed_extras``); knn_same from ``knn_out`` (N,) as sensing left it, the
    fractions it could not give (-1) from all pairs (``d2`` (N,) scratch), then their mean in
    index order, as ``metrics.extra.extra_row`` takes it. ``parent`` (N,) int64 scratch."""
    n = pos.shape[1]
    r2 = p.uwb_range * p.uwb_range
    clusters, contacts, gap = listed_extras(pos, b, swarm, lists, r2, p.cluster_dist ** 2,
                                            (2.0 * p.radius + p.contact_tol) ** 2, parent)
    k = min(p.knn, n - 1)
    tot = 0.0
    for i in range(n):
        if knn_out[i] < 0.0:
            knn_out[i] = knn_frac_all_pairs(pos, b, i, swarm, k, d2) if k > 0 else 0.0
        tot += knn_out[i]
    m[b, EXTRA_COL + N_CLUSTERS] = clusters
    m[b, EXTRA_COL + KNN_SAME] = tot / n
    m[b, EXTRA_COL + N_CONTACTS] = contacts
    m[b, EXTRA_COL + GAP] = gap


@njit(cache=True, error_model="numpy")
def close_step(b, s, pos, swarm, p, later, lists, knn_out, d2, parent, m, cols, metrics_out, save_every, pos_out):
    """Step ``s`` of the block of row ``b``, once the next step has sensed: its extra metrics
    completed (``finish_extras``, when ``later``) and recorded (``record_step``)."""
    if later:
        finish_extras(b, pos, swarm, p, lists, knn_out, d2, parent, m)
    record_step(b, s, pos, m, cols, metrics_out, save_every, pos_out)


@njit(inline="always", cache=True, error_model="numpy")
def start_row(pos, b, p):
    """A row's sensing scratch for the multi-step kernels: ``sensing.scratch(K)``, ref (N, 2) and
    its candidate lists built from the positions now (``neighbours.build``)."""
    ref = np.empty((pos.shape[1], 2))
    return scratch(p.k), ref, neighbours.build(pos, b, p, neighbours.SKIN, ref)


@njit(inline="always", cache=True, error_model="numpy")
def sense_row_listed(b, rep, seed, step, pos, heading, swarm, moving, p, lists, ref, sc,
                     nbr, dist, aoa, same, mov, valid, knn_out):
    """Readings of every robot of row ``b`` from its candidate lists, rebuilt first (from the
    positions now, into ``ref``) when a robot may have crossed their skin; returns the lists.
    ``knn_out`` (N,), unless empty, receives each robot's ``_knn_from_sensing``."""
    if neighbours.needs_rebuild(pos, b, ref, neighbours.SKIN):
        lists = neighbours.build(pos, b, p, neighbours.SKIN, ref)
    _sense_robots(b, 0, pos.shape[1], rep, seed, step, pos, heading, swarm, moving, p, lists, sc,
                  nbr, dist, aoa, same, mov, valid, knn_out)
    return lists


# without reference counting: see world.step.decide_row
@njit(cache=True, error_model="numpy", _nrt=False)
def _sense_robots(b, lo, hi, rep, seed, step, pos, heading, swarm, moving, p, lists, sc,
                  nbr, dist, aoa, same, mov, valid, knn_out):
    """``_sense_listed`` for robots lo .. hi - 1 of row ``b``."""
    for i in range(lo, hi):
        _sense_listed(b, i, rep, seed, step, pos, heading, swarm, moving, p, lists, sc,
                      nbr, dist, aoa, same, mov, valid, knn_out)


@njit(cache=True, error_model="numpy")
def _visible_from_list(pos, b, i, start, items, d2, r2, p, best_d2, best_j):
    """The first K = len(best_d2) candidates of robot ``i`` (sorted by ``neighbours.sort_robot``)
    in range and in line of sight, into ``best_d2``/``best_j``; returns how many. The list holds
    every robot in range, so these are the K nearest visible ones, as ``sensing.select_robot``
    chooses."""
    k = best_d2.shape[0]
    cnt = 0
    for t in range(start[i], start[i + 1]):
        if cnt == k or d2[t] >= r2:
            break
        j = items[t]
        if blocked(pos[b, i, 0], pos[b, i, 1], pos[b, j, 0], pos[b, j, 1], p.obstacles, p.obstacle_sides):
            continue
        best_d2[cnt] = d2[t]
        best_j[cnt] = j
        cnt += 1
    return cnt


@njit(cache=True)
def step_buffers(nb, n):
    """Zero RL actions (B, N) and the step's metrics (B, N_METRICS)."""
    return np.zeros((nb, n), np.int8), np.zeros((nb, N_METRICS))


@njit(cache=True)
def record_step(b, s, pos, m, cols, metrics_out, save_every, pos_out):
    """Step ``s`` (0-based in the block) of row ``b``: its metric columns ``cols`` into
    ``metrics_out[b, s]``, and its positions into ``pos_out`` after every ``save_every`` steps."""
    for c in range(cols.shape[0]):
        metrics_out[b, s, c] = m[b, cols[c]]
    if save_every > 0 and (s + 1) % save_every == 0:
        f = (s + 1) // save_every - 1
        for i in range(pos.shape[1]):
            pos_out[b, f, i, 0] = pos[b, i, 0]
            pos_out[b, f, i, 1] = pos[b, i, 1]


@njit(parallel=True, cache=True, error_model="numpy")
def rollout_kernel(cid, reps, seed, step0, steps, pos, heading, vel, ctrl, timer, moving, still, swarm, target,
                   trips, p,
                   extra, lists, cols, metrics_out, save_every, pos_out, nbr, dist, aoa, same, mov, valid):
    """Advance every row ``steps`` steps in place (steps ``step0`` .. ``step0 + steps - 1``), one
    thread per row to the end of the block.

    Arrays as in ``WorldState``; ``cols`` (M,) int64 kernel metric columns to keep (see
    ``step.metric_columns``); ``metrics_out`` (B, steps, M) float64 receives step s's metrics at
    ``[:, s]``; ``pos_out`` (B, steps // save_every, N, 2) float32 the positions after every
    ``save_every`` steps (``save_every`` 0: none, ``pos_out`` may then be empty). The readings
    (B, N, K) arrays (as ``Readings``) are scratch, and hold the readings of the final state on
    return (what ``step.sense`` gives for it). ``lists`` False senses with the per-step search
    instead of candidate lists (same results; for benchmarks)."""
    nb, n = heading.shape
    actions, m = step_buffers(nb, n)
    later = extras_later(p, n, extra, lists)
    for b_ in prange(nb):
        b = np.int64(b_)  # prange's index is uint64: as int64, one compiled signature serves both loop kinds
        rep = reps[b]
        sc, ref, nl = start_row(pos, b, p)
        knn_out, d2, parent = later_buffers(n, later)
        for s in range(steps + 1):
            t = step0 + s
            if lists:
                nl = sense_row_listed(b, rep, seed, t, pos, heading, swarm, moving, p, nl, ref, sc,
                                      nbr, dist, aoa, same, mov, valid, knn_out)
            else:
                sense_row(b, rep, seed, t, pos, heading, swarm, moving, p, nbr, dist, aoa, same, mov, valid)
            if s > 0:  # the previous step's metrics are complete once this step has sensed
                close_step(b, s - 1, pos, swarm, p, later, nl, knn_out, d2, parent, m, cols, metrics_out, save_every,
                           pos_out)
            if s == steps:
                break  # the final state's readings stay in the buffers
            advance_row(cid, b, rep, seed, t, pos, heading, vel, ctrl, timer, moving, still, swarm, target, trips,
                        nbr, dist, aoa, same, mov, valid, actions, p, extra, m, later)


@njit(parallel=True, cache=True, error_model="numpy")
def _sense_row_wide(b, rep, seed, step, pos, heading, swarm, moving, p, lists, nl,
                    nbr, dist, aoa, same, mov, valid):
    """Readings of every robot of row ``b``, robots in parallel (chunks of ``sensing.ROBOT_CHUNK``)."""
    n = pos.shape[1]
    g = sense_grid(pos, b, p)
    for c in prange(n_chunks(n)):
        lo, hi = chunk_span(c, n)
        sc = scratch(p.k)
        if lists:
            _sense_robots(b, lo, hi, rep, seed, step, pos, heading, swarm, moving, p, nl, sc,
                          nbr, dist, aoa, same, mov, valid, np.empty(0))
        else:
            sense_robots(b, lo, hi, rep, seed, step, pos, heading, swarm, moving, p, g, sc,
                         nbr, dist, aoa, same, mov, valid)


@njit(cache=True, error_model="numpy")
def rollout_kernel_wide(cid, reps, seed, step0, steps, pos, heading, vel, ctrl, timer, moving, still, swarm,
                        target, trips, p, extra, lists, cols, metrics_out, save_every, pos_out,
                        nbr, dist, aoa, same, mov, valid):
    """``rollout_kernel`` for few rows of many robots: rows in turn, each step's per-robot parts in
    parallel (``step.advance_row_wide``), with the same results."""
    nb, n = heading.shape
    actions, m = step_buffers(nb, n)
    ref = np.empty((n, 2))
    for b in range(nb):
        rep = reps[b]
        nl = neighbours.build_wide(pos, b, p, neighbours.SKIN, ref)
        for s in range(steps + 1):
            t = step0 + s
            if lists and neighbours.needs_rebuild(pos, b, ref, neighbours.SKIN):
                nl = neighbours.build_wide(pos, b, p, neighbours.SKIN, ref)
            _sense_row_wide(b, rep, seed, t, pos, heading, swarm, moving, p, lists, nl,
                            nbr, dist, aoa, same, mov, valid)
            if s == steps:
                break
            advance_row_wide(cid, b, rep, seed, t, pos, heading, vel, ctrl, timer, moving, still, swarm,
                             target, trips, nbr, dist, aoa, same, mov, valid, actions, p, extra, m)
            record_step(b, s, pos, m, cols, metrics_out, save_every, pos_out)


def run_block(state: WorldState, p: KernelParams, controller_id: int, steps: int,
              metrics_out: np.ndarray | None = None, cols: np.ndarray | None = None, extra: bool = True,
              save_every: int = 0, positions_out: np.ndarray | None = None, readings_out: Readings | None = None,
              lists: bool = True, policy_kernel=None, policy_args: tuple = ()) -> WorldState:
    """The state ``steps`` steps after ``state`` (left unchanged), for a controller without a policy,
    or for RL with ``policy_kernel``: a kernel with ``rollout_kernel``'s arguments (``lists``
    excepted) followed by ``policy_args``, that decides inside the kernel (``rl.table_rollout``;
    rows of few robots only: ``wide_rows`` False).

    ``cols`` (M,) int: the kernel metric columns to keep (``[j for _, j in step.metric_columns(name)]``;
    default all ``N_METRICS``); ``metrics_out`` (B, steps, M) float64, if given, receives at ``[:, s]``
    the metrics of the block's step s (what ``step.advance`` returns for it); ``positions_out``
    (B, steps // save_every, N, 2) float32, if given with ``save_every`` > 0, the positions after
    every ``save_every`` steps of the block; ``readings_out`` (``Readings`` of the batch's shape), if
    given, the readings of the returned state (``sense`` of it). ``extra=False`` leaves the extra
    metrics 0.
    Equal bit for bit to ``steps`` calls of ``advance(s, sense(s, p), p, controller_id, extra=extra)``.
    """
    if (controller_id == RL_ID) != (policy_kernel is not None):
        raise ValueError("run_block runs RL only with a policy kernel, and a policy kernel only for RL")
    if steps < 0:
        raise ValueError(f"steps must be >= 0, got {steps}")
    nb, n = state.batch, state.n_robots
    cols = np.arange(N_METRICS, dtype=np.int64) if cols is None else np.ascontiguousarray(cols, np.int64)
    want = (nb, steps, cols.shape[0])
    out = metrics_out if metrics_out is not None and metrics_out.flags.c_contiguous else np.empty(want)
    if out.shape != want or out.dtype != np.float64:
        raise ValueError(f"metrics_out must be float64 of shape {want}, got {out.dtype} {out.shape}")
    frames = steps // save_every if save_every > 0 else 0
    pos_out = positions_out if positions_out is not None else np.empty((nb, frames, n, 2), np.float32)
    if save_every > 0 and (pos_out.shape != (nb, frames, n, 2) or pos_out.dtype != np.float32
                           or not pos_out.flags.c_contiguous):
        raise ValueError(f"positions_out must be C-contiguous float32 of shape {(nb, frames, n, 2)}")
    r = Readings.empty(nb, n, p.k) if readings_out is None else readings_out
    if r.nbr.shape != (nb, n, p.k):
        raise ValueError(f"readings_out must have shape {(nb, n, p.k)}, got {r.nbr.shape}")
    nxt = state.copy()
    wide = wide_rows(state, p)
    head = (np.int64(controller_id), nxt.reps, np.int64(state.seed), np.int64(state.step), np.int64(steps),
            nxt.pos, nxt.heading, nxt.vel, nxt.ctrl, nxt.timer, nxt.moving, nxt.still, nxt.swarm, nxt.target,
            nxt.trips, p, bool(extra))
    tail = (cols, out, np.int64(save_every), pos_out, r.nbr, r.dist, r.aoa, r.same, r.moving, r.valid)
    if policy_kernel is not None:
        if wide:
            raise ValueError("a policy kernel runs rows of few robots only (wide_rows is True)")
        _launch(policy_kernel, False, nb, *head, *tail, *policy_args)
    else:
        _launch(rollout_kernel_wide if wide else rollout_kernel, wide, nb, *head, bool(lists), *tail)
    if metrics_out is not None and out is not metrics_out:
        metrics_out[...] = out
    return replace(nxt, step=state.step + steps)
