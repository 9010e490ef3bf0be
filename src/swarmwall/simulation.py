"""Run a batch of replications of one (controller, layout, timer) setting to the end.

This is the one rollout loop every front end uses (``simulate``, experiments, RL evaluation, the
vector env's reference); none of them steps the world any other way.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarmwall.config import Config
from swarmwall.controllers import get_controller
from swarmwall.world.layouts import initial_state
from swarmwall.world.params import kernel_params
from swarmwall.world.state import Readings, WorldState
from swarmwall.world.step import advance, metric_columns, sense, state_metrics

# A policy maps RL observations to modes: (tokens (B, N, K, 3) float32, mask (B, N, K) bool) ->
# actions (B, N) integer. Only rows/robots that are free to decide matter; others are ignored.
Policy = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass
class Rollout:
    """The record of one rollout.

    Attributes:
        metrics: (B, T + 1, M) float64, metrics at steps 0..T (step 0 is the initial layout),
            columns ``names``; fractions in [0, 1] and robot counts.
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


def make_state(cfg: Config, reps: np.ndarray | int, case: int | str | None = None) -> WorldState:
    w = cfg.world
    return initial_state(cfg.run.case if case is None else case, w.robots_a, w.robots_b, w.arena, w.radius,
                         cfg.run.seed, reps)


def resolve_policy(cfg: Config, policy: Policy | None) -> Policy | None:
    """The policy the controller needs (the given one, else the configured or shipped one), or
    None for controllers that take no policy (a given one is then ignored, never evaluated)."""
    if not get_controller(cfg.controller.name).needs_policy:
        return None
    if policy is not None:
        return policy
    from swarmwall.rl.policy import load_policy  # torch is an optional extra

    return load_policy(cfg.controller.policy, precision=cfg.controller.precision)


def rl_actions(policy: Policy, readings: Readings, uwb_range: float, state: WorldState) -> np.ndarray:
    """Modes from the policy for the robots free to decide (timer == 0); others get 0 (ignored)."""
    tokens, mask = readings.tokens(uwb_range)
    free = state.timer == 0
    actions = np.zeros(state.timer.shape, np.int8)
    if free.any():
        actions[free] = np.asarray(policy(tokens[free][None], mask[free][None])).reshape(-1)
    return actions


def run(cfg: Config, reps: np.ndarray | int | None = None, policy: Policy | None = None,
        save_every: int = 0, progress: Callable[[int], None] | None = None) -> Rollout:
    """Simulate ``cfg.run.steps`` steps of ``reps`` replications (default ``cfg.run.reps``) of
    ``cfg.controller.name`` on layout ``cfg.run.case``.

    ``save_every`` > 0 keeps positions every that many steps (and always the first and last);
    ``progress(k)`` is called after every ``k`` steps taken.
    """
    spec = get_controller(cfg.controller.name)
    policy = resolve_policy(cfg, policy)
    p = kernel_params(cfg)
    state = make_state(cfg, cfg.run.reps if reps is None else reps)
    steps = cfg.run.steps
    columns = metric_columns(spec.name)
    names = [name for name, _ in columns]
    idx = np.array([j for _, j in columns])
    out = np.empty((state.batch, steps + 1, len(idx)))
    out[:, 0] = state_metrics(state, p)[:, idx]
    frames: list[int] = []
    saved: list[np.ndarray] = []

    def keep(t: int) -> None:
        if save_every > 0:
            frames.append(t)
            saved.append(state.pos.astype(np.float32))

    keep(0)
    tick = max(1, steps // 200)
    for t in range(1, steps + 1):
        readings = sense(state, p)
        actions = rl_actions(policy, readings, p.uwb_range, state) if policy is not None else None
        state, metrics = advance(state, readings, p, spec.id, actions)
        out[:, t] = metrics[:, idx]
        if save_every > 0 and (t % save_every == 0 or t == steps) and frames[-1] != t:
            keep(t)
        if progress is not None and (t % tick == 0 or t == steps):
            progress(tick if t % tick == 0 else t % tick)
    positions = np.stack(saved, axis=1) if saved else None
    return Rollout(out, names, state.reps.copy(), np.array(frames, np.int64), positions, state.swarm.copy(),
                   state)
