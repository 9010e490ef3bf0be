"""``rl``: the low-level half of the paper's RL-FSM hybrid (sec. 2.2).

Every step, each robot not committed to a STANDSTILL executes the mode a shared Q-network picked
for it (the network lives in ``swarmwall.rl``; this kernel only executes modes). STANDSTILL commits
the robot for max(1, T) steps with the same moving-nestmate reset as the SM's walling timer. A
safety layer the network cannot override applies collision avoidance (and the physics prevents
overlaps).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmwall.controllers.api import AWAY_OTHER, AWAY_SAME, STILL, ControllerSpec, go
from swarmwall.controllers.behaviours import (
    OTHER,
    SAME,
    any_within,
    away_heading,
    collision_heading,
    crw_heading,
    task_steer,
)

AVOID_NESTMATE = 0
AVOID_NON_NESTMATE = 1
STANDSTILL = 2
RANDOM_WALK = 3
MODES = ("avoid_nestmate", "avoid_non_nestmate", "standstill", "random_walk")
STATES = MODES
N_ACTIONS = 4


@njit(cache=True, error_model="numpy")
def decide(b, i, rep, seed, step, state, timer, heading, beacon, action, vel0, nbr, dist, aoa, same, mov, valid,
           wp, cp):
    """The mode's execution (``controllers.api``); every mode but STANDSTILL broadcasts the moving bit."""
    st, tm, h, v = execute(b, i, rep, seed, step, heading, beacon, state, timer, action, dist, aoa, same, mov,
                           valid, wp)
    return go(st, tm, h, v, 0 if st == STANDSTILL else 1)


@njit(inline="always", cache=True, error_model="numpy")
def execute(b, i, rep, seed, step, heading, beacon, mode, timer, action, dist, aoa, same, mov, valid, p):
    """Returns (mode, timer, heading, speed). ``timer`` counts the standstill steps still owed;
    a robot with ``timer > 0`` ignores ``action``. ``beacon``: the sensed task bearing (NaN without
    a task); RANDOM_WALK follows it (the task's "work" mode)."""
    hold = max(1, p.timer_steps)
    if timer > 0:
        if any_within(b, i, dist, same, valid, SAME, p.r_enc, True, mov):
            timer = hold
        return STANDSTILL, timer - 1, heading, 0.0
    if action == STANDSTILL:
        return STANDSTILL, hold - 1, heading, 0.0
    h = np.nan
    if action == AVOID_NESTMATE:
        h = away_heading(b, i, heading, dist, aoa, same, valid, SAME, np.inf)
    elif action == AVOID_NON_NESTMATE:
        h = away_heading(b, i, heading, dist, aoa, same, valid, OTHER, np.inf)
    if np.isnan(h):  # RANDOM_WALK, or nobody of that kind sensed
        h = crw_heading(seed, rep, step, i, task_steer(heading, beacon, p.task_gain), p.crw_sigma)
    ca = collision_heading(b, i, heading, dist, aoa, valid, p.r_avoid)
    if not np.isnan(ca):
        h = ca
    return action, 0, h, p.speed


SPEC = ControllerSpec("rl", STATES, (AWAY_SAME, AWAY_OTHER, STILL, None), needs_policy=True, decide=decide,
                      description="the paper's RL-FSM hybrid (DQN picks the mode)")
