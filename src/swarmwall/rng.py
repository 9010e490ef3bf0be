"""Counter-based random numbers: every draw is a pure function of its key.

A key is ``(seed, replication, step, robot, purpose, sub)``; the value is a hash of it (splitmix64
finaliser chained over the fields). There is no generator state at all, so a replication's draws do
not depend on which thread, process, batch or backend computes it, nor on what else was drawn: a
draw that is skipped (say, packet loss when ``p_loss == 0``) changes nothing else.

All functions are numba-jitted and callable from Python too.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Purposes: one code per kind of draw, so different uses never share a stream.
LAYOUT_X = 1
LAYOUT_Y = 2
LAYOUT_HEADING = 3
CRW = 4
NOISE = 5  # distance and angle-of-arrival noise of one (robot, neighbour) reading
LOSS = 6  # packet loss of one (robot, neighbour) reading
EPISODE = 7  # per-episode choices in training (layout case)
POLICY = 8  # epsilon-greedy exploration
BASELINE = 9  # randomness of baseline controllers
BEACON = 10  # angle-of-arrival noise of a robot's task-beacon reading

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0  # 2**-53


@njit(inline="always", cache=True)
def _mix(z):
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(inline="always", cache=True)
def _absorb(h, x):
    return _mix(h + _GOLDEN + np.uint64(x))


@njit(inline="always", cache=True)
def key(seed, rep, step, robot, purpose, sub):
    """The 64-bit hash of a full key. Fields are non-negative integers (< 2**63)."""
    h = _mix(np.uint64(seed) + _GOLDEN)
    h = _absorb(h, rep)
    h = _absorb(h, step)
    h = _absorb(h, robot)
    h = _absorb(h, purpose)
    return _absorb(h, sub)


@njit(inline="always", cache=True)
def derive(h, sub):
    """A further independent hash of ``h`` for sub-key ``sub`` (cheap: one mixing round)."""
    return _absorb(h, sub)


# The largest float64 below 1. The largest hash's (2**53 - 0.5) * 2**-53 rounds to 1.0 (a tie,
# to even), whose normal would be NaN: it takes this value instead, every other hash its own.
ONE_BELOW = 1.0 - 2.0**-53


@njit(inline="always", cache=True)
def to_unit(h):
    """Uniform in (0, 1): 53 high bits, shifted by half an ulp so 0 never occurs, and at most
    ``ONE_BELOW``, so 1 never occurs either."""
    return min((np.float64(h >> _S11) + 0.5) * _INV53, ONE_BELOW)


# Acklam's rational approximation of the inverse normal CDF (relative error < 1.2e-9); the central
# region needs no transcendental function, which keeps sensing noise cheap in the step kernel.
_A = (-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02,
      1.383577518672690e02, -3.066479806614716e01, 2.506628277459239e00)
_B = (-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02,
      6.680131188771972e01, -1.328068155288572e01)
_C = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00,
      -2.549732539343734e00, 4.374664141464968e00, 2.938163982698783e00)
_D = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00, 3.754408661907416e00)


_P_LOW = 0.02425  # below this (and above 1 - it) the tail formula


@njit(inline="always", cache=True)
def normal_central(p):
    """The inverse normal CDF at p in [_P_LOW, 1 - _P_LOW]: a rational function, no branch."""
    q = p - 0.5
    r = q * q
    return (((((_A[0] * r + _A[1]) * r + _A[2]) * r + _A[3]) * r + _A[4]) * r + _A[5]) * q / (
        ((((_B[0] * r + _B[1]) * r + _B[2]) * r + _B[3]) * r + _B[4]) * r + 1.0)


@njit(inline="always", cache=True)
def _lower_tail(p):
    q = np.sqrt(-2.0 * np.log(p))
    return (((((_C[0] * q + _C[1]) * q + _C[2]) * q + _C[3]) * q + _C[4]) * q + _C[5]) / (
        (((_D[0] * q + _D[1]) * q + _D[2]) * q + _D[3]) * q + 1.0)


@njit(inline="always", cache=True)
def in_tail(p):
    return p < _P_LOW or p > 1.0 - _P_LOW


@njit(inline="always", cache=True)
def normal_tail(p):
    """The inverse normal CDF at p where ``in_tail(p)``."""
    return _lower_tail(p) if p < _P_LOW else -_lower_tail(1.0 - p)


@njit(inline="always", cache=True)
def to_normal(h):
    """Standard normal from one hash, by inverting the normal CDF."""
    p = to_unit(h)
    return normal_tail(p) if in_tail(p) else normal_central(p)


@njit(cache=True)
def uniform(seed, rep, step, robot, purpose, sub):
    return to_unit(key(seed, rep, step, robot, purpose, sub))


@njit(inline="always", cache=True)
def normal(seed, rep, step, robot, purpose, sub):
    return to_normal(key(seed, rep, step, robot, purpose, sub))
