"""The per-robot reward of the RL-FSM hybrid (MODEL.md, "Reward"; the weights are ours), and the
variants of the reward study (``rl.reward.kind``; docs/rl.md, "Reward variants").

``model`` (the default, MODEL.md):
    r_i = w_c * C_own(t) - w_m * M(t) - w_p * [nearest sensed non-nestmate < SafeDist]
          - w_d * [i stood still >= deadlock_steps with no non-nestmate within SafeDist]
``individual``: the shared mixing M(t) replaced by robot i's own share of non-nestmates among the
    neighbours it senses, o_i = #sensed non-nestmates / #sensed (0 when it senses nothing).
``mixing_first``: M(t) weighted ``mixing_over_coverage`` * w_m instead of w_m.
``graded``: the proximity indicator replaced by sum over the sensed non-nestmates j with
    d_j < SafeDist of (1 - d_j / SafeDist) (noisy distances).
``task`` (with ``task.kind = "forage"``; docs/tasks.md): the coverage term replaced by the work done,
    r_i = w_trip * [i completed a task leg in the step (reached its food site, or its nest with
    food)] - w_m * M(t) - w_p * [proximity] - w_d * [deadlock]; a leg is half a round trip, so the
    reward is denser than whole trips and sums to 2 w_trip per trip.

Each is evaluated on the state a step leads to: ``metrics`` of that step, the readings sensed in
the state it produced, and its deadlock counters. The network never sees coverage or mixing; only
this does.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from swarmwall.config import Config
from swarmwall.world.state import Readings, WorldState, coverage_names


def reward(cfg: Config, metrics: Mapping[str, np.ndarray], readings: Readings, state: WorldState,
           prev: WorldState | None = None) -> np.ndarray:
    """Rewards (B, N) float32 of the formula ``cfg.rl.reward.kind``.

    Args:
        metrics: name -> (B,) metrics of the step; reads "coverage_a", "coverage_b" (and "coverage_c",
            ... with more swarms) and "mixing" (fractions; with more than two swarms the mean over
            the pairs of swarms, docs/model.md).
        readings: the readings sensed in ``state`` (after the step), (B, N, K) arrays.
        state: the state after the step (its ``still`` counters and ``swarm`` ids).
        prev: the state before the step (kind ``task`` only: a changed ``target`` is a completed leg).
    """
    w = cfg.rl.reward
    coverage = np.stack([metrics[c] for c in coverage_names(cfg.n_swarms)], axis=1)  # (B, S), by swarm id
    cov = coverage[:, state.swarm]  # (B, N): coverage of each robot's own swarm
    mixing = np.asarray(metrics["mixing"])[:, None]  # (B, 1)
    other = (readings.valid == 1) & (readings.same == 0)  # (B, N, K)
    within = other & (readings.dist < cfg.sensing.safe_dist)
    deadlock = state.still >= w.deadlock_steps
    w_mixing = w.w_mixing * w.mixing_over_coverage if w.kind == "mixing_first" else w.w_mixing
    if w.kind == "individual":
        sensed = (readings.valid == 1).sum(axis=2)
        mixing = other.sum(axis=2) / np.maximum(sensed, 1)  # (B, N): own share of non-nestmates
    if w.kind == "graded":
        proximity = np.where(within, 1.0 - readings.dist / cfg.sensing.safe_dist, 0.0).sum(axis=2)
    else:
        proximity = within.any(axis=2)
    if w.kind == "task":
        if prev is None:
            raise ValueError("rl.reward.kind = task needs the state before the step (prev)")
        legs = (state.target != prev.target).astype(np.float64)  # (B, N): a target reached in the step
        r = w.w_trip * legs - w_mixing * mixing - w.w_proximity * proximity - w.w_deadlock * deadlock
        return r.astype(np.float32)
    r = w.w_coverage * cov - w_mixing * mixing - w.w_proximity * proximity - w.w_deadlock * deadlock
    return r.astype(np.float32)
