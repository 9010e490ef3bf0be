"""The low-level behaviours of ``swarmwall.controllers.behaviours`` for one robot, in plain Python.

A robot's readings are a sequence of ``Reading`` (distance m, angle of arrival rad in the robot's
frame, same-swarm bit, moving bit), nearest first as the simulator orders them. Every function
performs the numba kernel's float operations in the same order (the same sums, the same libm
calls), so that the decisions are bit-identical; tests/test_robot.py replays simulator
trajectories robot by robot to check it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from swarmwall.robot import rng

OTHER = 0  # select non-nestmates
SAME = 1  # select nestmates
_TWO_PI = 2.0 * math.pi
_NAN = float("nan")


class Reading(NamedTuple):
    """One sensed neighbour: distance (m), angle of arrival (rad, robot frame, [-pi, pi)),
    same-swarm bit, moving bit (from its UWB packet)."""

    distance: float
    aoa: float
    same: int
    moving: int


# As ``world.sensing``: beyond this the subtraction loop would take more than a few turns (or
# forever, for inf), so the exact float remainder takes over.
_WRAP_LOOP_MAX = 8.0 * math.pi


def wrap_angle(a: float) -> float:
    """Angle in [-pi, pi); NaN for a non-finite angle. The kernel's ``world.sensing.wrap_angle``
    operation for operation (``fmod`` is exact, so the two agree bit for bit on every float)."""
    if not math.isfinite(a):
        return _NAN
    if abs(a) > _WRAP_LOOP_MAX:
        a = math.fmod(a, _TWO_PI)
    while a >= math.pi:
        a -= _TWO_PI
    while a < -math.pi:
        a += _TWO_PI
    return a


def crw_heading(seed: int, rep: int, step: int, robot: int, heading: float, sigma: float) -> float:
    """Correlated random walk: heading plus N(0, sigma) from the counter-keyed generator."""
    return heading + sigma * rng.normal(seed, rep, step, robot, rng.CRW, 0)


def collision_heading(readings, heading: float, r_avoid: float) -> float:
    """Facing directly away from the nearest robot closer than ``r_avoid`` if it is in front
    (|bearing| < 90 degrees); NaN otherwise."""
    best = r_avoid
    arg = -1
    for s, r in enumerate(readings):
        if r.distance < best:
            best = r.distance
            arg = s
    if arg >= 0 and abs(readings[arg].aoa) < 0.5 * math.pi:
        return heading + readings[arg].aoa + math.pi
    return _NAN


def away_heading(readings, heading: float, which: int, within: float) -> float:
    """Directly away from the sum of unit vectors towards the robots of kind ``which`` closer than
    ``within``; NaN when there are none or they cancel."""
    sx = 0.0
    sy = 0.0
    found = False
    for r in readings:
        if r.same == which and r.distance < within:
            a = heading + r.aoa
            sx += math.cos(a)
            sy += math.sin(a)
            found = True
    if not found or (sx == 0.0 and sy == 0.0):
        return _NAN
    return math.atan2(-sy, -sx)


def any_within(readings, which: int, within: float, need_moving: bool) -> bool:
    """A robot of kind ``which`` closer than ``within`` (broadcasting "moving" if ``need_moving``)."""
    return any(r.same == which and r.distance < within and (not need_moving or r.moving == 1) for r in readings)
