"""The stepper: :class:`Session` runs a batch of replications of one config, and every front end
(``simulate``, ``reproduce``, the viewer and video, the environments, RL training and evaluation,
the benchmarks) drives it; nothing else calls the step kernels.

A session owns what a rollout needs besides the state: the kernel parameters, the controller (its
spec and parameter record), the metric columns it reports (by name), the policy that free robots
(``timer == 0``) ask when no actions are given, whether the extra metrics are computed, and the
thread rules of ``runtime``. ``reset()`` and ``step()`` return a :class:`StepResult` (state,
readings, metrics by name); ``run()`` records a whole rollout into a preallocated (B, T + 1, M)
array. A plain-Python controller (``ControllerSpec.python``) is asked for its decisions each step,
which the kernels then carry out (the slow path, docs/plugins.md).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

import numpy as np

from swarmwall import runtime
from swarmwall.config import Config
from swarmwall.controllers import MAX_STATES, ControllerSpec, get_controller
from swarmwall.controllers.api import given, python_decisions
from swarmwall.controllers.rl import N_ACTIONS
from swarmwall.errors import SwarmwallError
from swarmwall.kernel.columns import metric_columns
from swarmwall.kernel.measure import state_metrics
from swarmwall.kernel.rollout import advance, bind, run_block
from swarmwall.kernel.sense import sense
from swarmwall.metrics.task import throughput
from swarmwall.world.layouts import initial_state
from swarmwall.world.params import kernel_params
from swarmwall.world.state import Readings, WorldState

# A policy maps RL observations to modes: (tokens (B, N, K, 3) float32, mask (B, N, K) bool) ->
# actions (B, N) integer. Only rows/robots that are free to decide matter; others are ignored.
Policy = Callable[[np.ndarray, np.ndarray], np.ndarray]
Metrics = Mapping[str, np.ndarray]


# What the kernels run for a plain-Python controller: the decisions it made before the step (whose
# state codes ``python_decisions`` has checked against the controller's own states).
_GIVEN = ControllerSpec("given", tuple(f"s{c}" for c in range(MAX_STATES)), (None,) * MAX_STATES,
                        needs_policy=False, decide=given, description="the decisions of a plain-Python controller")


class PolicyRequired(SwarmwallError, ValueError):
    """A controller that decides through a policy was given none (and no actions)."""


@dataclass(frozen=True)
class StepResult:
    """The state after a reset or a step, what the robots sense in it, and its metrics.

    Attributes:
        state: the world state.
        readings: the readings of ``state`` (what the robots decide from at the next step).
        metrics: name -> (B,) float64 value of each metric in ``state`` (fractions in [0, 1] and
            robot counts); names as in :attr:`Session.names`.
    """

    state: WorldState
    readings: Readings
    metrics: dict[str, np.ndarray]


@dataclass
class Rollout:
    """The record of one rollout.

    Attributes:
        metrics: (B, T + 1, M) float64, metrics at steps 0..T (step 0 is the initial layout),
            columns ``names``; fractions in [0, 1] and robot counts. Read them with :meth:`metric`.
        names: metric column names.
        reps: (B,) int64 replication indices.
        frames: (F,) int64 step index of each saved position frame.
        positions: (B, F, N, 2) float32 saved positions, or None.
        swarm: (N,) int8 swarm id of each robot.
        final: the state after the last step.
    """

    metrics: np.ndarray
    names: list[str]
    reps: np.ndarray
    frames: np.ndarray
    positions: np.ndarray | None
    swarm: np.ndarray
    final: WorldState

    def metric(self, name: str) -> np.ndarray:
        """(B, T + 1) values of metric ``name`` at steps 0..T."""
        try:
            return self.metrics[..., self.names.index(name)]
        except ValueError:
            raise KeyError(f"no metric {name!r} in this rollout (it has {', '.join(self.names)})") from None


def make_state(cfg: Config, reps: np.ndarray | int, case: int | str | None = None) -> WorldState:
    """The initial layout of ``case`` (default ``cfg.run.case``) for replications ``reps`` (ids, or
    a count meaning 0..reps-1), clear of its obstacles and ``world.obstacles``. (The kernel
    parameters take the obstacles of ``cfg.run.case``: a ``case`` with other obstacles than it
    needs a config with ``run.case`` set to it.)"""
    w = cfg.world
    n_a, n_b, *more = cfg.swarm_sizes
    return initial_state(cfg.run.case if case is None else case, n_a, n_b, w.arena, w.radius,
                         cfg.run.seed, reps, more=more, obstacles=w.obstacles)


class PolicyOutputError(SwarmwallError, ValueError):
    """A policy returned something other than one integer mode 0..n-1 per free robot, or has
    another number of modes than its controller."""


def check_modes(policy: Policy | None, spec: ControllerSpec) -> None:
    """:class:`PolicyOutputError` (one line) when ``policy`` declares a number of modes
    (``n_actions``, as loaded policies do) other than controller ``spec``'s: a five-mode network
    driving the four-mode controller, or the reverse, which the in-kernel policy path would not see."""
    n = getattr(policy, "n_actions", None)
    if policy is not None and n is not None and n != spec.n_modes:
        raise PolicyOutputError(f"the policy picks from {n} modes, controller {spec.name!r} has {spec.n_modes} "
                                f"({', '.join(spec.states)}): run it with the controller it was trained for, its "
                                "manifest's rl.controller (--controller to simulate, --set rl.controller= to "
                                "evaluate)")


def free_actions(policy: Policy, tokens: np.ndarray, mask: np.ndarray, free: np.ndarray,
                 n_actions: int = N_ACTIONS) -> np.ndarray:
    """Modes (B, N) int8 of ``policy`` for the robots ``free`` (B, N) bool, from their tokens
    (B, N, K, 3) and mask (B, N, K), and 0 for the others (a committed robot ignores its mode). The
    policy is asked once, for the free robots alone, or not at all when none is free. Its outputs
    must be integer modes 0..n_actions-1 (exact-integer floats pass), one per free robot, else
    :class:`PolicyOutputError` names the first robot that got a bad one."""
    actions = np.zeros(free.shape, np.int8)
    if free.any():
        out = np.asarray(policy(tokens[free][None], mask[free][None]))
        n = int(free.sum())
        if out.size != n or out.dtype.kind not in "iuf":
            raise PolicyOutputError(f"the policy returned {out.size} value(s) of type {out.dtype} for {n} free "
                                    f"robot(s); it must return one integer mode 0..{n_actions - 1} per robot")
        out = out.reshape(-1)
        bad = (out < 0) | (out > n_actions - 1)
        if out.dtype.kind == "f":
            bad |= ~np.isfinite(out) | (out != np.round(out))
        if bad.any():
            j = int(np.argmax(bad))
            row, robot = (int(x) for x in np.argwhere(free)[j])
            raise PolicyOutputError(f"the policy chose mode {out[j].item()!r} for robot {robot} of world {row}; "
                                    f"modes are integers 0..{n_actions - 1}")
        actions[free] = out
    return actions


class Session:
    """B replications of ``cfg`` (``cfg.controller.name`` on layout ``cfg.run.case``) stepped together.

    Args:
        cfg: the configuration.
        rep_ids: replication ids (B,), or a count n meaning 0..n-1; default ``cfg.run.reps``.
        policy: for controllers that need one (``ControllerSpec.needs_policy``), what free robots ask
            when :meth:`step` gets no actions; ignored (never evaluated) for the others.
        extra: also compute the extra metrics (``metrics.extra``); off, only the paper's metrics and
            the state counts are reported (RL training needs no more).
        state: start from this state instead of the initial layout (its rows give the replications).

    Attributes:
        names: the metric names reported, in the column order of :meth:`run`'s array.
        state, readings, metrics: the current :class:`StepResult`'s fields.
        seconds: wall seconds spent so far in sensing ("sense") and in the rest of the steps
            ("advance"), for the benchmarks.
    """

    def __init__(self, cfg: Config, rep_ids: np.ndarray | int | None = None, policy: Policy | None = None, *,
                 extra: bool = True, state: WorldState | None = None):
        self.cfg = cfg
        self.spec = get_controller(cfg.controller.name)
        self.params = kernel_params(cfg)
        self.controller = bind(self.spec, cfg)
        self.policy = policy if self.spec.needs_policy else None
        check_modes(self.policy, self.spec)
        self.extra = bool(extra)
        self.task = cfg.task.kind != "crw"
        columns = metric_columns(self.spec.name, extra=self.extra, n_swarms=cfg.n_swarms, task=self.task,
                                 plugins=[m.name for m in self.controller.metrics])
        self.names = [n for n, _ in columns]
        self._cols = np.array([j for _, j in columns])
        self._rep_ids = cfg.run.reps if rep_ids is None else rep_ids
        self.seconds = {"sense": 0.0, "advance": 0.0}
        self.reset(state)

    # --- one step at a time ---------------------------------------------------------------------
    def reset(self, state: WorldState | None = None) -> StepResult:
        """Back to the initial layout of the session's replications (or to ``state``)."""
        self.state = make_state(self.cfg, self._rep_ids) if state is None else state
        self.readings = sense(self.state, self.params)
        ctl = self.controller
        self._row = state_metrics(self.state, self.params, ctl.metrics, ctl.metric_params)[:, self._cols]
        return self.result

    def step(self, actions: np.ndarray | None = None) -> StepResult:
        """One step of every replication.

        ``actions`` (B, N) integer modes for controllers that take them (committed robots ignore
        theirs); None asks the session's policy for the free robots (controllers with a policy).
        """
        self._advance(actions)
        return self.result

    @property
    def result(self) -> StepResult:
        return StepResult(self.state, self.readings, self.metrics)

    @property
    def metrics(self) -> dict[str, np.ndarray]:
        """Name -> (B,) metrics of the current state."""
        return {n: self._row[:, j] for j, n in enumerate(self.names)}

    @property
    def batch(self) -> int:
        return self.state.batch

    def observation(self) -> tuple[np.ndarray, np.ndarray]:
        """What the RL policy sees now: tokens (B, N, K, 3) float32 and mask (B, N, K) bool."""
        return self.readings.tokens(self.params.uwb_range)

    def _policy_actions(self) -> np.ndarray:
        """Modes from the policy for the robots free to decide (timer == 0); others get 0 (ignored)."""
        tokens, mask = self.observation()
        # one world: one torch thread (a pool of them would only spin against the kernels)
        with runtime.threads(torch=runtime.POLICY_THREADS if self.batch == 1 else None):
            return free_actions(self.policy, tokens, mask, self.state.timer == 0, self.spec.n_modes)

    def _advance(self, actions: np.ndarray | None) -> np.ndarray:
        """Step once; returns (and keeps) the step's (B, M) metric row in ``names`` order."""
        t0 = time.perf_counter()
        if actions is None and self.spec.needs_policy:
            if self.policy is None:
                raise PolicyRequired(f"controller {self.spec.name!r} needs actions (B, N) or a policy")
            actions = self._policy_actions()
        ctl = self.controller
        if self.spec.python is not None:  # the slow path: the Python decisions, then the kernels' step
            ctl = replace(ctl, spec=_GIVEN,
                          params=python_decisions(self.spec, self.readings, self.state, self.params, ctl.params))
        self.state, m = advance(self.state, self.readings, self.params, ctl, actions, self.extra)
        t1 = time.perf_counter()
        self.readings = sense(self.state, self.params)
        self.seconds["advance"] += t1 - t0
        self.seconds["sense"] += time.perf_counter() - t1
        self._row = m[:, self._cols]
        return self._row

    # --- whole rollouts -------------------------------------------------------------------------
    def _advance_many(self, n: int, out: np.ndarray, save_every: int = 0,
                      positions_out: np.ndarray | None = None) -> None:
        """Take ``n`` steps without actions, their metrics into ``out`` (B, n, M), and with
        ``save_every`` > 0 the positions after every ``save_every`` steps of the block into
        ``positions_out`` (B, n // save_every, N, 2) float32.

        The one place a whole-rollout kernel plugs in: for controllers without a policy, one call of
        ``kernel.rollout.run_block`` (all ``n`` steps in one kernel call, bit-identical to stepping);
        with a policy that has a ``run_block`` of its own (the table policy: ``FusedPolicy.run_block``),
        one call of that, unless it declines (None); else ``n`` steps. It leaves ``state``,
        ``readings`` and the last metric row as ``n`` calls of :meth:`step` would.
        """
        t0 = time.perf_counter()
        readings = Readings.empty(self.batch, self.state.n_robots, self.params.k)
        saving = {"save_every": save_every, "positions_out": positions_out}
        if self.spec.needs_policy or self.spec.python is not None:
            block = getattr(self.policy, "run_block", None)
            nxt = None if block is None else block(self.state, self.params, self.controller, n, out, self._cols,
                                                   self.extra, readings, **saving)
            if nxt is None:
                for j in range(n):
                    out[:, j] = self._advance(None)
                    if save_every > 0 and (j + 1) % save_every == 0:
                        positions_out[:, (j + 1) // save_every - 1] = self.state.pos
                return
        else:
            nxt = run_block(self.state, self.params, self.controller, n, out, self._cols, extra=self.extra,
                            readings_out=readings, **saving)
        self.state = nxt
        self.readings = readings
        self.seconds["advance"] += time.perf_counter() - t0
        self._row = out[:, -1].copy()

    def run(self, steps: int | None = None, save_every: int = 0,
            progress: Callable[[int], None] | None = None) -> Rollout:
        """Take ``steps`` steps (default ``cfg.run.steps``) from the current state, recording them.

        ``save_every`` > 0 keeps positions every that many steps (and always the first and last);
        ``progress(k)`` is called after every ``k`` steps taken.
        """
        steps = self.cfg.run.steps if steps is None else int(steps)
        if self.spec.needs_policy and self.policy is None:
            raise PolicyRequired(f"controller {self.spec.name!r} needs a policy")
        out = np.empty((self.batch, steps + 1, len(self.names)))
        out[:, 0] = self._row
        frames: list[int] = []
        saved: list[np.ndarray] = []
        # progress about 20 times a run: every mark ends a kernel block, i.e. a barrier for the threads
        # and a rebuild of the candidate lists (docs/benchmarks.md); the kernels save the positions
        # inside a block, so blocks start on multiples of save_every
        tick = max(1, steps // 20)
        if save_every > 0:
            tick = max(save_every, tick - tick % save_every)
        marks = {steps}  # the steps after which run() looks: the blocks of _advance_many end there
        if progress is not None:
            marks |= set(range(tick, steps + 1, tick))
        if save_every > 0:
            frames.append(0)
            saved.append(self.state.pos.astype(np.float32))
        done = 0
        for t in sorted(marks):
            if t == 0:
                continue
            n_saved = (t - done) // save_every if save_every > 0 else 0
            pos_out = np.empty((self.batch, n_saved, self.state.n_robots, 2), np.float32)
            self._advance_many(t - done, out[:, done + 1:t + 1], save_every, pos_out)
            frames += [done + (f + 1) * save_every for f in range(n_saved)]
            saved += [pos_out[:, f] for f in range(n_saved)]
            done = t
            if save_every > 0 and t == steps and frames[-1] != t:
                frames.append(t)
                saved.append(self.state.pos.astype(np.float32))
            if progress is not None and (t % tick == 0 or t == steps):
                progress(tick if t % tick == 0 else t % tick)
        positions = np.stack(saved, axis=1) if saved else None
        names = list(self.names)
        if self.task:
            out, names = self._with_throughput(out, names)
        return Rollout(out, names, self.state.reps.copy(), np.array(frames, np.int64), positions,
                       self.state.swarm.copy(), self.state)

    def _with_throughput(self, out: np.ndarray, names: list[str]) -> tuple[np.ndarray, list[str]]:
        """``out`` (B, T + 1, M) with a ``throughput_<s>`` column after the others for each
        ``trips_<s>`` (``metrics.task.throughput`` over ``task.window`` steps of this rollout)."""
        sizes = np.bincount(self.state.swarm)
        extra, added = [], []
        for s, n in enumerate(sizes):
            name = f"trips_{'abcd'[s]}"
            if name in names:
                extra.append(throughput(out[..., names.index(name)], int(n), self.cfg.task.window))
                added.append(f"throughput_{'abcd'[s]}")
        return np.concatenate([out, np.stack(extra, axis=-1)], axis=-1), names + added


def run(cfg: Config, reps: np.ndarray | int | None = None, policy: Policy | None = None,
        save_every: int = 0, progress: Callable[[int], None] | None = None) -> Rollout:
    """Simulate ``cfg.run.steps`` steps of ``reps`` replications (default ``cfg.run.reps``) of
    ``cfg.controller.name`` on layout ``cfg.run.case``: ``Session(cfg, reps, policy).run(...)``.

    ``save_every`` > 0 keeps positions every that many steps (and always the first and last);
    ``progress(k)`` is called after every ``k`` steps taken.
    """
    return Session(cfg, reps, policy).run(save_every=save_every, progress=progress)
