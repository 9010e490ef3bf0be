"""``continuous``: the environments' controller for continuous control and in-kernel drivers.

Each robot has a kind (``ContinuousParams.kind``, (N,)):

- ``LEARN``: continuous control. Its action ``cp.actions[b, i]`` = (turn rate rad/s, speed m/s),
  written by the environment before each step, is clipped to [-turn_rate_max, turn_rate_max] and
  [0, world.speed] (a non-finite value counts as 0); the heading turns by turn rate x dt, and a
  robot with speed > 0 moves along it, unless the collision-avoidance safety layer of every
  controller (``behaviours.collision_heading``) turns it away from a robot in front closer than
  r_avoid; the physics and the walls then act as for every controller. A robot at speed 0 is in
  STANDSTILL. With ``continuous.hybrid`` a robot that stops is committed for max(1, T) steps with
  the moving-nestmate reset, as the RL controller's STANDSTILL (its actions are ignored meanwhile).
- ``MODES``: one of the four RL modes from the step's ``action``, executed exactly as ``rl`` does.
- ``SM``, ``CRW``, ``POTENTIAL``: the built-in controller's own decision (a driven swarm).

State codes: the SM's first (moving, walling, avoiding: an SM robot's own codes; a moving
continuous robot, a CRW or potential robot is "moving"), then the RL modes (``MODE_BASE`` + mode),
whose STANDSTILL is also the state of a continuous robot at speed 0.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from swarmwall.config import ContinuousConfig
from swarmwall.controllers import crw, potential, rl, sm
from swarmwall.controllers.api import AWAY_OTHER, AWAY_SAME, STILL, ControllerSpec, go
from swarmwall.controllers.behaviours import SAME, any_within, collision_heading

LEARN, MODES, SM, CRW, POTENTIAL = 0, 1, 2, 3, 4
KINDS = {"learn": LEARN, "modes": MODES, "sm": SM, "crw": CRW, "potential": POTENTIAL}
"""The robot kinds by name: the learners' two action types, then the drivers."""

MOVING, WALLING, AVOIDING = sm.MOVING, sm.WALLING, sm.AVOIDING
MODE_BASE = 3
STANDSTILL = MODE_BASE + rl.STANDSTILL
STATES = sm.STATES + rl.MODES


class ContinuousParams(NamedTuple):
    """The controller's record: ``actions`` (B, N, 2) float64 (turn rate, speed) of the learners,
    written in place before each step; ``kind`` (N,) int8 of each robot; the clipping limits; the
    hybrid timer flag; the potential baseline's parameters (``potential.PotentialParams``' fields, by
    name, for its driven robots: numba's parallel kernels take no record nested in a record)."""

    actions: np.ndarray
    kind: np.ndarray
    turn_max: float
    hybrid: bool
    alpha: float
    d_same: float
    d_other: float
    damping: float
    accel: float


def record(cfg, batch: int, kind: np.ndarray | None = None, section: ContinuousConfig | None = None
           ) -> ContinuousParams:
    """A record for ``batch`` worlds of ``cfg`` (zero actions; ``kind`` (N,) default every robot
    LEARN; ``section`` default ``cfg.continuous``)."""
    n = cfg.n_robots
    kind = np.zeros(n, np.int8) if kind is None else np.ascontiguousarray(kind, np.int8)
    if kind.shape != (n,):
        raise ValueError(f"kind must have shape {(n,)}, got {kind.shape}")
    c = cfg.continuous if section is None else section
    return ContinuousParams(np.zeros((int(batch), n, 2)), kind, float(c.turn_rate_max), bool(c.hybrid),
                            *potential.params(cfg, cfg.potential))


def params(cfg, section: ContinuousConfig) -> ContinuousParams:
    """The record of a run outside the environments (``run.reps`` worlds, zero actions: every robot stands)."""
    return record(cfg, cfg.run.reps, section=section)


@njit(inline="always", cache=True, error_model="numpy")
def _out(st, tm, h, v, vx, vy, bit):
    """One return type for every kind's decision."""
    return np.int64(st), np.int64(tm), np.float64(h), np.float64(v), np.float64(vx), np.float64(vy), \
        np.int64(1 if bit else 0)


@njit(inline="always", cache=True, error_model="numpy")
def steer(b, i, heading, timer, dist, aoa, same, mov, valid, wp, cp):
    """A continuous robot's decision (module docstring)."""
    hold = max(1, wp.timer_steps)
    if cp.hybrid and timer > 0:
        if any_within(b, i, dist, same, valid, SAME, wp.r_enc, True, mov):
            timer = hold
        return go(STANDSTILL, timer - 1, heading, 0.0, 0)
    turn = 0.0
    speed = 0.0
    if b < cp.actions.shape[0] and i < cp.actions.shape[1]:
        turn = cp.actions[b, i, 0]
        speed = cp.actions[b, i, 1]
    turn = min(max(turn, -cp.turn_max), cp.turn_max) if np.isfinite(turn) else 0.0
    speed = min(max(speed, 0.0), wp.speed) if np.isfinite(speed) else 0.0
    h = heading + turn * wp.dt
    if speed <= 0.0:
        return go(STANDSTILL, hold - 1 if cp.hybrid else 0, h, 0.0, 0)
    ca = collision_heading(b, i, heading, dist, aoa, valid, wp.r_avoid)
    if not np.isnan(ca):
        h = ca
    return go(MOVING, 0, h, speed, 1)


@njit(cache=True, error_model="numpy")
def decide(b, i, rep, seed, step, state, timer, heading, beacon, action, vel0, nbr, dist, aoa, same, mov, valid,
           wp, cp):
    """The decision of robot ``i`` by its kind (``controllers.api``)."""
    kind = cp.kind[i] if i < cp.kind.shape[0] else LEARN
    if kind == SM:
        st, tm, h, v, vx, vy, bit = sm.decide(b, i, rep, seed, step, state, timer, heading, beacon, action, vel0,
                                              nbr, dist, aoa, same, mov, valid, wp, ())
        return _out(st, tm, h, v, vx, vy, bit)
    if kind == CRW:
        st, tm, h, v, vx, vy, bit = crw.decide(b, i, rep, seed, step, state, timer, heading, beacon, action, vel0,
                                               nbr, dist, aoa, same, mov, valid, wp, ())
        return _out(st, tm, h, v, vx, vy, bit)
    if kind == POTENTIAL:
        st, tm, h, v, vx, vy, bit = potential.decide(b, i, rep, seed, step, state, timer, heading, beacon, action,
                                                     vel0, nbr, dist, aoa, same, mov, valid, wp, cp)
        return _out(st, tm, h, v, vx, vy, bit)
    if kind == MODES:
        st, tm, h, v, vx, vy, bit = rl.decide(b, i, rep, seed, step, state, timer, heading, beacon, action, vel0,
                                              nbr, dist, aoa, same, mov, valid, wp, ())
        return _out(st + MODE_BASE, tm, h, v, vx, vy, bit)
    st, tm, h, v, vx, vy, bit = steer(b, i, heading, timer, dist, aoa, same, mov, valid, wp, cp)
    return _out(st, tm, h, v, vx, vy, bit)


SPEC = ControllerSpec("continuous", STATES, (None, STILL, AWAY_OTHER, AWAY_SAME, AWAY_OTHER, STILL, None),
                      needs_policy=False, decide=decide, params=params, section="continuous",
                      config=ContinuousConfig,
                      description="continuous control (turn rate, speed) from the envs' actions, and in-kernel "
                      "drivers (docs/env.md); outside an env every robot stands")
