"""The sense stage: every robot's noisy readings of the K nearest robots in range.

Two routes give the same readings bit for bit: the per-step search (``world.sensing``: a cell list
or all pairs) and Verlet candidate lists (``spatial.neighbours``, reused across the steps of a
block while no robot has crossed their skin). ``Session.step`` and :func:`sense` take the per-step
search; the block loop (``kernel.rollout``) the candidate lists (unless asked not to, for
benchmarks). Rows of many robots with few rows (:func:`wide_rows`) are sensed robots in parallel
instead of rows in parallel, with the same results. The candidate lists also give the extra
metrics' neighbour searches for free (``kernel.measure``).
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

from swarmwall import runtime
from swarmwall.spatial import neighbours
from swarmwall.world.obstacles import blocked
from swarmwall.world.params import KernelParams
from swarmwall.world.sensing import (
    chunk_span,
    emit_readings,
    n_chunks,
    scratch,
    sense_grid,
    sense_kernel,
    sense_kernel_wide,
    sense_robots,
)
from swarmwall.world.state import Readings, WorldState

# Robots per row from which few rows (B < threads) run the robot-parallel kernels. Below it a
# parallel region holds too little work to pay for waking the other threads (docs/benchmarks.md).
# Numerical only: both kernels give the same bits.
WIDE_MIN = 2000

def wide_rows(state: WorldState, p: KernelParams) -> bool:
    """Few rows of many robots: parallelise over robots instead of rows."""
    return state.n_robots >= max(WIDE_MIN, p.grid_min) and state.batch < numba.get_num_threads()


def _launch(kernel, wide: bool, batch: int, *args) -> None:
    """Run a kernel under the thread policy of ``runtime.row_threads``."""
    with runtime.row_threads(batch, wide):
        kernel(*args)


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


# without reference counting: see kernel.decide.decide_row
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


def sense(state: WorldState, p: KernelParams) -> Readings:
    """This step's noisy readings of every robot (the snapshot all robots decide from)."""
    r = Readings.empty(state.batch, state.n_robots, p.k)
    wide = wide_rows(state, p)
    _launch(sense_kernel_wide if wide else sense_kernel, wide, state.batch,
            state.reps, np.int64(state.seed), np.int64(state.step), state.pos, state.heading,
            state.swarm, state.moving, p, r.nbr, r.dist, r.aoa, r.same, r.moving, r.valid)
    return r
