"""``crw``: the no-walling reference. Correlated random walk with collision avoidance only."""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmwall.controllers.api import ControllerSpec, go
from swarmwall.controllers.behaviours import collision_heading, crw_heading, task_steer

MOVING = 0
STATES = ("moving",)


@njit(inline="always", cache=True, error_model="numpy")
def decide(b, i, rep, seed, step, state, timer, heading, beacon, action, vel0, nbr, dist, aoa, same, mov, valid,
           wp, cp):
    """Always moving (``controllers.api``); ``beacon`` is the robot's sensed task bearing (NaN
    without a task), followed unless collision avoidance takes over."""
    h = collision_heading(b, i, heading, dist, aoa, valid, wp.r_avoid)
    if np.isnan(h):
        h = task_steer(heading, beacon, wp.task_gain)
    return go(MOVING, 0, crw_heading(seed, rep, step, i, h, wp.crw_sigma), wp.speed, 1)


SPEC = ControllerSpec("crw", STATES, (None,), needs_policy=False, decide=decide,
                      description="correlated random walk, never walls (reference)")
