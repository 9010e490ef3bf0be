"""What the rest of the package knows about a controller: one :class:`ControllerSpec` per controller
module (its ``SPEC``), collected by the registry in ``controllers/__init__.py``."""

from __future__ import annotations

from dataclasses import dataclass

Mark = tuple[int, int, int] | None  # RGB of the centre dot drawn on a robot in a state; None: no dot

# The palette of state marks, shared so that the same behaviour looks the same in every controller.
STILL = (225, 87, 89)  # walling / standing still
AWAY_OTHER = (78, 121, 167)  # moving away from non-nestmates
AWAY_SAME = (89, 161, 79)  # moving away from nestmates
EXTRA = ((237, 201, 72), (118, 183, 178), (175, 122, 161), (156, 117, 95))  # states with no shared meaning


@dataclass(frozen=True)
class ControllerSpec:
    """A controller as the registry, the stepper, the stored metrics and the viewer see it.

    ``id``: the step kernel's dispatch code (``world.step``); ``states``: the names of its state (or
    mode) codes, index = code, stored as ``n_<state>`` metrics; ``marks``: one :data:`Mark` per
    state; ``needs_policy``: free robots ask a policy for their mode each step; ``section``: the
    config section holding its own parameters (None: it has none).
    """

    name: str
    id: int
    states: tuple[str, ...]
    marks: tuple[Mark, ...]
    needs_policy: bool
    description: str
    section: str | None = None

    def __post_init__(self) -> None:
        if len(self.marks) != len(self.states):
            raise ValueError(f"controller {self.name}: one mark per state ({len(self.states)}), got {len(self.marks)}")
