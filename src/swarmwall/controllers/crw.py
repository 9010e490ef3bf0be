"""``crw``: the no-walling reference. Correlated random walk with collision avoidance only."""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmwall.controllers.behaviours import collision_heading, crw_heading, task_steer
from swarmwall.controllers.spec import ControllerSpec

MOVING = 0
STATES = ("moving",)
SPEC = ControllerSpec("crw", 0, STATES, (None,), needs_policy=False,
                      description="correlated random walk, never walls (reference)")


@njit(inline="always", cache=True, error_model="numpy")
def decide(b, i, rep, seed, step, heading, beacon, dist, aoa, valid, p):
    """Returns (state, heading, speed) of robot ``i`` of row ``b``; ``beacon`` is its sensed task
    bearing (NaN without a task), followed unless collision avoidance takes over."""
    h = collision_heading(b, i, heading, dist, aoa, valid, p.r_avoid)
    if np.isnan(h):
        h = task_steer(heading, beacon, p.task_gain)
    return MOVING, crw_heading(seed, rep, step, i, h, p.crw_sigma), p.speed
