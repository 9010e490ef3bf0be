"""``minimal``: the minimalistic segregation controller of Mitrano, Burklund, Giancola & Pinciroli
(MRS 2019). See docs/baselines.md for the parameter set and its provenance.

A ternary line-of-sight sensor looks along the robot's heading: it reads NON_KIN or KIN when the
nearest sensed robot inside the beam (|angle of arrival| <= half-angle, noisy distance <= sensor
range) is a non-nestmate or a nestmate, and NOTHING otherwise. Each reading maps to a fixed pair of
wheel speeds (fractions of the top speed) of a differential-drive robot with wheel base l:
v = (v_l + v_r) / 2, omega = (v_r - v_l) / l; the heading turns by omega dt and the robot then moves
v dt along it (v may be negative: the robot backs up). The reading is the controller state, so the
stored ``n_<state>`` columns count what the robots see.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from numba import njit

from swarmwall.config import MinimalConfig
from swarmwall.controllers.api import EXTRA, ControllerSpec, go

NOTHING = 0
KIN = 1
NON_KIN = 2
STATES = ("nothing", "kin", "non_kin")


class MinimalParams(NamedTuple):
    """The ``minimal`` section in SI units (``MinimalConfig``): the beam's half-angle in radians,
    the wheel speeds as fractions of ``world.speed``."""

    beam: float
    sensor_range: float
    wheel_base: float
    nothing_l: float
    nothing_r: float
    kin_l: float
    kin_r: float
    other_l: float
    other_r: float


def params(cfg, section: MinimalConfig) -> MinimalParams:
    return MinimalParams(math.radians(section.beam_deg), float(section.sensor_range), float(section.wheel_base),
                         float(section.wheels_nothing[0]), float(section.wheels_nothing[1]),
                         float(section.wheels_kin[0]), float(section.wheels_kin[1]),
                         float(section.wheels_other[0]), float(section.wheels_other[1]))


@njit(cache=True, error_model="numpy")
def read_sensor(b, i, dist, aoa, same, valid, beam, sensor_range):
    """NOTHING, KIN or NON_KIN for robot ``i`` of row ``b`` from its (B, N, K) readings."""
    k = dist.shape[2]
    best = sensor_range
    seen = NOTHING
    found = False
    for s in range(k):
        if valid[b, i, s] == 0:
            break
        d = dist[b, i, s]
        if abs(aoa[b, i, s]) <= beam and d <= sensor_range and (not found or d < best):
            best = d
            found = True
            seen = KIN if same[b, i, s] == 1 else NON_KIN
    return seen


@njit(cache=True, error_model="numpy")
def wheel_speeds(seen, speed, c):
    """(v_left, v_right) in m/s for a sensor reading; ``speed`` the top speed, ``c`` the
    controller's parameters."""
    if seen == KIN:
        return c.kin_l * speed, c.kin_r * speed
    if seen == NON_KIN:
        return c.other_l * speed, c.other_r * speed
    return c.nothing_l * speed, c.nothing_r * speed


@njit(cache=True, error_model="numpy")
def decide(b, i, rep, seed, step, state, timer, heading, beacon, action, vel0, nbr, dist, aoa, same, mov, valid,
           wp, cp):
    """The reading is the state; the heading turns by omega dt, the robot moves at the signed speed
    (``controllers.api``) and broadcasts the moving bit unless that speed is 0."""
    seen = read_sensor(b, i, dist, aoa, same, valid, cp.beam, cp.sensor_range)
    vl, vr = wheel_speeds(seen, wp.speed, cp)
    v = 0.5 * (vl + vr)
    omega = (vr - vl) / cp.wheel_base
    return go(seen, 0, heading + omega * wp.dt, v, v != 0.0)


SPEC = ControllerSpec("minimal", STATES, EXTRA[:3], needs_policy=False, decide=decide, params=params,
                      section="minimal", config=MinimalConfig,
                      description="ternary line-of-sight sensor to wheel speeds (Mitrano et al. 2019 baseline)")
