"""The forage task's kernels (docs/tasks.md): the beacon a robot senses, arrivals, task metrics.

Each swarm s has a nest and a food disc (centres ``p.task_nest[s]``, ``p.task_food[s]``, radius
``p.task_radius``). A robot's target (``WorldState.target``) starts at TO_FOOD; when its centre is
inside the target's disc after a step's physics it switches target, and reaching the nest with food
completes a round trip (``WorldState.trips`` += 1). The robot senses only the bearing of its own
target, like a radio beacon: the true bearing from its position in its own frame plus
N(0, sigma_aoa) (the UWB angle-of-arrival noise), drawn from its own counter key (purpose
``rng.BEACON``), so no other draw changes. The task never reads another swarm's sites.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmwall import rng
from swarmwall.world.params import TASK_NONE
from swarmwall.world.sensing import wrap_angle
from swarmwall.world.state import MAX_SWARMS, TO_FOOD, TO_NEST

# Task columns of the kernel's metrics array, from the column the step gives: round trips completed
# by each swarm (cumulative, a..d), the fraction of robots standing still (the moving bit is 0:
# walling, standstill), and how many robots stopped in this step (a stretch of standing still began).
TASK_METRICS = tuple(f"trips_{c}" for c in "abcd")[:MAX_SWARMS] + ("stopped", "stop_starts")
N_TASK = len(TASK_METRICS)


@njit(inline="always", cache=True, error_model="numpy")
def beacon_bearing(b, i, rep, seed, step, pos, heading, swarm, target, p):
    """The noisy bearing (rad, robot frame, in [-pi, pi)) of robot ``i``'s task target, from the
    step's snapshot ``pos`` (B, N, 2) / ``heading`` (B, N); NaN without a task."""
    if p.task_kind == TASK_NONE:
        return np.nan
    s = swarm[i]
    if target[b, i] == TO_FOOD:
        tx = p.task_food[s, 0]
        ty = p.task_food[s, 1]
    else:
        tx = p.task_nest[s, 0]
        ty = p.task_nest[s, 1]
    a = np.arctan2(ty - pos[b, i, 1], tx - pos[b, i, 0]) - heading[b, i]
    if p.sigma_aoa > 0.0:
        a += p.sigma_aoa * rng.normal(seed, rep, step, i, rng.BEACON, 0)
    return wrap_angle(a)


@njit(cache=True, error_model="numpy")
def arrivals_row(b, pos, swarm, target, trips, p):
    """Switch the target of every robot of row ``b`` whose centre is inside its target disc
    (positions after the step's physics); a nest reached with food counts a trip."""
    r2 = p.task_radius * p.task_radius
    for i in range(pos.shape[1]):
        s = swarm[i]
        if target[b, i] == TO_FOOD:
            dx = pos[b, i, 0] - p.task_food[s, 0]
            dy = pos[b, i, 1] - p.task_food[s, 1]
            if dx * dx + dy * dy <= r2:
                target[b, i] = TO_NEST
        else:
            dx = pos[b, i, 0] - p.task_nest[s, 0]
            dy = pos[b, i, 1] - p.task_nest[s, 1]
            if dx * dx + dy * dy <= r2:
                target[b, i] = TO_FOOD
                trips[b, i] += 1


@njit(cache=True, error_model="numpy")
def task_metrics_row(b, swarm, trips, moving, moving0, has_prev, metrics, col):
    """The task columns of row ``b`` into ``metrics[b, col:col + N_TASK]``: trips per swarm, the
    fraction of robots stopped (moving bit 0) and the robots that stopped this step (moving in
    ``moving0`` (N,), the bits before the step, and not now; 0 without ``has_prev``)."""
    n = swarm.shape[0]
    for c in range(N_TASK):
        metrics[b, col + c] = 0.0
    stopped = 0
    starts = 0
    for i in range(n):
        metrics[b, col + swarm[i]] += trips[b, i]
        if moving[b, i] == 0:
            stopped += 1
            if has_prev and moving0[i] == 1:
                starts += 1
    metrics[b, col + MAX_SWARMS] = stopped / n
    metrics[b, col + MAX_SWARMS + 1] = starts
