"""Controller registry: name -> :class:`~swarmwall.controllers.spec.ControllerSpec`.

Each controller module defines its state (or mode) codes, a numba ``decide`` function and its
``SPEC`` (kernel id, state names and marks, whether it needs a policy, its config section). Adding
a controller is its module plus one entry in ``_MODULES`` below, and a dispatch branch on its id in
the step kernel (``world.step``; numba cannot call through a table of functions). State codes index
the per-state robot counts stored with the metrics, named ``n_<state>``.
"""

from __future__ import annotations

from swarmwall.controllers import crw, minimal, potential, rl, sm
from swarmwall.controllers.spec import ControllerSpec
from swarmwall.errors import UnknownControllerError

_MODULES = (sm, rl, crw, potential, minimal)

CONTROLLERS: dict[str, ControllerSpec] = {m.SPEC.name: m.SPEC for m in _MODULES}

CRW_ID = crw.SPEC.id
SM_ID = sm.SPEC.id
RL_ID = rl.SPEC.id
POTENTIAL_ID = potential.SPEC.id
MINIMAL_ID = minimal.SPEC.id
# Columns of per-state counts in the kernels' metrics array: the most states of any controller.
MAX_STATES = max(len(s.states) for s in CONTROLLERS.values())

if len({s.id for s in CONTROLLERS.values()}) != len(CONTROLLERS):
    raise RuntimeError("two controllers share a kernel id")


def get_controller(name: str) -> ControllerSpec:
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise UnknownControllerError(
            f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})") from None


__all__ = ["CONTROLLERS", "ControllerSpec", "UnknownControllerError", "get_controller", "MAX_STATES",
           "CRW_ID", "SM_ID", "RL_ID", "POTENTIAL_ID", "MINIMAL_ID"]
