"""``retreat``: move straight away from sensed non-nestmates, else a correlated random walk.

A robot that senses non-nestmates closer than ``retreat.flee_dist`` turns directly away from them
(the heading opposite the sum of the unit vectors towards them) and moves at ``retreat.speed_frac``
times the top speed; otherwise it walks like the ``crw`` reference. Collision avoidance applies in
both states. The simplest segregation-by-repulsion rule, for comparison with walling: robots
never stop, so no wall forms, but each swarm is pushed off the other's ground.

Install this package next to swarmwall (``pip install -e .``) and ``swarmwall controllers`` lists
it; ``swarmwall simulate --controller retreat`` runs it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from pydantic import BaseModel, ConfigDict, Field

from swarmwall.controllers.api import (
    AWAY_OTHER,
    OTHER,
    ControllerSpec,
    away_heading,
    collision_heading,
    crw_heading,
    go,
    task_steer,
)

ROAMING = 0
RETREATING = 1
STATES = ("roaming", "retreating")


class RetreatConfig(BaseModel):
    """The ``[retreat]`` config section."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    flee_dist: float = Field(1.5, gt=0, le=1e4, description="retreat from non-nestmates closer than this, m")
    speed_frac: float = Field(1.0, gt=0, le=1, description="speed while retreating, fraction of world.speed")


class RetreatParams(NamedTuple):
    flee_dist: float
    speed_frac: float


def params(cfg, section: RetreatConfig) -> RetreatParams:
    return RetreatParams(float(section.flee_dist), float(section.speed_frac))


@njit(inline="always", cache=True, error_model="numpy")
def decide(b, i, rep, seed, step, state, timer, heading, beacon, action, vel0, nbr, dist, aoa, same, mov, valid,
           wp, cp):
    away = away_heading(b, i, heading, dist, aoa, same, valid, OTHER, cp.flee_dist)
    ca = collision_heading(b, i, heading, dist, aoa, valid, wp.r_avoid)
    if not np.isnan(away):
        return go(RETREATING, 0, away if np.isnan(ca) else ca, cp.speed_frac * wp.speed, 1)
    h = task_steer(heading, beacon, wp.task_gain) if np.isnan(ca) else ca
    return go(ROAMING, 0, crw_heading(seed, rep, step, i, h, wp.crw_sigma), wp.speed, 1)


SPEC = ControllerSpec("retreat", STATES, (None, AWAY_OTHER), needs_policy=False, decide=decide, params=params,
                      section="retreat", config=RetreatConfig,
                      description="move straight away from sensed non-nestmates, else a random walk")
