"""The per-robot reward of the RL-FSM hybrid (MODEL.md, "Reward"; the weights are ours).

r_i = w_c * C_own(t) - w_m * M(t) - w_p * [nearest sensed non-nestmate < SafeDist]
      - w_d * [i stood still >= deadlock_steps with no non-nestmate within SafeDist]

evaluated on the state a step leads to: ``metrics`` of that step, the readings sensed in the state
it produced, and its deadlock counters. The network never sees coverage or mixing; only this does.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from swarmwall.config import Config
from swarmwall.world.state import Readings, WorldState


def reward(cfg: Config, metrics: Mapping[str, np.ndarray], readings: Readings, state: WorldState) -> np.ndarray:
    """Rewards (B, N) float32.

    Args:
        metrics: name -> (B,) metrics of the step; reads "coverage_a", "coverage_b", "mixing"
            (fractions).
        readings: the readings sensed in ``state`` (after the step).
        state: the state after the step (its ``still`` counters and ``swarm`` ids).
    """
    w = cfg.rl.reward
    coverage = np.stack([metrics["coverage_a"], metrics["coverage_b"]], axis=1)  # (B, 2), by swarm id
    cov = coverage[:, state.swarm]  # (B, N): coverage of each robot's own swarm
    mixing = np.asarray(metrics["mixing"])[:, None]
    other = (readings.valid == 1) & (readings.same == 0)
    close = (other & (readings.dist < cfg.sensing.safe_dist)).any(axis=2)
    deadlock = state.still >= w.deadlock_steps
    r = w.w_coverage * cov - w.w_mixing * mixing - w.w_proximity * close - w.w_deadlock * deadlock
    return r.astype(np.float32)
