"""The measure stage: the metrics of a row after its step, into the flat metrics array
(``kernel.columns``): the hull metrics, the robots in each state, the task metrics and the extra
metrics of ``metrics.extra``; then the plug-in metrics of the run (``metrics.plugins``), through
``MEASURE``, which ``kernel.specialise`` binds per selection to a chain of :func:`measure_link`
copies, one per metric, each calling that metric's ``measure`` (``metrics.spec``) and writing its
column from ``PLUGIN_COL``; :func:`no_measure` without plug-in metrics.

The extra metrics' neighbour searches take one of three routes, chosen once per block by
:func:`extras_later`, all with the same values: inline by one thread (``_extras_serial``: all pairs
below ``world.grid_min`` robots, else a cell list); inline with the robots in parallel
(``kernel.step.advance_row_wide``, rows of many robots); or deferred to after the next step's
sensing (:func:`finish_extras`), from its candidate lists, which hold every pair the cluster links
and contacts need, sorted by true distance, and where a robot has K robots in range they are the
knn_same metric's K nearest, so only the other robots need an all-pairs search.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from swarmwall.controllers import MAX_STATES
from swarmwall.errors import StateCodeError
from swarmwall.kernel.columns import (
    EXTRA_COL,
    MIXING_MAX_COL,
    N_METRICS,
    PLUGIN_COL,
    STATE_COL,
    SWARM_COL,
    TASK_COL,
)
from swarmwall.metrics.extra import (
    GAP,
    KNN_SAME,
    N_CLUSTERS,
    N_CONTACTS,
    all_pairs_extras,
    count_stationary,
    extra_row,
    hull_overlap,
    hull_overlap_pairs,
    knn_frac_all_pairs,
    knn_same_robot,
    listed_extras,
    metric_grid,
    pair_counts,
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
from swarmwall.world.state import WorldState
from swarmwall.world.task import arrivals_row, task_metrics_row

# Bound by kernel.specialise: MEASURE in the step kernels; HEAD, J, REST in each measure_link copy.
MEASURE = None
HEAD = None
REST = None
J = 0


@njit(inline="always", cache=True)
def no_measure(b, pos, prev, heading, vel, ctrl, swarm, p, mp, metrics):
    """The plug-in metric stage of a run without plug-in metrics: nothing."""
    return


@njit(inline="always", cache=True, error_model="numpy")
def measure_link(b, pos, prev, heading, vel, ctrl, swarm, p, mp, metrics):
    """Plug-in metric ``J`` of the run (``HEAD``, its ``measure``, with its record ``mp[J][0]``,
    ``metrics.spec.as_record``) into ``metrics[b, PLUGIN_COL + J]``, then the next ones (``REST``)."""
    metrics[b, PLUGIN_COL + J] = HEAD(b, pos, prev, heading, vel, ctrl, swarm, p, mp[J][0])
    REST(b, pos, prev, heading, vel, ctrl, swarm, p, mp, metrics)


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


@njit(cache=True, error_model="numpy")
def _metrics_row(b, pos, prev, has_prev, ctrl, swarm, p, extra, knn_frac, clusters, contacts, gap, metrics):
    """Hull metrics, state counts and (when ``extra``) the extra metrics of row ``b``. ``prev``
    (N, 2) is the row's positions before the step; ``knn_frac`` (N,) from ``knn_same_robot``."""
    n = pos.shape[1]
    overlap = _hull_row(b, pos, swarm, p.n_swarms, p.arena * p.arena, metrics)
    for c in range(MAX_STATES):
        metrics[b, STATE_COL + c] = 0.0
    for i in range(n):
        c = ctrl[b, i]
        if c >= 0 and c < MAX_STATES:  # a code out of range is not counted (check_state_codes reports it)
            metrics[b, STATE_COL + c] += 1.0
    if extra:
        still = count_stationary(pos, prev, b, p.stationary_frac * p.speed * p.dt) if has_prev else 0
        extra_row(b, pos, swarm, knn_frac, clusters, contacts, gap, p, overlap, still, metrics, EXTRA_COL)


@njit(cache=True, error_model="numpy")
def _extras_serial(b, pos, swarm, p, extra, later=False):
    """(knn_frac (N,), clusters, contacts, gap) of row ``b`` computed by one thread; with
    ``later`` all four are left 0, for the caller to fill in (:func:`finish_extras`, after the next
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
    """The extra metrics of row ``b``'s last step that ``kernel.step.advance_row`` left to this (``later``)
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


def state_metrics(state: WorldState, p: KernelParams, plugins: tuple = (), plugin_params: tuple = ()
                  ) -> np.ndarray:
    """Metrics (B, N_METRICS + len(plugins)) of ``state`` as it is (``n_stationary`` is 0: there is
    no previous step); ``plugins``: the run's plug-in metrics (``metrics.spec.MetricSpec``), their
    records ``plugin_params`` (``metrics.spec.as_record``), measured with the positions before the
    step equal to those now."""
    out = np.zeros((state.batch, N_METRICS + len(plugins)))
    metrics_kernel(state.pos, state.ctrl, state.swarm, state.moving, state.trips, p, out)
    for j, (spec, mp) in enumerate(zip(plugins, plugin_params, strict=True)):
        for b in range(state.batch):
            out[b, PLUGIN_COL + j] = spec.measure(np.int64(b), state.pos, state.pos[b], state.heading, state.vel,
                                                  state.ctrl, state.swarm, p, mp[0])
    return out


def check_state_codes(controller: str, n_states: int, counts: np.ndarray, n_robots: int,
                      ctrl: np.ndarray, reps: np.ndarray, step0: int) -> None:
    """StateCodeError unless every robot had a state code in 0 .. ``n_states`` - 1: ``counts``
    (B, T, n_states) the per-state robot counts of T steps from ``step0`` + 1 (the counting stage
    skips a code out of range, so a step with one counts fewer than ``n_robots``), ``ctrl`` (B, N)
    the codes after the last step. Once per call of the kernels, on their output."""
    short = counts.sum(axis=-1) != n_robots
    bad = (ctrl < 0) | (ctrl >= n_states)
    if not short.any() and not bad.any():
        return
    codes = sorted({int(c) for c in np.unique(ctrl[bad])}) if bad.any() else []
    where = ""
    if short.any():
        b, t = (int(x) for x in np.argwhere(short)[0])
        where = f" at step {step0 + t + 1} of replication {int(reps[b])}"
    got = f" (codes {', '.join(map(str, codes))} remain)" if codes else ""
    raise StateCodeError(f"controller {controller!r}: its decide returned a state code outside 0..{n_states - 1}"
                         f"{where}{got}; a state code indexes ControllerSpec.states")
