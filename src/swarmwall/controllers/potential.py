"""``potential``: differential potentials (Kumar, Garg & Kumar 2010; Santos, Pimenta & Chaimowicz
2014), from the same noisy local sensing as the walling controllers. See docs/baselines.md.

Double-integrator robots: with r_ij the sensed distance to neighbour j and e_ij the unit vector
towards it (from the sensed angle of arrival),

    u_i = sum_j U'(r_ij) e_ij - c sum_j (v_i - v_j),
    U(r) = alpha (0.5 (r - d_ij)^2 + ln r + d_ij / r),  U'(r) = alpha (r - d_ij)(1 + 1 / r^2),

over the sensed neighbours j (the K nearest within UWB range, after packet loss), d_ij = d_AA for
nestmates and d_AB > d_AA otherwise. U' vanishes only at r = d_ij, so each pair is pulled to its
preferred distance. The neighbour's velocity v_j is the one it broadcasts in its UWB packet (the
velocity it had at the start of the step, in the shared world frame, like the moving bit); a lost
packet loses both the range reading and the velocity. |u_i| is clamped to ``accel_max`` and the new
velocity v_i + u_i dt to the robots' top speed.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from swarmwall.config import PotentialConfig
from swarmwall.controllers.api import ControllerSpec, go_velocity

MOVING = 0
STATES = ("moving",)


class PotentialParams(NamedTuple):
    """The ``potential`` section in SI units (``PotentialConfig``)."""

    alpha: float
    d_same: float
    d_other: float
    damping: float
    accel: float


def params(cfg, section: PotentialConfig) -> PotentialParams:
    return PotentialParams(float(section.alpha), float(section.d_same), float(section.d_other),
                           float(section.damping), float(section.accel_max))


@njit(cache=True, error_model="numpy")
def decide(b, i, rep, seed, step, state, timer, heading, beacon, action, vel0, nbr, dist, aoa, same, mov, valid,
           wp, cp):
    """The new velocity of robot ``i`` of row ``b`` (``controllers.api``); its neighbours'
    velocities are what they broadcast (``vel0``)."""
    vx, vy = velocity(b, i, heading, beacon, vel0, nbr, dist, aoa, same, valid, wp, cp)
    return go_velocity(MOVING, 0, heading, vx, vy)


@njit(cache=True, error_model="numpy")
def velocity(b, i, heading, beacon, vel0, nbr, dist, aoa, same, valid, p, c):
    """New velocity (vx, vy) of robot ``i`` of row ``b``. ``vel0`` (N, 2) is the row's velocities at
    the start of the step (what the robots broadcast); readings are the (B, N, K) arrays; ``p`` the
    world parameters, ``c`` the controller's. With a task, ``beacon`` (the sensed bearing, NaN
    without one) adds a constant pull ``task_pot_gain`` towards the robot's target to the control
    (docs/tasks.md)."""
    k = dist.shape[2]
    vx = vel0[i, 0]
    vy = vel0[i, 1]
    ux = 0.0
    uy = 0.0
    # a noisy distance can be ~0; bodies are never closer than two radii, so cap the 1/r^2 term there
    r_min = 2.0 * p.radius
    for s in range(k):
        if valid[b, i, s] == 0:
            break
        r = max(dist[b, i, s], r_min)
        d = c.d_same if same[b, i, s] == 1 else c.d_other
        f = c.alpha * (r - d) * (1.0 + 1.0 / (r * r))
        a = heading + aoa[b, i, s]
        j = nbr[b, i, s]
        ux += f * np.cos(a) - c.damping * (vx - vel0[j, 0])
        uy += f * np.sin(a) - c.damping * (vy - vel0[j, 1])
    if not np.isnan(beacon):
        ux += p.task_pot_gain * np.cos(heading + beacon)
        uy += p.task_pot_gain * np.sin(heading + beacon)
    un = np.sqrt(ux * ux + uy * uy)
    if un > c.accel:
        ux *= c.accel / un
        uy *= c.accel / un
    vx += ux * p.dt
    vy += uy * p.dt
    vn = np.sqrt(vx * vx + vy * vy)
    if vn > p.speed:
        vx *= p.speed / vn
        vy *= p.speed / vn
    return vx, vy


SPEC = ControllerSpec("potential", STATES, (None,), needs_policy=False, decide=decide, params=params,
                      section="potential", config=PotentialConfig,
                      description="differential potentials, double integrators (Santos et al. 2014 baseline)")
