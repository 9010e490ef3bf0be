"""The world state: one object of NumPy arrays for a batch of replications.

Shapes use B = replications in the batch, N = robots (swarm A first, then B, C, D), K = neighbours
sensed, S = swarms (2..MAX_SWARMS).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

SWARM_LETTERS = "abcd"
MAX_SWARMS = 4

# Task targets (``WorldState.target``): where a foraging robot is heading.
TO_FOOD = 0
TO_NEST = 1


@dataclass(frozen=True)
class WorldState:
    """State of B independent replications of one world.

    Attributes:
        pos: (B, N, 2) float64, robot centres in metres, arena [0, L]^2.
        heading: (B, N) float64, heading in radians (world frame).
        vel: (B, N, 2) float64, velocity in m/s (used by double-integrator controllers; others
            store their last commanded velocity).
        ctrl: (B, N) int8, controller state or RL mode code (see the controller module).
        timer: (B, N) int32, walling / standstill steps left.
        moving: (B, N) uint8, the "moving" bit each robot broadcasts in its UWB packet.
        still: (B, N) int32, consecutive steps stood still with no non-nestmate within SafeDist
            (the deadlock counter of the RL reward).
        swarm: (N,) int8, 0 = A, 1 = B, 2 = C, 3 = D; the same for every replication.
        reps: (B,) int64, the global replication index of each row (randomness is keyed by it).
        step: number of steps taken so far (the next step draws randomness with this index).
        seed: master seed.
        target: (B, N) int8, the forage task's current target, TO_FOOD or TO_NEST (docs/tasks.md);
            all TO_FOOD at the start. Unused (left as it is) without a task. Default: zeros.
        trips: (B, N) int32, round trips (food, then nest) completed by each robot. Default: zeros.
    """

    pos: np.ndarray
    heading: np.ndarray
    vel: np.ndarray
    ctrl: np.ndarray
    timer: np.ndarray
    moving: np.ndarray
    still: np.ndarray
    swarm: np.ndarray
    reps: np.ndarray
    step: int
    seed: int
    target: np.ndarray | None = None
    trips: np.ndarray | None = None

    def __post_init__(self):
        # states built before the task existed (or without one) start every robot fresh
        shape = self.heading.shape
        if self.target is None:
            object.__setattr__(self, "target", np.zeros(shape, np.int8))
        if self.trips is None:
            object.__setattr__(self, "trips", np.zeros(shape, np.int32))

    @property
    def batch(self) -> int:
        return self.pos.shape[0]

    @property
    def n_robots(self) -> int:
        return self.pos.shape[1]

    def copy(self) -> WorldState:
        return replace(
            self,
            pos=self.pos.copy(),
            heading=self.heading.copy(),
            vel=self.vel.copy(),
            ctrl=self.ctrl.copy(),
            timer=self.timer.copy(),
            moving=self.moving.copy(),
            still=self.still.copy(),
            target=self.target.copy(),
            trips=self.trips.copy(),
        )


def swarm_ids(*sizes: int) -> np.ndarray:
    """(N,) int8: ``sizes[0]`` zeros (swarm A), then ``sizes[1]`` ones (swarm B), and so on."""
    return np.concatenate([np.full(n, s, np.int8) for s, n in enumerate(sizes)])


def coverage_names(n_swarms: int) -> list[str]:
    """The per-swarm coverage metrics of a world of ``n_swarms`` swarms: coverage_a, coverage_b, ..."""
    return [f"coverage_{c}" for c in SWARM_LETTERS[:n_swarms]]


# The channels of an RL observation token (:meth:`Readings.tokens`): name and range of a sensed
# neighbour's value; integer bounds mark a bit. The noisy distance can exceed its range a little.
TOKEN_CHANNELS = (("distance / uwb_range", 0.0, 1.0), ("aoa / pi", -1.0, 1.0), ("same_swarm", 0, 1))


@dataclass(frozen=True)
class Readings:
    """What every robot sensed this step (noisy), sorted by true distance, nearest first.

    Attributes:
        nbr: (B, N, K) int32, index of the sensed robot, -1 where the slot is empty (out of range,
            fewer than K robots, or the packet was lost).
        dist: (B, N, K) float64, noisy distance in m (>= 0); 0 in empty slots.
        aoa: (B, N, K) float64, noisy angle of arrival in the robot's frame, in [-pi, pi).
        same: (B, N, K) uint8, 1 if the sensed robot is a nestmate.
        moving: (B, N, K) uint8, the sensed robot's broadcast moving bit.
        valid: (B, N, K) uint8, 1 where the slot holds a reading (the mask).
    """

    nbr: np.ndarray
    dist: np.ndarray
    aoa: np.ndarray
    same: np.ndarray
    moving: np.ndarray
    valid: np.ndarray

    @classmethod
    def empty(cls, b: int, n: int, k: int) -> Readings:
        return cls(
            nbr=np.full((b, n, k), -1, np.int32),
            dist=np.zeros((b, n, k)),
            aoa=np.zeros((b, n, k)),
            same=np.zeros((b, n, k), np.uint8),
            moving=np.zeros((b, n, k), np.uint8),
            valid=np.zeros((b, n, k), np.uint8),
        )

    def tokens(self, uwb_range: float) -> tuple[np.ndarray, np.ndarray]:
        """RL observation: tokens (B, N, K, 3) float32 = (d / range, AoA / pi, same bit) and the
        mask (B, N, K) bool, True where a neighbour is present. Empty slots are all zeros."""
        tok = np.stack([self.dist / uwb_range, self.aoa / np.pi, self.same.astype(np.float64)], axis=-1)
        mask = self.valid.astype(bool)
        tok[~mask] = 0.0
        return tok.astype(np.float32), mask
