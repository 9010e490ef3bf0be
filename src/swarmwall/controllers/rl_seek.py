"""``rl_seek``: the RL-FSM hybrid with a fifth mode, SEEK_NESTMATE (docs/seek-modes.md).

A variant of the paper's mode set, reported beside it, never instead of it: the paper's four modes
(``controllers.rl``, executed by its ``execute``) plus one that moves towards the sensed nestmates,
the one behaviour the RL study found missing ("nothing in the four modes draws a swarm together").

SEEK_NESTMATE heads along the mean bearing of the sensed nestmates (the sum of the unit vectors
towards them): the exact mirror of AVOID_NESTMATE, which heads directly away from the same sum, so
the two modes read the same readings the same way. With nobody of its swarm sensed it falls back to
the correlated random walk (as the avoid modes do), and the same collision-avoidance safety layer
overrides it. A free robot of this controller asks its policy for one of five modes; the network's
head has five outputs (``rl.controller = "rl_seek"`` when training).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmwall.controllers.api import AWAY_OTHER, AWAY_SAME, EXTRA, STILL, ControllerSpec, go
from swarmwall.controllers.behaviours import SAME, away_heading, collision_heading
from swarmwall.controllers.rl import MODES as PAPER_MODES
from swarmwall.controllers.rl import RANDOM_WALK, STANDSTILL, execute

SEEK_NESTMATE = 4
MODES = (*PAPER_MODES, "seek_nestmate")
STATES = MODES
TOWARDS = EXTRA[1]  # the mark of SEEK_NESTMATE


@njit(cache=True, error_model="numpy")
def decide(b, i, rep, seed, step, state, timer, heading, beacon, action, vel0, nbr, dist, aoa, same, mov, valid,
           wp, cp):
    """Modes 0-3 as ``controllers.rl``; SEEK_NESTMATE towards the mean bearing of the sensed
    nestmates, the CRW when none is sensed, collision avoidance over both."""
    if timer > 0 or action != SEEK_NESTMATE:
        st, tm, h, v = execute(b, i, rep, seed, step, heading, beacon, state, timer, action, dist, aoa, same, mov,
                               valid, wp)
        return go(st, tm, h, v, 0 if st == STANDSTILL else 1)
    away = away_heading(b, i, heading, dist, aoa, same, valid, SAME, np.inf)
    if np.isnan(away):  # nobody of its swarm sensed: the random walk (its CRW draw and safety layer)
        _, tm, h, v = execute(b, i, rep, seed, step, heading, beacon, state, timer, RANDOM_WALK, dist, aoa, same,
                              mov, valid, wp)
        return go(SEEK_NESTMATE, tm, h, v, 1)
    h = away + np.pi
    ca = collision_heading(b, i, heading, dist, aoa, valid, wp.r_avoid)
    if not np.isnan(ca):
        h = ca
    return go(SEEK_NESTMATE, 0, h, wp.speed, 1)


SPEC = ControllerSpec("rl_seek", STATES, (AWAY_SAME, AWAY_OTHER, STILL, None, TOWARDS), needs_policy=True,
                      decide=decide, description="the RL-FSM hybrid with a fifth mode, seek_nestmate "
                      "(docs/seek-modes.md; train with rl.controller = \"rl_seek\")")
