"""Built-in controllers that drive one swarm of an environment while the other learns.

Two routes. With continuous control (``action_type="continuous"``), and for ``driver="potential"``
in either action type, the environment runs the ``continuous`` controller
(``controllers.continuous``), in which every robot has a kind: the driven swarm's robots make the
built-in controller's own decision inside the step kernel (the SM exactly as ``controller=sm``,
the CRW, the potential field), the learners act. With the four modes and ``driver="sm"`` or
``"crw"``, the step kernel runs the RL controller for every robot, and a driven swarm's modes are
chosen here, above the kernel, from the same readings the robots sense, by a built-in controller's
decision rule written in those modes:

- ``"sm"``: the paper's state machine. A free robot that senses a non-nestmate closer than the
  encounter radius walls (STANDSTILL, held by the kernel's timer with the moving-nestmate reset,
  as the SM's WALLING); when its wall ends it avoids non-nestmates (AVOID_NON_NESTMATE) until none
  is within SafeDist (the SM's AVOIDING); otherwise it walks (RANDOM_WALK, the SM's MOVING). The
  triggers are the SM's, on the same readings; the headings are those of the RL modes, which differ
  from the SM's in two details (the random walk's noise comes before the collision-avoidance
  override, and avoidance turns away from every sensed non-nestmate, not only those within
  SafeDist), so a driven SM swarm is close to, not step-for-step identical with, ``controller=sm``.
- ``"crw"``: the no-walling reference, RANDOM_WALK every step.

The potential-field baseline sets a velocity rather than a mode, so the four modes cannot express
it: it always drives from inside the kernel.
"""

from __future__ import annotations

import numpy as np

from swarmwall.controllers.rl import AVOID_NON_NESTMATE, RANDOM_WALK, STANDSTILL
from swarmwall.world.params import KernelParams
from swarmwall.world.state import SWARM_LETTERS, Readings, WorldState

DRIVERS = ("sm", "crw", "potential")


def check_driven(driven_swarm: str | None, driver: str, n_swarms: int) -> int | None:
    """The swarm index of ``driven_swarm`` ("a", "b", ...; None: every swarm learns), after checking
    it and ``driver``; ValueError otherwise."""
    if driver not in DRIVERS:
        raise ValueError(f"driver must be one of {DRIVERS}, got {driver!r}")
    if driven_swarm is None:
        return None
    letters = SWARM_LETTERS[:n_swarms]
    if driven_swarm not in letters:
        raise ValueError(f"driven_swarm must be one of {tuple(letters)} or None, got {driven_swarm!r}")
    return letters.index(driven_swarm)


def _near_other(r: Readings, within: float) -> np.ndarray:
    """(B, N) True where a sensed non-nestmate is closer than ``within`` (the kernels' ``any_within``)."""
    return ((r.valid == 1) & (r.same == 0) & (r.dist < within)).any(-1)


def driver_modes(driver: str, state: WorldState, readings: Readings, p: KernelParams) -> np.ndarray:
    """(B, N) int8 modes that ``driver`` picks for every robot from ``readings`` (the step's
    readings) and ``state`` (the state they were sensed in); committed robots' modes are ignored."""
    shape = state.ctrl.shape
    if driver == "crw":
        return np.full(shape, RANDOM_WALK, np.int8)
    # the step after a wall ends (standstill, timer run out) or while avoiding, the SM is AVOIDING
    avoiding = (state.timer == 0) & ((state.ctrl == STANDSTILL) | (state.ctrl == AVOID_NON_NESTMATE))
    away = avoiding & _near_other(readings, p.safe_dist)
    wall = _near_other(readings, p.r_enc)
    return np.where(away, AVOID_NON_NESTMATE, np.where(wall, STANDSTILL, RANDOM_WALK)).astype(np.int8)


def in_kernel(driven: int | None, driver: str, action_type: str) -> bool:
    """Whether the environment runs the ``continuous`` controller (drivers inside the kernel)."""
    return action_type == "continuous" or (driven is not None and driver == "potential")
