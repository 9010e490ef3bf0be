"""Low-level behaviours shared by the controllers, all from one robot's noisy readings.

Readings are the (B, N, K) arrays of ``world.state.Readings`` indexed at ``[b, i]``; slot 0 is the
nearest sensed robot and valid slots come first.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmwall import rng

OTHER = 0  # select non-nestmates
SAME = 1  # select nestmates


@njit(inline="always", cache=True)
def crw_heading(seed, rep, step, i, heading, sigma):
    """Correlated random walk: heading plus N(0, sigma)."""
    return heading + sigma * rng.normal(seed, rep, step, i, rng.CRW, 0)


@njit(inline="always", cache=True)
def task_steer(heading, beacon, gain):
    """The moving robot's heading before the CRW noise: turned towards its task beacon by ``gain``
    times the sensed bearing ``beacon`` (robot frame, rad); ``heading`` itself when there is no task
    (``beacon`` NaN), so the CRW is unchanged bit for bit."""
    if np.isnan(beacon):
        return heading
    return heading + gain * beacon


@njit(inline="always", cache=True, error_model="numpy")
def collision_heading(b, i, heading, dist, aoa, valid, r_avoid):
    """Collision avoidance: if the nearest sensed robot is closer than ``r_avoid`` and in front
    (|bearing| < 90 degrees), the heading facing directly away from it; otherwise NaN."""
    k = dist.shape[2]
    best = r_avoid
    arg = -1
    for s in range(k):
        if valid[b, i, s] == 0:
            break
        if dist[b, i, s] < best:
            best = dist[b, i, s]
            arg = s
    if arg >= 0 and abs(aoa[b, i, arg]) < 0.5 * np.pi:
        return heading + aoa[b, i, arg] + np.pi
    return np.nan


@njit(inline="always", cache=True, error_model="numpy")
def away_heading(b, i, heading, dist, aoa, same, valid, which, within):
    """Heading directly away from the sum of unit vectors towards the sensed robots of kind
    ``which`` (SAME / OTHER) closer than ``within``; NaN when there are none (or they cancel)."""
    k = dist.shape[2]
    sx = 0.0
    sy = 0.0
    found = False
    for s in range(k):
        if valid[b, i, s] == 0:
            break
        if same[b, i, s] == which and dist[b, i, s] < within:
            a = heading + aoa[b, i, s]
            sx += np.cos(a)
            sy += np.sin(a)
            found = True
    if not found or (sx == 0.0 and sy == 0.0):
        return np.nan
    return np.arctan2(-sy, -sx)


@njit(inline="always", cache=True, error_model="numpy")
def any_within(b, i, dist, same, valid, which, within, need_moving, mov):
    """True if a sensed robot of kind ``which`` is closer than ``within`` (and, when
    ``need_moving``, broadcasts the moving bit)."""
    k = dist.shape[2]
    for s in range(k):
        if valid[b, i, s] == 0:
            break
        if same[b, i, s] == which and dist[b, i, s] < within and (not need_moving or mov[b, i, s] == 1):
            return True
    return False
