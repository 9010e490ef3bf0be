"""The one block loop: many steps of every row in one numba call, for every controller; and the
Python entry points of the kernels (:func:`advance`, :func:`step`, :func:`run_block`).

``rollout_kernel`` runs each replication row from its start step to the end of the block on one
thread, with no barrier between steps and no Python in the loop; the metrics of every step go into a
preallocated (B, T, M) array. Per row and step: sense (``kernel.sense``, from candidate lists), the
previous step's metrics completed and recorded (``kernel.measure``), the policy stage (``CHOOSE``:
the modes of a controller with an in-kernel policy, such as the RL controller's table policy; a
no-op for the others), then the step (``kernel.step.advance_row``: decide, physics, measure). A
block equals ``steps`` calls of ``sense`` + ``advance`` bit for bit (tests/test_rollout.py).
``rollout_kernel_wide`` is the same for few rows of many robots, parallel over robots within a step.

The routes, each chosen once: rows of many robots and few rows run the ``*_wide`` kernels
(``kernel.sense.wide_rows``); sensing takes the candidate lists in a block and the per-step search
in single steps (``kernel.sense``); the extra metrics are deferred to the next step's sensing where
``kernel.measure.extras_later`` allows; a controller with a policy runs a block in the kernel only
with an in-kernel policy (``Session`` steps in Python otherwise).

The kernels are specialised for each controller and policy stage (:func:`kernels`,
``kernel.specialise``): the built-in controllers and those of other packages take the same path.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numba import njit, prange

from swarmwall.config import Config
from swarmwall.controllers import ControllerSpec, controller_params, get_controller
from swarmwall.kernel import decide, measure, sense
from swarmwall.kernel import step as step_rows
from swarmwall.kernel.columns import N_METRICS, STATE_COL
from swarmwall.kernel.decide import CHOOSE, POLICY_SCRATCH, no_choice, no_policy_scratch
from swarmwall.kernel.measure import check_state_codes, extras_later, finish_extras, later_buffers
from swarmwall.kernel.sense import _launch, _sense_row_wide, sense_row_listed, start_row, wide_rows
from swarmwall.kernel.specialise import source_tag, specialise
from swarmwall.kernel.step import advance_row, advance_row_wide
from swarmwall.metrics import MetricSpec, metric_params, plugin_metrics
from swarmwall.metrics.spec import as_record
from swarmwall.spatial import neighbours
from swarmwall.world.params import KernelParams
from swarmwall.world.sensing import sense_row
from swarmwall.world.state import Readings, WorldState


@njit(cache=True, error_model="numpy")
def close_step(b, s, pos, swarm, p, later, lists, knn_out, d2, parent, m, cols, metrics_out, save_every, pos_out):
    """Step ``s`` of the block of row ``b``, once the next step has sensed: its extra metrics
    completed (``finish_extras``, when ``later``) and recorded (``record_step``)."""
    if later:
        finish_extras(b, pos, swarm, p, lists, knn_out, d2, parent, m)
    record_step(b, s, pos, m, cols, metrics_out, save_every, pos_out)


@njit(cache=True)
def step_buffers(nb, n, n_plugins):
    """Zero modes (B, N) and the step's metrics (B, N_METRICS + n_plugins)."""
    return np.zeros((nb, n), np.int8), np.zeros((nb, N_METRICS + n_plugins))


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
def rollout_kernel(reps, seed, step0, steps, pos, heading, vel, ctrl, timer, moving, still, swarm, target,
                   trips, p, cp, mp, extra, lists, cols, metrics_out, save_every, pos_out, nbr, dist, aoa, same, mov,
                   valid, policy):
    """Advance every row ``steps`` steps in place (steps ``step0`` .. ``step0 + steps - 1``), one
    thread per row to the end of the block.

    Arrays as in ``WorldState``; ``cols`` (M,) int64 kernel metric columns to keep (see
    ``kernel.columns.metric_columns``); ``metrics_out`` (B, steps, M) float64 receives step s's metrics at
    ``[:, s]``; ``pos_out`` (B, steps // save_every, N, 2) float32 the positions after every
    ``save_every`` steps (``save_every`` 0: none, ``pos_out`` may then be empty). The readings
    (B, N, K) arrays (as ``Readings``) are scratch, and hold the readings of the final state on
    return (what ``kernel.sense.sense`` gives for it). ``lists`` False senses with the per-step
    search instead of candidate lists (same results; for benchmarks). ``cp`` is the controller's
    parameter record, ``mp`` the tuple of the plug-in metrics' records (``kernel.measure``),
    ``policy`` the arrays of its in-kernel policy (``()`` without one)."""
    nb, n = heading.shape
    actions, m = step_buffers(nb, n, len(mp))
    later = extras_later(p, n, extra, lists)
    for b_ in prange(nb):
        b = np.int64(b_)  # prange's index is uint64: as int64, one compiled signature serves both loop kinds
        rep = reps[b]
        sc, ref, nl = start_row(pos, b, p)
        knn_out, d2, parent = later_buffers(n, later)
        scratch = POLICY_SCRATCH(n, p.k, policy)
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
            CHOOSE(b, timer, dist, aoa, same, valid, p, actions, scratch, policy)
            advance_row(b, rep, seed, t, pos, heading, vel, ctrl, timer, moving, still, swarm, target, trips,
                        nbr, dist, aoa, same, mov, valid, actions, p, cp, mp, extra, m, later)


@njit(cache=True, error_model="numpy")
def rollout_kernel_wide(reps, seed, step0, steps, pos, heading, vel, ctrl, timer, moving, still, swarm,
                        target, trips, p, cp, mp, extra, lists, cols, metrics_out, save_every, pos_out,
                        nbr, dist, aoa, same, mov, valid, policy):
    """``rollout_kernel`` for few rows of many robots: rows in turn, each step's per-robot parts in
    parallel (``kernel.step.advance_row_wide``), with the same results; no
    in-kernel policy (``policy`` is ``()``)."""
    nb, n = heading.shape
    actions, m = step_buffers(nb, n, len(mp))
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
            advance_row_wide(b, rep, seed, t, pos, heading, vel, ctrl, timer, moving, still, swarm,
                             target, trips, nbr, dist, aoa, same, mov, valid, actions, p, cp, mp, extra, m)
            record_step(b, s, pos, m, cols, metrics_out, save_every, pos_out)


# The kernels on the path from the entry points to the controller's calls: specialised per controller.
_TEMPLATES = (decide._decide_robot, decide.decide_row, step_rows.advance_row, step_rows.advance_row_wide,
              step_rows.advance_kernel, step_rows.advance_kernel_wide, rollout_kernel, rollout_kernel_wide)
_KERNELS: dict[tuple[Any, ...], dict[str, Any]] = {}
_MEASURES: dict[tuple[Any, ...], tuple[Any, str]] = {}


@dataclass(frozen=True)
class PolicyStage:
    """An in-kernel policy: ``choose(b, timer, dist, aoa, same, valid, p, actions, scratch, policy)``
    writes the modes of row ``b``'s free robots into ``actions[b]``; ``scratch(n, k, policy)`` makes
    its per-row scratch; ``arrays`` is ``policy``, the tuple of its arrays."""

    choose: Any
    scratch: Any
    arrays: tuple


@dataclass(frozen=True)
class Controller:
    """A controller bound to its parameter record, as the kernels take it, with the run's plug-in
    metrics (``metrics.plugins``: their specs and records, as ``metrics.spec.as_record``), which
    every step measures."""

    spec: ControllerSpec
    params: tuple
    metrics: tuple[MetricSpec, ...] = ()
    metric_params: tuple = ()


def bind(controller: str | ControllerSpec | Controller, cfg: Config | None = None) -> Controller:
    """``controller`` (a name or spec) with its parameter record and the plug-in metrics of ``cfg``
    (default: its section's defaults, no plug-in metrics); a :class:`Controller` is returned as it is."""
    if isinstance(controller, Controller):
        return controller
    spec = get_controller(controller) if isinstance(controller, str) else controller
    cfg = cfg if cfg is not None else Config()
    plugins = plugin_metrics(cfg)
    records = tuple(as_record(metric_params(m, cfg), m.name) for m in plugins)
    return Controller(spec, controller_params(spec, cfg), plugins, records)


def measure_chain(plugins: tuple[MetricSpec, ...]) -> tuple[Any, str]:
    """The plug-in metric stage of ``plugins`` (``kernel.measure.MEASURE``) and a name-safe tag of
    it: :func:`kernel.measure.no_measure` for none, else copies of ``measure_link``, one per metric
    (``HEAD`` its ``measure``, ``J`` its index), each calling the next."""
    key = tuple(m.measure for m in plugins)
    made = _MEASURES.get(key)
    if made is None:
        stage, tag = measure.no_measure, ""
        for j in reversed(range(len(plugins))):
            fn = plugins[j].measure
            tag = hashlib.sha256(f"{plugins[j].name}.{source_tag(fn)}.{j}.{tag}".encode()).hexdigest()[:12]
            stage = specialise([measure.measure_link], {"HEAD": fn, "J": j, "REST": stage}, tag)["measure_link"]
        made = _MEASURES[key] = (stage, tag)
    return made


def kernels(spec: ControllerSpec, stage: PolicyStage | None = None,
            plugins: tuple[MetricSpec, ...] = ()) -> dict[str, Any]:
    """The kernels (name -> numba function) of the controller ``spec``, its ``decide`` bound, of
    the policy stage ``stage`` (None: the modes stay 0) and of the plug-in metrics ``plugins``
    (:func:`measure_chain`); made once per process, cached on disk."""
    if spec.decide is None:
        raise ValueError(f"controller {spec.name!r} decides in Python: it runs through simulation.Session")
    choose = no_choice if stage is None else stage.choose
    scratch = no_policy_scratch if stage is None else stage.scratch
    chain, chain_tag = measure_chain(plugins)
    key = (spec.decide, choose, scratch, chain)
    made = _KERNELS.get(key)
    if made is None:
        tag = f"{spec.name}_{source_tag(spec.decide, choose, scratch)}" + (f"_m{chain_tag}" if chain_tag else "")
        binds = {"DECIDE": spec.decide, "CHOOSE": choose, "POLICY_SCRATCH": scratch, "MEASURE": chain}
        made = _KERNELS[key] = specialise(list(_TEMPLATES), binds, tag)
    return made


def _check_codes(ctl: Controller, counts: np.ndarray, state: WorldState, step0: int) -> None:
    """``kernel.measure.check_state_codes`` for a call's output: ``counts`` (B, T, M) holding the
    controller's n_<state> columns at ``STATE_COL`` .. of the kernel's metrics (or None: only the
    final codes are checked)."""
    s = len(ctl.spec.states)
    counts = np.zeros((state.batch, 0, s)) if counts is None else counts
    check_state_codes(ctl.spec.name, s, counts, state.n_robots, state.ctrl, state.reps, step0)


def advance(state: WorldState, readings: Readings, p: KernelParams, controller: str | ControllerSpec | Controller,
            actions: np.ndarray | None = None, extra: bool = True) -> tuple[WorldState, np.ndarray]:
    """The next state and this step's metrics (B, N_METRICS); ``state`` is left unchanged.
    ``controller``: as :func:`bind` takes it. ``actions`` (B, N) are the modes of a controller
    with a policy. ``extra=False`` skips the extra metrics (their columns are then 0), for callers
    that only need the paper's (RL training, for instance)."""
    ctl = bind(controller)
    nxt = state.copy()
    if actions is None:
        actions = np.zeros((state.batch, state.n_robots), np.int8)
    elif actions.shape != (state.batch, state.n_robots):
        raise ValueError(f"actions must have shape {(state.batch, state.n_robots)}, got {actions.shape}")
    metrics = np.zeros((state.batch, N_METRICS + len(ctl.metrics)))
    wide = wide_rows(state, p)
    k = kernels(ctl.spec, plugins=ctl.metrics)
    _launch(k["advance_kernel_wide"] if wide else k["advance_kernel"], wide, state.batch,
            nxt.reps, np.int64(state.seed), np.int64(state.step),
            nxt.pos, nxt.heading, nxt.vel, nxt.ctrl, nxt.timer, nxt.moving, nxt.still, nxt.swarm, nxt.target,
            nxt.trips, readings.nbr, readings.dist, readings.aoa, readings.same, readings.moving, readings.valid,
            np.ascontiguousarray(actions, np.int8), p, ctl.params, ctl.metric_params, bool(extra), metrics)
    _check_codes(ctl, metrics[:, None, STATE_COL:STATE_COL + len(ctl.spec.states)], nxt, state.step)
    return replace(nxt, step=state.step + 1), metrics


def step(state: WorldState, p: KernelParams, controller: str | ControllerSpec | Controller,
         actions: np.ndarray | None = None) -> tuple[WorldState, np.ndarray]:
    """``advance(state, sense(state, p), ...)``."""
    return advance(state, sense.sense(state, p), p, controller, actions)


def run_block(state: WorldState, p: KernelParams, controller: str | ControllerSpec | Controller, steps: int,
              metrics_out: np.ndarray | None = None, cols: np.ndarray | None = None, extra: bool = True,
              save_every: int = 0, positions_out: np.ndarray | None = None, readings_out: Readings | None = None,
              lists: bool = True, policy: PolicyStage | None = None) -> WorldState:
    """The state ``steps`` steps after ``state`` (left unchanged), for a controller without a policy,
    or for one with a policy given its in-kernel ``policy`` stage (the RL controller's table policy,
    ``rl.table_rollout``; rows of few robots only: ``wide_rows`` False). ``controller``: as
    :func:`bind` takes it.

    ``cols`` (M,) int: the kernel metric columns to keep (``[j for _, j in kernel.columns.metric_columns(name)]``;
    default all ``N_METRICS``); ``metrics_out`` (B, steps, M) float64, if given, receives at ``[:, s]``
    the metrics of the block's step s (what :func:`advance` returns for it); ``positions_out``
    (B, steps // save_every, N, 2) float32, if given with ``save_every`` > 0, the positions after
    every ``save_every`` steps of the block; ``readings_out`` (``Readings`` of the batch's shape), if
    given, the readings of the returned state (``sense`` of it). ``extra=False`` leaves the extra
    metrics 0.
    Equal bit for bit to ``steps`` calls of ``advance(s, sense(s, p), p, controller, extra=extra)``
    (with the policy's modes as ``actions``).
    """
    ctl = bind(controller)
    if ctl.spec.needs_policy != (policy is not None):
        raise ValueError(f"run_block runs controller {ctl.spec.name!r} "
                         + ("only with an in-kernel policy" if ctl.spec.needs_policy else "without a policy"))
    if steps < 0:
        raise ValueError(f"steps must be >= 0, got {steps}")
    nb, n = state.batch, state.n_robots
    width = N_METRICS + len(ctl.metrics)
    cols = np.arange(width, dtype=np.int64) if cols is None else np.ascontiguousarray(cols, np.int64)
    if cols.size and not (0 <= cols.min() and cols.max() < width):
        raise ValueError(f"cols must be kernel metric columns 0..{width - 1}")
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
    if wide and policy is not None:
        raise ValueError("an in-kernel policy runs rows of few robots only (wide_rows is True)")
    k = kernels(ctl.spec, policy, ctl.metrics)
    _launch(k["rollout_kernel_wide"] if wide else k["rollout_kernel"], wide, nb,
            nxt.reps, np.int64(state.seed), np.int64(state.step), np.int64(steps),
            nxt.pos, nxt.heading, nxt.vel, nxt.ctrl, nxt.timer, nxt.moving, nxt.still, nxt.swarm, nxt.target,
            nxt.trips, p, ctl.params, ctl.metric_params, bool(extra), bool(lists or policy is not None), cols, out,
            np.int64(save_every), pos_out, r.nbr, r.dist, r.aoa, r.same, r.moving, r.valid,
            () if policy is None else policy.arrays)
    where = [np.flatnonzero(cols == STATE_COL + c) for c in range(len(ctl.spec.states))]
    counts = out[..., [w[0] for w in where]] if all(w.size for w in where) else None
    _check_codes(ctl, counts, nxt, state.step)
    if metrics_out is not None and out is not metrics_out:
        metrics_out[...] = out
    return replace(nxt, step=state.step + steps)
