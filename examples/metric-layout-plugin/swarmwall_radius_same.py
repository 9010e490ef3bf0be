"""``radius_same``: the fraction of nestmates among a robot's neighbours within a radius, averaged.

The local homogeneity used throughout the segregation literature: for each robot, the share of the
robots closer than ``radius_same.radius`` (centre to centre, true positions) that belong to its own
swarm, averaged over the robots that have at least one such neighbour. 1 when every swarm keeps to
itself, about the swarm's share of the robots when the swarms are well mixed; NaN in the rare step
where no robot has a neighbour in range. swarmwall's own ``knn_same`` counts a fixed number of
nearest robots, however far; this one counts a fixed neighbourhood, however crowded.

Install this package next to swarmwall (``pip install -e .``): ``swarmwall metrics`` lists it, and
``--set 'metrics.plugins=["radius_same"]'`` adds its column to a run's metrics.parquet.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from pydantic import BaseModel, ConfigDict, Field

from swarmwall.metrics.spec import MetricSpec


class RadiusSameConfig(BaseModel):
    """The ``[radius_same]`` config section."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    radius: float = Field(1.0, gt=0, le=1e4, description="neighbourhood radius, m")


class RadiusSameParams(NamedTuple):
    r2: float  # radius squared, m^2


def params(cfg, section: RadiusSameConfig) -> RadiusSameParams:
    return RadiusSameParams(float(section.radius) ** 2)


@njit(cache=True, error_model="numpy")
def measure(b, pos, prev, heading, vel, ctrl, swarm, wp, mp):
    """All pairs of row ``b``, O(N^2): fine for the paper's 60 robots."""
    n = pos.shape[1]
    total = 0.0
    counted = 0
    for i in range(n):
        near = 0
        mates = 0
        for j in range(n):
            if j == i:
                continue
            dx = pos[b, j, 0] - pos[b, i, 0]
            dy = pos[b, j, 1] - pos[b, i, 1]
            if dx * dx + dy * dy < mp.r2:
                near += 1
                mates += 1 if swarm[j] == swarm[i] else 0
        if near > 0:
            total += mates / near
            counted += 1
    return total / counted if counted > 0 else np.nan


SPEC = MetricSpec("radius_same", "mean fraction of nestmates among each robot's neighbours within "
                  "radius_same.radius", measure=measure, params=params, section="radius_same",
                  config=RadiusSameConfig)
