"""``sm``: the paper's finite-state-machine walling controller (Fig. 2, sec. 2.1).

States: MOVING (start), WALLING, AVOIDING (the paper's Avoid Non-Nestmate). Transitions are
evaluated in chain order within a step (WALLING -> AVOIDING -> MOVING), and the robot acts in the
state it ends in. Entering WALLING ends the chain: the robot stands still on the step it meets a
non-nestmate, so a timer of T steps holds it still for max(1, T) steps. With
``controller.nestmate_reset = false`` the MovingNestmateEncounter transition is left out: a wall
always ends when its timer does (not the paper's rule; docs/tasks.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmwall.controllers.api import AWAY_OTHER, STILL, ControllerSpec, go
from swarmwall.controllers.behaviours import (
    OTHER,
    SAME,
    any_within,
    away_heading,
    collision_heading,
    crw_heading,
    task_steer,
)

MOVING = 0
WALLING = 1
AVOIDING = 2
STATES = ("moving", "walling", "avoiding")


@njit(inline="always", cache=True, error_model="numpy")
def decide(b, i, rep, seed, step, state, timer, heading, beacon, action, vel0, nbr, dist, aoa, same, mov, valid,
           wp, cp):
    """The SM's decision (``controllers.api``); it broadcasts the moving bit in MOVING only."""
    st, tm, h, v = transition(b, i, rep, seed, step, heading, beacon, state, timer, dist, aoa, same, mov, valid, wp)
    return go(st, tm, h, v, 1 if st == MOVING else 0)


@njit(inline="always", cache=True, error_model="numpy")
def transition(b, i, rep, seed, step, heading, beacon, state, timer, dist, aoa, same, mov, valid, p):
    """Returns (state, timer, heading, speed) of robot ``i`` of row ``b`` after this step's
    transitions. ``beacon``: the sensed task bearing (NaN without a task), followed in MOVING."""
    if state == WALLING:
        if p.nestmate_reset and any_within(b, i, dist, same, valid, SAME, p.r_enc, True, mov):
            timer = p.timer_steps  # MovingNestmateEncounter: hold the wall
        else:
            timer -= 1
            if timer <= 0:
                state = AVOIDING
        if state == WALLING:
            return WALLING, timer, heading, 0.0
    if state == AVOIDING:
        away = away_heading(b, i, heading, dist, aoa, same, valid, OTHER, p.safe_dist)
        if not np.isnan(away):
            ca = collision_heading(b, i, heading, dist, aoa, valid, p.r_avoid)
            return AVOIDING, 0, (away if np.isnan(ca) else ca), p.speed
        state = MOVING  # AboveSafeDist
    # MOVING
    if any_within(b, i, dist, same, valid, OTHER, p.r_enc, False, mov):
        return WALLING, p.timer_steps, heading, 0.0
    ca = collision_heading(b, i, heading, dist, aoa, valid, p.r_avoid)
    h = task_steer(heading, beacon, p.task_gain) if np.isnan(ca) else ca
    return MOVING, 0, crw_heading(seed, rep, step, i, h, p.crw_sigma), p.speed


SPEC = ControllerSpec("sm", STATES, (None, STILL, AWAY_OTHER), needs_policy=False, decide=decide,
                      description="the paper's finite-state-machine walling controller")
