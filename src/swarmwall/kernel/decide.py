"""The decide stage: every robot of a row decides from the step's readings, through the
controller's ``decide`` (``controllers.api``), bound as ``DECIDE`` per controller
(``kernel.specialise``); and the policy stage of the block loop, ``CHOOSE``, which picks the modes of
a controller with a policy inside the kernel (the RL controller's table policy, ``rl.table_rollout``)
or does nothing.
"""

from __future__ import annotations

from numba import njit

from swarmwall.controllers.behaviours import OTHER, any_within
from swarmwall.world.task import beacon_bearing

# Bound per controller by kernel.specialise; never called unbound.
DECIDE = None
CHOOSE = None
POLICY_SCRATCH = None


@njit(inline="always", cache=True, error_model="numpy")
def _decide_robot(b, i, rep, seed, step, pos, heading, vel, vel0, ctrl, timer, moving, still, swarm, target,
                  actions, nbr, dist, aoa, same, mov, valid, p, cp):
    """Robot ``i`` of row ``b`` decides from its readings (and its task beacon) and sets its state,
    heading, velocity and moving bit; ``still`` counts the steps it stands still away from
    non-nestmates. ``vel0`` (N, 2) is the row's velocities at the start of the step; ``pos`` is
    only read for the beacon's bearing."""
    h0 = heading[b, i]
    beacon = beacon_bearing(b, i, rep, seed, step, pos, heading, swarm, target, p)
    st, tm, h, v, vx, vy, bit = DECIDE(b, i, rep, seed, step, ctrl[b, i], timer[b, i], h0, beacon, actions[b, i],
                                       vel0, nbr, dist, aoa, same, mov, valid, p, cp)
    ctrl[b, i] = st
    timer[b, i] = tm
    heading[b, i] = h
    moving[b, i] = bit
    vel[b, i, 0] = vx
    vel[b, i, 1] = vy
    if v == 0.0 and not any_within(b, i, dist, same, valid, OTHER, p.safe_dist, False, mov):
        still[b, i] += 1
    else:
        still[b, i] = 0


# Per-robot loops run without the runtime's reference counting (``_nrt=False``: they allocate
# nothing): every array an inlined helper takes is otherwise counted up and down atomically on
# each call, per robot, which cost more than many of the helpers' own work (docs/benchmarks.md).
@njit(cache=True, error_model="numpy", _nrt=False)
def decide_row(b, lo, hi, rep, seed, step, pos, heading, vel, vel0, ctrl, timer, moving, still, swarm, target,
               actions, nbr, dist, aoa, same, mov, valid, p, cp):
    """Robots lo .. hi - 1 of row ``b`` decide (``_decide_robot``); ``vel0`` (N, 2) as there."""
    for i in range(lo, hi):
        _decide_robot(b, i, rep, seed, step, pos, heading, vel, vel0, ctrl, timer, moving, still, swarm,
                      target, actions, nbr, dist, aoa, same, mov, valid, p, cp)


@njit(inline="always", cache=True)
def no_policy_scratch(n, k, policy):
    """The policy stage's scratch of a controller without an in-kernel policy: none."""
    return ()


@njit(inline="always", cache=True)
def no_choice(b, timer, dist, aoa, same, valid, p, actions, scratch, policy):
    """The policy stage of a controller without an in-kernel policy: the modes stay 0."""
    return
