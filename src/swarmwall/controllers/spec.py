"""What the rest of the package knows about a controller: one :class:`ControllerSpec` per controller
module (its ``SPEC``), collected by the registry in ``controllers/__init__.py``. A controller of
another package declares its ``SPEC`` the same way (docs/plugins.md)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from swarmwall.plugins import section_keys

Mark = tuple[int, int, int] | None  # RGB of the centre dot drawn on a robot in a state; None: no dot

# The palette of state marks, shared so that the same behaviour looks the same in every controller.
STILL = (225, 87, 89)  # walling / standing still
AWAY_OTHER = (78, 121, 167)  # moving away from non-nestmates
AWAY_SAME = (89, 161, 79)  # moving away from nestmates
EXTRA = ((237, 201, 72), (118, 183, 178), (175, 122, 161), (156, 117, 95))  # states with no shared meaning

MAX_STATES = 8
"""The most state (or mode) codes a controller may have: the kernels count the robots in each."""


def no_params(cfg: Any, section: Any) -> tuple:
    """The parameter record of a controller with no numbers of its own: an empty tuple."""
    return ()


@dataclass(frozen=True)
class ControllerSpec:
    """A controller as the registry, the kernels, the stored metrics and the viewer see it.

    ``states``: the names of its state (or mode) codes, index = code, stored as ``n_<state>``
    metrics; ``marks``: one :data:`Mark` per state; ``needs_policy``: free robots ask a policy for
    their mode each step; ``decide``: its numba decision function (``controllers.api`` states its
    arguments and result); ``params(cfg, section)``: its own parameter record for the kernels (a
    NamedTuple of numbers and arrays, or ``()``) from the config and its validated section;
    ``section``/``config``: the name of its config section and the pydantic model of it (None: it
    has no numbers of its own); ``source``: where it comes from ("swarmwall", or the distribution
    and entry point that installed it). ``python``: instead of ``decide``, a plain-Python
    vectorised decision over every robot of every replication, called by ``Session`` each step (the
    slow path, for prototyping; ``controllers.api.python_decisions`` states its arguments).
    """

    name: str
    states: tuple[str, ...]
    marks: tuple[Mark, ...]
    needs_policy: bool
    description: str
    decide: Any = None
    params: Callable[[Any, Any], tuple] = no_params
    section: str | None = None
    config: type | None = None
    source: str = "swarmwall"
    python: Callable[..., tuple] | None = None

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise ValueError(f"controller name {self.name!r} must be an identifier")
        if not 1 <= len(self.states) <= MAX_STATES:
            raise ValueError(f"controller {self.name}: 1 to {MAX_STATES} states, got {len(self.states)}")
        if len(self.marks) != len(self.states):
            raise ValueError(f"controller {self.name}: one mark per state ({len(self.states)}), got {len(self.marks)}")
        if (self.section is None) != (self.config is None):
            raise ValueError(f"controller {self.name}: give both section and config, or neither")
        if self.python is None and not hasattr(self.decide, "py_func"):
            raise ValueError(f"controller {self.name}: decide must be a numba @njit function (or give python)")
        if self.python is not None and (self.decide is not None or self.needs_policy):
            raise ValueError(f"controller {self.name}: a python controller has no numba decide and no policy")

    @property
    def n_modes(self) -> int:
        """The modes a policy picks from (controllers with ``needs_policy``): its state codes 0..n-1."""
        return len(self.states)

    def config_keys(self) -> list[str]:
        """``section.key`` of each of its own config values."""
        return section_keys(self.section, self.config)
