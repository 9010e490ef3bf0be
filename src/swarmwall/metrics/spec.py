"""What the rest of the package knows about a metric: one :class:`MetricSpec` per metric, collected
by the registry in ``metrics/__init__.py``. A metric of another package declares its ``SPEC`` the
same way (docs/plugins.md).

A plug-in metric's ``measure`` is a numba function called for each replication row ``b`` once per
step, after the step's physics (and for the initial layout, with ``prev`` equal to the positions)::

    measure(b, pos, prev, heading, vel, ctrl, swarm, wp, mp) -> float

Arguments: ``pos`` (B, N, 2) the true positions after the step, ``prev`` (N, 2) row ``b``'s
positions before it, ``heading`` (B, N) rad, ``vel`` (B, N, 2) m/s, ``ctrl`` (B, N) int8 the
controller state codes, ``swarm`` (N,) int8 the swarm label of each robot (0 = A), ``wp`` the world
parameters (``world.params.KernelParams``: arena, radius, speed, dt, ranges, ...), ``mp`` the
metric's own record (``MetricSpec.params``: a NamedTuple of numbers or fixed-shape arrays, which
``measure`` reads by field name, ``mp.radius``; the kernels hand it over as a NumPy record,
:func:`as_record`, because numba's parallel loops cannot take a tuple of tuples). It must not write
to any of them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarmwall.plugins import section_keys

BUILT_IN_KERNEL = "kernel"
"""``MetricSpec.kind`` of the metrics the kernels compute themselves (hull, state counts, extra, task)."""
PLUGIN = "measure"
"""``MetricSpec.kind`` of a metric computed by its ``measure`` function."""


def no_params(cfg: Any, section: Any) -> tuple:
    """The parameter record of a metric with no numbers of its own: an empty tuple."""
    return ()


def as_record(values: Any, name: str) -> np.ndarray:
    """A metric's parameter record (a NamedTuple of numbers or arrays, or ``()``) as a one-element
    NumPy structured array with the same field names (``()``: one unused field)."""
    fields = getattr(values, "_fields", ())
    if not fields:
        return np.zeros(1, [("unused", np.int64)])
    dtype = []
    for field in fields:
        v = np.asarray(getattr(values, field))
        if v.dtype.kind not in "biuf":
            raise ValueError(f"metric {name}: parameter {field} must be a number or an array of numbers")
        dtype.append((field, v.dtype, v.shape) if v.ndim else (field, v.dtype))
    out = np.zeros(1, dtype)
    for field in fields:
        out[0][field] = getattr(values, field)
    return out


@dataclass(frozen=True)
class MetricSpec:
    """A metric as the registry, the kernels and the stored metrics see it.

    ``name``: its column name in ``metrics.parquet`` and in ``Rollout.metric``; ``measure``: its
    numba function (module docstring), None for the metrics the kernels compute in their own
    stages (``kind`` "kernel": the built-in ones, whose neighbour searches are shared); ``params(cfg,
    section)``: its own record of numbers for ``measure`` (a NamedTuple, or ``()``);
    ``section``/``config``: the name of its config section and its pydantic model (None: no numbers
    of its own); ``source``: "swarmwall" or the distribution and entry point that installed it;
    ``group``: what kind of metric it is, for ``swarmwall metrics`` ("paper", "extra", "plug-in").
    """

    name: str
    description: str
    measure: Any = None
    source: str = "swarmwall"
    group: str = "plug-in"
    params: Callable[[Any, Any], tuple] = no_params
    section: str | None = None
    config: type | None = None

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise ValueError(f"metric name {self.name!r} must be an identifier")
        if (self.section is None) != (self.config is None):
            raise ValueError(f"metric {self.name}: give both section and config, or neither")
        if self.measure is not None and not hasattr(self.measure, "py_func"):
            raise ValueError(f"metric {self.name}: measure must be a numba @njit function")

    @property
    def kind(self) -> str:
        return PLUGIN if self.measure is not None else BUILT_IN_KERNEL

    def config_keys(self) -> list[str]:
        """``section.key`` of each of its own config values."""
        return section_keys(self.section, self.config)
