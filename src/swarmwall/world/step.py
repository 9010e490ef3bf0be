"""The step: sense -> decide -> move -> walls -> obstacles -> overlaps -> metrics, batched over replications.

Pure functions over :class:`WorldState`: ``sense(state, p)`` gives this step's readings (what the
RL policy observes), ``advance(state, readings, p, controller, actions)`` returns the next state and
the step's metrics; ``step`` does both. Each replication row is computed by one thread from its own
counter-keyed randomness, so a row's trajectory never depends on the batch or the thread count.

Metric columns (fractions, not percent): the hull metrics, then ``MAX_STATES`` columns counting the
robots in each controller state code (named per controller by :func:`metric_names`), then from
``SWARM_COL`` the hull metrics of worlds of more than two swarms (coverage_c, coverage_d, mixing_max;
reported only there, so two-swarm runs keep exactly their columns), then the extra metrics of
``metrics.extra`` from column ``EXTRA_COL`` to the end. With more than two swarms ``mixing`` is the mean, and
``mixing_max`` the maximum, of the mixing ratio over the pairs of present swarms (docs/model.md).
Few rows of many robots (B < threads, N >= ``WIDE_MIN``) run the ``*_wide`` kernels, parallel over
robots, with bit-identical results.
"""

from __future__ import annotations

from dataclasses import replace

import numba
import numpy as np
from numba import njit, prange

from swarmwall import runtime
from swarmwall.controllers import (
    CRW_ID,
    MAX_STATES,
    MINIMAL_ID,
    POTENTIAL_ID,
    RL_ID,
    SM_ID,
    crw,
    get_controller,
    minimal,
    potential,
    rl,
    sm,
)
from swarmwall.controllers.behaviours import OTHER, any_within
from swarmwall.metrics.extra import (
    EXTRA_METRICS,
    GAP_CHUNKS,
    all_pairs_extras,
    count_stationary,
    extra_row,
    gap_chunk,
    gap_setup,
    hull_overlap,
    hull_overlap_pairs,
    knn_same_robot,
    metric_grid,
    pair_buffers,
    pair_counts,
    pair_finish,
    pair_scan_robot,
    swarm_gap,
)
from swarmwall.metrics.hull import (
    make_pair_scratch,
    make_scratch,
    mixing_summary,
    swarm_hull_metrics,
    swarm_pair_metrics,
)
from swarmwall.world.params import TASK_NONE, KernelParams
from swarmwall.world.physics import move_row, obstacles_row, resolve_overlaps, restore_inside, walls_row
from swarmwall.world.sensing import chunk_span, n_chunks, sense_kernel, sense_kernel_wide, wrap_angle
from swarmwall.world.state import MAX_SWARMS, SWARM_LETTERS, Readings, WorldState
from swarmwall.world.task import N_TASK, TASK_METRICS, arrivals_row, beacon_bearing, task_metrics_row

HULL_METRICS = ("coverage_a", "coverage_b", "mixing")
SWARM_COL = len(HULL_METRICS) + MAX_STATES  # the hull metrics of swarms C, D and mixing_max follow the state counts
SWARM_METRICS = tuple(f"coverage_{c}" for c in SWARM_LETTERS[2:MAX_SWARMS]) + ("mixing_max",)
MIXING_MAX_COL = SWARM_COL + MAX_SWARMS - 2
TASK_COL = SWARM_COL + len(SWARM_METRICS)  # then the task metrics (world.task)
EXTRA_COL = TASK_COL + N_TASK  # then the extra metrics, to the end
N_METRICS = EXTRA_COL + len(EXTRA_METRICS)


def metric_columns(controller: str, extra: bool = True, n_swarms: int = 2,
                   task: bool = False) -> list[tuple[str, int]]:
    """(name, column of the kernel's metrics array) of every metric reported for ``controller`` in
    a world of ``n_swarms`` swarms: the hull metrics, ``n_<state>`` for each of its states, then
    (with ``extra``) the extra metrics (``metrics.extra``), then (more than two swarms only)
    coverage_c, coverage_d of the swarms there are and mixing_max, then (with ``task``) the task
    metrics of ``world.task`` (trips of the swarms there are). The one map from names to the
    kernel's columns."""
    states = get_controller(controller).states
    cols = [(name, j) for j, name in enumerate(HULL_METRICS)]
    cols += [(f"n_{s}", len(HULL_METRICS) + c) for c, s in enumerate(states)]
    if extra:
        cols += [(name, EXTRA_COL + j) for j, name in enumerate(EXTRA_METRICS)]
    if n_swarms > 2:
        cols += [(SWARM_METRICS[j], SWARM_COL + j) for j in range(n_swarms - 2)]
        cols += [("mixing_max", MIXING_MAX_COL)]
    if task:
        cols += [(name, TASK_COL + j) for j, name in enumerate(TASK_METRICS)
                 if not name.startswith("trips_") or j < n_swarms]
    return cols


def hull_metric_names(n_swarms: int = 2) -> list[str]:
    """The hull metrics of a world of ``n_swarms`` swarms, in table order: coverage_a, coverage_b,
    (coverage_c, coverage_d,) mixing (, mixing_max)."""
    names = [f"coverage_{c}" for c in SWARM_LETTERS[:n_swarms]] + ["mixing"]
    return names + ["mixing_max"] if n_swarms > 2 else names


def metric_label(name: str) -> str:
    """A metric's name for tables: "coverage_a" -> "coverage A", "mixing_max" -> "mixing max"."""
    head, _, tail = name.partition("_")
    return f"{head} {tail.upper() if len(tail) == 1 else tail}" if tail else head


def metric_names(controller: str) -> list[str]:
    return [name for name, _ in metric_columns(controller)]


@njit(cache=True, error_model="numpy")
def _hull_row(b, pos, swarm, n_swarms, arena_area, metrics):
    """The hull metrics of row ``b`` into ``metrics[b]``; returns its hull overlap (``metrics.extra``)."""
    n = pos.shape[1]
    if n_swarms == 2:
        ca, cb, mx = swarm_hull_metrics(pos[b], swarm, arena_area, make_scratch(n))
        metrics[b, 0] = ca
        metrics[b, 1] = cb
        metrics[b, 2] = mx
        return hull_overlap(ca, cb, mx)
    cov = np.empty(n_swarms)
    mix = np.empty((n_swarms, n_swarms))
    swarm_pair_metrics(pos[b], swarm, n_swarms, arena_area, make_pair_scratch(n, n_swarms), cov, mix)
    mean, top = mixing_summary(mix, n_swarms)
    metrics[b, 0] = cov[0]
    metrics[b, 1] = cov[1]
    metrics[b, 2] = mean
    for s in range(2, n_swarms):
        metrics[b, SWARM_COL + s - 2] = cov[s]
    metrics[b, MIXING_MAX_COL] = top
    return hull_overlap_pairs(cov, mix, n_swarms)


@njit(inline="always", cache=True, error_model="numpy")
def _decide_robot(cid, b, i, rep, seed, step, pos, heading, vel, vel0, ctrl, timer, moving, still, swarm, target,
                  actions, nbr, dist, aoa, same, mov, valid, p):
    """Robot ``i`` of row ``b`` decides from its readings (and its task beacon) and sets its state,
    heading and velocity. ``vel0`` (N, 2) is the row's velocities at the start of the step (read by
    ``potential``); ``pos`` is only read for the beacon's bearing."""
    h0 = heading[b, i]
    beacon = beacon_bearing(b, i, rep, seed, step, pos, heading, swarm, target, p)
    vx = 0.0
    vy = 0.0
    if cid == SM_ID:
        st, tm, h, v = sm.decide(b, i, rep, seed, step, h0, beacon, ctrl[b, i], timer[b, i],
                                 dist, aoa, same, mov, valid, p)
        bit = 1 if st == sm.MOVING else 0
    elif cid == RL_ID:
        st, tm, h, v = rl.decide(b, i, rep, seed, step, h0, beacon, ctrl[b, i], timer[b, i], actions[b, i],
                                 dist, aoa, same, mov, valid, p)
        bit = 0 if st == rl.STANDSTILL else 1
    elif cid == POTENTIAL_ID:
        vx, vy = potential.decide(b, i, h0, beacon, vel0, nbr, dist, aoa, same, valid, p)
        v = np.sqrt(vx * vx + vy * vy)
        h = np.arctan2(vy, vx) if v > 0.0 else h0
        st = potential.MOVING
        tm = 0
        bit = 1 if v > 0.0 else 0
    elif cid == MINIMAL_ID:
        st, h, v = minimal.decide(b, i, h0, dist, aoa, same, valid, p)
        tm = 0
        bit = 1 if v != 0.0 else 0
    else:
        st, h, v = crw.decide(b, i, rep, seed, step, h0, beacon, dist, aoa, valid, p)
        tm = 0
        bit = 1
    h = wrap_angle(h)
    ctrl[b, i] = st
    timer[b, i] = tm
    heading[b, i] = h
    moving[b, i] = bit
    if cid == POTENTIAL_ID:
        vel[b, i, 0] = vx
        vel[b, i, 1] = vy
    elif v != 0.0:
        vel[b, i, 0] = v * np.cos(h)
        vel[b, i, 1] = v * np.sin(h)
    else:
        vel[b, i, 0] = 0.0
        vel[b, i, 1] = 0.0
    if v == 0.0 and not any_within(b, i, dist, same, valid, OTHER, p.safe_dist, False, mov):
        still[b, i] += 1
    else:
        still[b, i] = 0


# Per-robot loops run without the runtime's reference counting (``_nrt=False``: they allocate
# nothing): every array an inlined helper takes is otherwise counted up and down atomically on
# each call, per robot, which cost more than many of the helpers' own work (docs/benchmarks.md).
@njit(cache=True, error_model="numpy", _nrt=False)
def decide_row(cid, b, lo, hi, rep, seed, step, pos, heading, vel, vel0, ctrl, timer, moving, still, swarm, target,
               actions, nbr, dist, aoa, same, mov, valid, p):
    """Robots lo .. hi - 1 of row ``b`` decide (``_decide_robot``); ``vel0`` (N, 2) as there."""
    for i in range(lo, hi):
        _decide_robot(cid, b, i, rep, seed, step, pos, heading, vel, vel0, ctrl, timer, moving, still, swarm,
                      target, actions, nbr, dist, aoa, same, mov, valid, p)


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
def _metrics_row(b, pos, prev, has_prev, ctrl, swarm, p, extra, knn_frac, clusters, contacts, gap, metrics):
    """Hull metrics, state counts and (when ``extra``) the extra metrics of row ``b``. ``prev``
    (N, 2) is the row's positions before the step; ``knn_frac`` (N,) from ``knn_same_robot``."""
    n = pos.shape[1]
    overlap = _hull_row(b, pos, swarm, p.n_swarms, p.arena * p.arena, metrics)
    for c in range(MAX_STATES):
        metrics[b, 3 + c] = 0.0
    for i in range(n):
        metrics[b, 3 + ctrl[b, i]] += 1.0
    if extra:
        still = count_stationary(pos, prev, b, p.stationary_frac * p.speed * p.dt) if has_prev else 0
        extra_row(b, pos, swarm, knn_frac, clusters, contacts, gap, p, overlap, still, metrics, EXTRA_COL)


@njit(cache=True, error_model="numpy")
def _extras_serial(b, pos, swarm, p, extra, later=False):
    """(knn_frac (N,), clusters, contacts, gap) of row ``b`` computed by one thread; with
    ``later`` all four are left 0, for the caller to fill in (``world.rollout``, from the next
    step's sensing)."""
    n = pos.shape[1]
    knn_frac = np.zeros(n)
    if not extra or later:
        return knn_frac, 0, 0, 0.0
    if n < p.grid_min:
        clusters, contacts, gap = all_pairs_extras(pos, b, swarm, p.knn, p.cluster_dist ** 2,
                                                   (2.0 * p.radius + p.contact_tol) ** 2, knn_frac)
        return knn_frac, clusters, contacts, gap
    g = metric_grid(pos, b, p)
    best_d2 = np.empty(p.knn)
    best_j = np.empty(p.knn, np.int64)
    for i in range(n):
        knn_frac[i] = knn_same_robot(pos, b, i, swarm, g, best_d2, best_j)
    clusters, contacts = pair_counts(pos, b, swarm, g, p.cluster_dist, 2.0 * p.radius + p.contact_tol)
    return knn_frac, clusters, contacts, _other_gaps(pos, b, swarm, g, p, swarm_gap(pos, b, swarm, g))


@njit(cache=True, error_model="numpy")
def _other_gaps(pos, b, swarm, g, p, gap):
    """``gap`` (swarm A to the others) lowered to the smallest gap from swarms B, C, ... to the
    others: every pair of different swarms has one of swarms 0..S-2 in it."""
    for label in range(1, p.n_swarms - 1):
        gap = min(gap, swarm_gap(pos, b, swarm, g, label))
    return gap


@njit(cache=True, error_model="numpy")
def _task_row(b, pos, swarm, moving, moving0, target, trips, p, metrics):
    """The task's part of a step of row ``b`` after its physics: arrivals and the task metrics."""
    if p.task_kind != TASK_NONE:
        arrivals_row(b, pos, swarm, target, trips, p)
        task_metrics_row(b, swarm, trips, moving, moving0, True, metrics, TASK_COL)


@njit(cache=True, error_model="numpy")
def advance_row(cid, b, rep, seed, step, pos, heading, vel, ctrl, timer, moving, still, swarm, target, trips,
                nbr, dist, aoa, same, mov, valid, actions, p, extra, metrics, later=False):
    """Advance row ``b`` (replication ``rep``) one step in place from its readings; writes
    ``metrics[b]`` (the extra metrics only when ``extra``; with ``later`` those of
    ``world.rollout.finish_extras`` as 0). ``target`` and ``trips`` (B, N) are the task state (``WorldState``),
    changed only with a task."""
    vel0 = vel[b].copy()
    prev = pos[b].copy()
    moving0 = moving[b].copy()
    decide_row(cid, b, 0, heading.shape[1], rep, seed, step, pos, heading, vel, vel0, ctrl, timer, moving, still,
               swarm, target, actions, nbr, dist, aoa, same, mov, valid, p)
    _physics_row(b, pos, heading, vel, p, prev)
    knn_frac, clusters, contacts, gap = _extras_serial(b, pos, swarm, p, extra, later)
    _metrics_row(b, pos, prev, True, ctrl, swarm, p, extra, knn_frac, clusters, contacts, gap, metrics)
    _task_row(b, pos, swarm, moving, moving0, target, trips, p, metrics)


@njit(parallel=True, cache=True, error_model="numpy")
def advance_kernel(cid, reps, seed, step, pos, heading, vel, ctrl, timer, moving, still, swarm, target, trips,
                   nbr, dist, aoa, same, mov, valid, actions, p, extra, metrics):
    """Advance every row one step in place, one thread per row. ``actions`` (B, N) int8 is read by
    RL only; ``metrics`` (B, N_METRICS) receives the step's metrics (the extra ones only when
    ``extra``)."""
    for b_ in prange(heading.shape[0]):
        b = np.int64(b_)  # prange's index is uint64: as int64, one compiled signature serves both loop kinds
        advance_row(cid, b, reps[b], seed, step, pos, heading, vel, ctrl, timer, moving, still, swarm, target,
                    trips, nbr, dist, aoa, same, mov, valid, actions, p, extra, metrics)


@njit(cache=True, error_model="numpy")
def advance_kernel_wide(cid, reps, seed, step, pos, heading, vel, ctrl, timer, moving, still, swarm, target,
                        trips, nbr, dist, aoa, same, mov, valid, actions, p, extra, metrics):
    """``advance_kernel`` for few replications of many robots: rows in turn, each by
    ``advance_row_wide``."""
    for b in range(heading.shape[0]):
        advance_row_wide(cid, b, reps[b], seed, step, pos, heading, vel, ctrl, timer, moving, still, swarm,
                         target, trips, nbr, dist, aoa, same, mov, valid, actions, p, extra, metrics)


@njit(parallel=True, cache=True, error_model="numpy")
def advance_row_wide(cid, b, rep, seed, step, pos, heading, vel, ctrl, timer, moving, still, swarm, target, trips,
                     nbr, dist, aoa, same, mov, valid, actions, p, extra, metrics):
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
        decide_row(cid, b, lo, hi, rep, seed, step, pos, heading, vel, vel0, ctrl, timer, moving, still, swarm,
                   target, actions, nbr, dist, aoa, same, mov, valid, p)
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
    _task_row(b, pos, swarm, moving, moving0, target, trips, p, metrics)


@njit(parallel=True, cache=True, error_model="numpy")
def metrics_kernel(pos, ctrl, swarm, moving, trips, p, metrics):
    """The metrics of a state without stepping it (the initial state, for instance)."""
    nb, n = ctrl.shape
    for b_ in prange(nb):
        b = np.int64(b_)  # prange's index is uint64: as int64, one compiled signature serves both loop kinds
        knn_frac, clusters, contacts, gap = _extras_serial(b, pos, swarm, p, True)
        _metrics_row(b, pos, pos[b], False, ctrl, swarm, p, True, knn_frac, clusters, contacts, gap, metrics)
        if p.task_kind != TASK_NONE:
            task_metrics_row(b, swarm, trips, moving, moving[b], False, metrics, TASK_COL)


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


def sense(state: WorldState, p: KernelParams) -> Readings:
    """This step's noisy readings of every robot (the snapshot all robots decide from)."""
    r = Readings.empty(state.batch, state.n_robots, p.k)
    wide = wide_rows(state, p)
    _launch(sense_kernel_wide if wide else sense_kernel, wide, state.batch,
            state.reps, np.int64(state.seed), np.int64(state.step), state.pos, state.heading,
            state.swarm, state.moving, p, r.nbr, r.dist, r.aoa, r.same, r.moving, r.valid)
    return r


def advance(state: WorldState, readings: Readings, p: KernelParams, controller_id: int,
            actions: np.ndarray | None = None, extra: bool = True) -> tuple[WorldState, np.ndarray]:
    """The next state and this step's metrics (B, N_METRICS); ``state`` is left unchanged.
    ``extra=False`` skips the extra metrics (their columns are then 0), for callers that only
    need the paper's (RL training, for instance)."""
    nxt = state.copy()
    if actions is None:
        actions = np.zeros((state.batch, state.n_robots), np.int8)
    elif actions.shape != (state.batch, state.n_robots):
        raise ValueError(f"actions must have shape {(state.batch, state.n_robots)}, got {actions.shape}")
    metrics = np.zeros((state.batch, N_METRICS))
    wide = wide_rows(state, p)
    _launch(advance_kernel_wide if wide else advance_kernel, wide, state.batch,
            np.int64(controller_id), nxt.reps, np.int64(state.seed), np.int64(state.step),
            nxt.pos, nxt.heading, nxt.vel, nxt.ctrl, nxt.timer, nxt.moving, nxt.still, nxt.swarm, nxt.target,
            nxt.trips, readings.nbr, readings.dist, readings.aoa, readings.same, readings.moving, readings.valid,
            np.ascontiguousarray(actions, np.int8), p, bool(extra), metrics)
    return replace(nxt, step=state.step + 1), metrics


def step(state: WorldState, p: KernelParams, controller_id: int,
         actions: np.ndarray | None = None) -> tuple[WorldState, np.ndarray]:
    """``advance(state, sense(state, p), ...)``: one step for controllers that need no policy."""
    return advance(state, sense(state, p), p, controller_id, actions)


def state_metrics(state: WorldState, p: KernelParams) -> np.ndarray:
    """Metrics (B, N_METRICS) of ``state`` as it is (``n_stationary`` is 0: there is no previous step)."""
    out = np.zeros((state.batch, N_METRICS))
    metrics_kernel(state.pos, state.ctrl, state.swarm, state.moving, state.trips, p, out)
    return out


__all__ = ["CRW_ID", "SM_ID", "RL_ID", "advance", "sense", "step", "state_metrics", "metric_names", "metric_columns"]
