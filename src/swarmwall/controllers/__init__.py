"""Controller registry: names -> kernel ids and state names.

Each controller module defines its state (or mode) codes and a numba ``decide`` function; the step
kernel (``world.step``) dispatches on the integer id below. State codes index the per-state robot
counts stored with the metrics, named ``n_<state>``.
"""

from __future__ import annotations

from dataclasses import dataclass

from swarmwall.controllers import crw, minimal, potential, rl, sm
from swarmwall.errors import UnknownControllerError

CRW_ID = 0
SM_ID = 1
RL_ID = 2
POTENTIAL_ID = 3
MINIMAL_ID = 4
MAX_STATES = 4


@dataclass(frozen=True)
class ControllerSpec:
    name: str
    id: int
    states: tuple[str, ...]
    needs_policy: bool
    description: str


CONTROLLERS: dict[str, ControllerSpec] = {
    "sm": ControllerSpec("sm", SM_ID, sm.STATES, False, "the paper's finite-state-machine walling controller"),
    "rl": ControllerSpec("rl", RL_ID, rl.STATES, True, "the paper's RL-FSM hybrid (DQN picks the mode)"),
    "crw": ControllerSpec("crw", CRW_ID, crw.STATES, False, "correlated random walk, never walls (reference)"),
    "potential": ControllerSpec("potential", POTENTIAL_ID, potential.STATES, False,
                                "differential potentials, double integrators (Santos et al. 2014 baseline)"),
    "minimal": ControllerSpec("minimal", MINIMAL_ID, minimal.STATES, False,
                              "ternary line-of-sight sensor to wheel speeds (Mitrano et al. 2019 baseline)"),
}


def get_controller(name: str) -> ControllerSpec:
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise UnknownControllerError(
            f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})") from None
