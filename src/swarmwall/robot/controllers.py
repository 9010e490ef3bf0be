"""One robot's SM and RL-FSM controllers: readings and heading in, (mode, heading, speed) out.

The decision logic of ``swarmwall.controllers.sm`` and ``.rl`` (numba kernels over the batched
world) for a single robot, in plain Python and NumPy, decision for decision equal to the simulator:
the same state machine, walling timer and moving-nestmate reset, and CRW noise drawn from the same
counter-keyed generator with the key (seed, rep, step, robot). On a real robot ``seed`` and ``rep``
are any fixed numbers and ``robot`` its id, and ``step`` counts the controller's calls.

Mode codes and names are those of the simulator's controllers (a test checks they agree); they
are repeated here because importing ``swarmwall.controllers`` would import numba.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from swarmwall.errors import ConfigError
from swarmwall.robot.behaviours import (
    OTHER,
    SAME,
    Reading,
    any_within,
    away_heading,
    collision_heading,
    crw_heading,
    wrap_angle,
)
from swarmwall.robot.params import RobotParams

SM_STATES = ("moving", "walling", "avoiding")  # swarmwall.controllers.sm.STATES
SM_MOVING, SM_WALLING, SM_AVOIDING = 0, 1, 2
RL_MODES = ("avoid_nestmate", "avoid_non_nestmate", "standstill", "random_walk")  # controllers.rl.MODES
AVOID_NESTMATE, AVOID_NON_NESTMATE, STANDSTILL, RANDOM_WALK = 0, 1, 2, 3
RL_SEEK_MODES = (*RL_MODES, "seek_nestmate")  # controllers.rl_seek.MODES (docs/seek-modes.md)
SEEK_NESTMATE = 4

# (tokens (1, K, 3) float32, mask (1, K) bool) -> the mode the robot should take (0..3, or 0..4 with RL_SEEK_MODES)
Policy = Callable[[np.ndarray, np.ndarray], int]


class Decision(NamedTuple):
    """What the robot does this control step."""

    mode: int  # state (SM) or mode (RL) code after this step's transitions
    name: str  # its name
    heading: float  # rad, in [-pi, pi), in the frame of the heading passed in
    speed: float  # m/s: drive along ``heading`` at this speed (0: stand still)
    moving: int  # the moving bit to broadcast in the UWB packet
    timer: int  # walling / standstill steps still owed


def as_readings(readings, k: int | None = None) -> list[Reading]:
    """Readings from (distance, aoa, same, moving) tuples, in the given order (nearest first, as
    the simulator senses them). More than ``k`` (when given): the ``k`` nearest by distance."""
    out = [_reading(r) for r in readings]
    if k is not None and len(out) > k:
        out = sorted(out, key=lambda r: r.distance)[:k]
    return out


def _reading(r) -> Reading:
    """One reading, checked: a finite distance >= 0, a finite angle, bits 0 or 1."""
    try:
        d, a, same, moving = r
        rd = Reading(float(d), float(a), int(same), int(moving))
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"a reading must be (distance m, aoa rad, same bit, moving bit), got {r!r}") from None
    if not (math.isfinite(rd.distance) and rd.distance >= 0 and math.isfinite(rd.aoa)) or rd.same not in (0, 1) \
            or rd.moving not in (0, 1) or rd.same != same or rd.moving != moving:
        raise ValueError(f"a reading needs a finite distance >= 0, a finite angle and bits 0 or 1, got {r!r}")
    return rd


class _Controller:
    def __init__(self, params: RobotParams, robot: int = 0, seed: int = 0, rep: int = 0):
        if not isinstance(params, RobotParams):
            raise TypeError(f"params must be RobotParams, got {type(params).__name__}")
        if not all(0 <= x < 2**63 for x in (robot, seed, rep)):
            raise ValueError(f"robot, seed and rep must be in 0 .. 2**63 - 1, got {robot}, {seed}, {rep}")
        self.params = params
        self.robot, self.seed, self.rep = int(robot), int(seed), int(rep)
        self.reset()

    def reset(self) -> None:
        """Back to the start: state/mode 0, no timer, step 0."""
        self.mode = 0
        self.timer = 0
        self.step_index = 0

    def _crw(self, heading: float) -> float:
        return crw_heading(self.seed, self.rep, self.step_index, self.robot, heading, self.params.crw_sigma)

    def step(self, readings: Sequence, heading: float) -> Decision:
        """One control step from this step's readings and the robot's current heading (odometry)."""
        rd = as_readings(readings, self.params.k)
        heading = float(heading)
        if not math.isfinite(heading):
            raise ValueError(f"heading must be a finite angle in radians, got {heading!r}")
        mode, timer, h, speed = self._decide(rd, heading)
        self.mode, self.timer = mode, timer
        self.step_index += 1
        return Decision(mode, self._names[mode], wrap_angle(h), speed, self._moving_bit(mode), timer)


class SMController(_Controller):
    """The paper's state machine (MODEL.md; ``controllers.sm``)."""

    _names = SM_STATES

    def _moving_bit(self, mode: int) -> int:
        return 1 if mode == SM_MOVING else 0

    def _decide(self, rd: list[Reading], heading: float):
        p = self.params
        state, timer = self.mode, self.timer
        if state == SM_WALLING:
            if p.nestmate_reset and any_within(rd, SAME, p.r_enc, True):
                timer = p.timer_steps  # MovingNestmateEncounter: hold the wall
            else:
                timer -= 1
                if timer <= 0:
                    state = SM_AVOIDING
            if state == SM_WALLING:
                return SM_WALLING, timer, heading, 0.0
        if state == SM_AVOIDING:
            away = away_heading(rd, heading, OTHER, p.safe_dist)
            if not math.isnan(away):
                ca = collision_heading(rd, heading, p.r_avoid)
                return SM_AVOIDING, 0, (away if math.isnan(ca) else ca), p.speed
            state = SM_MOVING  # AboveSafeDist
        if any_within(rd, OTHER, p.r_enc, False):
            return SM_WALLING, p.timer_steps, heading, 0.0
        ca = collision_heading(rd, heading, p.r_avoid)
        return SM_MOVING, 0, self._crw(heading if math.isnan(ca) else ca), p.speed


class RLController(_Controller):
    """The RL-FSM hybrid (``controllers.rl``): a free robot asks ``policy`` for its mode; a
    STANDSTILL commits it for max(1, timer_steps) steps, reset by moving nestmates.

    ``modes``: the policy's mode set, :data:`RL_MODES` (the paper's four) or :data:`RL_SEEK_MODES`
    (``controllers.rl_seek``: SEEK_NESTMATE heads along the mean bearing of the sensed nestmates,
    the random walk when none is sensed); None takes the ``modes`` an :class:`OnnxPolicy` read from
    its metadata, else the paper's four."""

    def __init__(self, params: RobotParams, policy: Policy, robot: int = 0, seed: int = 0, rep: int = 0,
                 modes: Sequence[str] | None = None):
        modes = tuple(modes if modes is not None else getattr(policy, "modes", None) or RL_MODES)
        if modes not in (RL_MODES, RL_SEEK_MODES):
            raise ConfigError(f"the robot's RL controller runs the modes {', '.join(RL_MODES)} (and optionally "
                              f"seek_nestmate), not {', '.join(modes)}")
        self._names = modes
        for name in ("k", "uwb_range"):  # what an OnnxPolicy's metadata says it was trained with
            trained = getattr(policy, name, None)
            if trained is not None and trained != getattr(params, name):
                raise ConfigError(f"the robot parameters' {name} = {getattr(params, name)!r} disagrees with the "
                                  f"policy's {name} = {trained!r} ({getattr(policy, 'path', 'its metadata')}); "
                                  "make the parameters from the policy's config")
        self.policy = policy
        super().__init__(params, robot, seed, rep)

    def _moving_bit(self, mode: int) -> int:
        return 0 if mode == STANDSTILL else 1

    def observation(self, readings: Sequence) -> tuple[np.ndarray, np.ndarray]:
        """The policy's input: tokens (1, K, 3) float32 = (d / UWB range, AoA / pi, same bit) and
        mask (1, K) bool, as ``world.state.Readings.tokens`` computes them."""
        k = self.params.k
        rd = as_readings(readings, k)
        tok = np.zeros((1, k, 3))
        for s, r in enumerate(rd):
            tok[0, s] = (r.distance / self.params.uwb_range, r.aoa / np.pi, float(r.same))
        mask = np.zeros((1, k), bool)
        mask[0, :len(rd)] = True
        return tok.astype(np.float32), mask

    def _decide(self, rd: list[Reading], heading: float):
        p = self.params
        hold = max(1, p.timer_steps)
        if self.timer > 0:
            timer = hold if any_within(rd, SAME, p.r_enc, True) else self.timer
            return STANDSTILL, timer - 1, heading, 0.0
        action = int(self.policy(*self.observation(rd)))
        if not 0 <= action < len(self._names):
            raise ValueError(f"the policy returned {action}, not a mode 0..{len(self._names) - 1}")
        if action == STANDSTILL:
            return STANDSTILL, hold - 1, heading, 0.0
        h = math.nan
        if action == AVOID_NESTMATE:
            h = away_heading(rd, heading, SAME, math.inf)
        elif action == AVOID_NON_NESTMATE:
            h = away_heading(rd, heading, OTHER, math.inf)
        elif action == SEEK_NESTMATE:  # towards the nestmates: the opposite of away from them
            h = away_heading(rd, heading, SAME, math.inf) + math.pi
        if math.isnan(h):  # RANDOM_WALK, or nobody of that kind sensed (NaN + pi is NaN)
            h = self._crw(heading)
        ca = collision_heading(rd, heading, p.r_avoid)
        if not math.isnan(ca):
            h = ca
        return action, 0, h, p.speed
