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

from numba import njit

from swarmwall.controllers.spec import EXTRA, ControllerSpec

NOTHING = 0
KIN = 1
NON_KIN = 2
STATES = ("nothing", "kin", "non_kin")
SPEC = ControllerSpec("minimal", 4, STATES, EXTRA[:3], needs_policy=False, section="minimal",
                      description="ternary line-of-sight sensor to wheel speeds (Mitrano et al. 2019 baseline)")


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
def wheel_speeds(seen, p):
    """(v_left, v_right) in m/s for a sensor reading."""
    if seen == KIN:
        return p.min_kin_l * p.speed, p.min_kin_r * p.speed
    if seen == NON_KIN:
        return p.min_other_l * p.speed, p.min_other_r * p.speed
    return p.min_nothing_l * p.speed, p.min_nothing_r * p.speed


@njit(cache=True, error_model="numpy")
def decide(b, i, heading, dist, aoa, same, valid, p):
    """Returns (state, heading, speed): the reading, the turned heading and the signed speed."""
    seen = read_sensor(b, i, dist, aoa, same, valid, p.min_beam, p.min_range)
    vl, vr = wheel_speeds(seen, p)
    v = 0.5 * (vl + vr)
    omega = (vr - vl) / p.min_wheel_base
    return seen, heading + omega * p.dt, v
