"""What a controller module uses: its spec, the shared state marks and the two ways to end a decision.

A controller's ``decide`` is a numba function called for each robot ``i`` of replication row ``b``
once per step, after every robot has sensed (all decide from the same snapshot)::

    decide(b, i, rep, seed, step, state, timer, heading, beacon, action, vel0,
           nbr, dist, aoa, same, mov, valid, wp, cp)
        -> (state, timer, heading, speed, vx, vy, moving)

Arguments: ``rep`` the replication id, ``seed`` the master seed and ``step`` the step index (the
keys of ``swarmwall.rng``'s counter-based draws); ``state``/``timer`` the robot's state code and
timer; ``heading`` (rad); ``beacon`` the sensed bearing of its task target (NaN without a task);
``action`` its mode from the policy (controllers with ``needs_policy``; 0 otherwise); ``vel0`` (N, 2)
the row's velocities at the start of the step (what the robots broadcast); the readings
``nbr, dist, aoa, same, mov, valid`` (B, N, K) arrays of ``world.state.Readings``, read at
``[b, i, slot]``, nearest first, valid slots first; ``wp`` the world parameters
(``world.params.KernelParams``: speed, dt, radius, ranges, ...); ``cp`` the controller's own record
(``ControllerSpec.params``). It returns its result through :func:`go` (a heading and a speed) or
:func:`go_velocity` (a velocity); ``moving`` is the moving bit the robot broadcasts next step.
The readings are all it sees: never true positions. The behaviours of ``controllers.behaviours``
(collision avoidance, moving away from a kind of robot, the correlated random walk, steering to the
task beacon) are re-exported here for controllers of other packages.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmwall.controllers.behaviours import (
    OTHER,
    SAME,
    any_within,
    away_heading,
    collision_heading,
    crw_heading,
    task_steer,
)
from swarmwall.controllers.spec import AWAY_OTHER, AWAY_SAME, EXTRA, MAX_STATES, STILL, ControllerSpec, no_params
from swarmwall.errors import StateCodeError
from swarmwall.world.sensing import wrap_angle


@njit(inline="always", cache=True, error_model="numpy")
def go(state, timer, heading, speed, moving):
    """The decision to move at ``speed`` (m/s, may be 0 or negative) along ``heading`` (rad, any
    turn): the heading wrapped to [-pi, pi) and the velocity along it."""
    h = wrap_angle(heading)
    if speed != 0.0:
        return state, timer, h, speed, speed * np.cos(h), speed * np.sin(h), moving
    return state, timer, h, speed, 0.0, 0.0, moving


@njit(inline="always", cache=True, error_model="numpy")
def go_velocity(state, timer, heading, vx, vy):
    """The decision to move with velocity (vx, vy) m/s: the robot faces along it (keeps
    ``heading`` when standing still) and broadcasts the moving bit while its speed is above 0."""
    v = np.sqrt(vx * vx + vy * vy)
    h = wrap_angle(np.arctan2(vy, vx) if v > 0.0 else heading)
    return state, timer, h, v, vx, vy, v > 0.0


@njit(inline="always", cache=True, error_model="numpy")
def given(b, i, rep, seed, step, state, timer, heading, beacon, action, vel0, nbr, dist, aoa, same, mov, valid,
          wp, cp):
    """The decision of a plain-Python controller (``ControllerSpec.python``), made before the step
    for every robot: ``cp`` is its (state, timer, heading, speed, moving) (B, N) arrays."""
    return go(cp[0][b, i], cp[1][b, i], cp[2][b, i], cp[3][b, i], cp[4][b, i])


def python_decisions(spec: ControllerSpec, readings, state, wp, cp) -> tuple:
    """The step's decisions of the plain-Python controller ``spec``: it is called as
    ``spec.python(readings, state, wp, cp)`` with this step's ``world.state.Readings`` (B, N, K
    arrays), the ``WorldState`` (its ``ctrl``, ``timer``, ``heading`` (B, N), ``reps``, ``step``),
    the world parameters and its own record, and returns (state, timer, heading, speed, moving), each
    (B, N) or broadcastable to it; the kernel then wraps the headings and moves the robots as
    :func:`go` does. The task beacon is not given: such a controller ignores a task."""
    shape = state.ctrl.shape
    out = spec.python(readings, state, wp, cp)
    if len(out) != 5:
        raise ValueError(f"controller {spec.name}: python must return (state, timer, heading, speed, moving)")
    kinds = (np.int64, np.int64, np.float64, np.float64, np.int64)
    arrays = tuple(np.ascontiguousarray(np.broadcast_to(np.asarray(a, k), shape))
                   for a, k in zip(out, kinds, strict=True))
    if arrays[0].size and not (0 <= arrays[0].min() and arrays[0].max() < len(spec.states)):
        bad = sorted({int(c) for c in np.unique(arrays[0]) if not 0 <= c < len(spec.states)})
        raise StateCodeError(f"controller {spec.name!r}: its python decisions returned a state code outside "
                             f"0..{len(spec.states) - 1} at step {int(state.step) + 1} (codes "
                             f"{', '.join(map(str, bad))}); a state code indexes ControllerSpec.states")
    return arrays


__all__ = ["AWAY_OTHER", "AWAY_SAME", "EXTRA", "MAX_STATES", "OTHER", "SAME", "STILL", "ControllerSpec",
           "any_within", "away_heading", "collision_heading", "crw_heading", "given", "go", "go_velocity",
           "no_params", "python_decisions", "task_steer"]
