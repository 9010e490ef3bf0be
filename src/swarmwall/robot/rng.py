"""The counter-keyed random numbers of ``swarmwall.rng`` in plain Python integers and floats.

``swarmwall.rng`` is numba-jitted; a robot runs without numba, so this module recomputes the same
hash (splitmix64's finaliser chained over the key fields, arithmetic modulo 2**64) and the same
inverse-normal-CDF transform, operation for operation. A test draws many keys through both and
requires identical bits.
"""

from __future__ import annotations

import math

CRW = 4  # swarmwall.rng.CRW: the purpose code of the correlated-random-walk draw

_MASK = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15
_M1 = 0xBF58476D1CE4E5B9
_M2 = 0x94D049BB133111EB
_INV53 = 1.0 / 9007199254740992.0  # 2**-53
_ONE_BELOW = 1.0 - 2.0**-53  # the largest float below 1

_A = (-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02,
      1.383577518672690e02, -3.066479806614716e01, 2.506628277459239e00)
_B = (-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02,
      6.680131188771972e01, -1.328068155288572e01)
_C = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00,
      -2.549732539343734e00, 4.374664141464968e00, 2.938163982698783e00)
_D = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00, 3.754408661907416e00)


def _mix(z: int) -> int:
    z = ((z ^ (z >> 30)) * _M1) & _MASK
    z = ((z ^ (z >> 27)) * _M2) & _MASK
    return z ^ (z >> 31)


def _absorb(h: int, x: int) -> int:
    return _mix((h + _GOLDEN + x) & _MASK)


def key(seed: int, rep: int, step: int, robot: int, purpose: int, sub: int) -> int:
    """The 64-bit hash of a full key (non-negative fields below 2**63)."""
    h = _mix((seed + _GOLDEN) & _MASK)
    for x in (rep, step, robot, purpose, sub):
        h = _absorb(h, x)
    return h


def to_unit(h: int) -> float:
    """Uniform in (0, 1) from the 53 high bits of ``h``, at most the largest float below 1 (as
    ``swarmwall.rng``)."""
    return min((float(h >> 11) + 0.5) * _INV53, _ONE_BELOW)


def to_normal(h: int) -> float:
    """Standard normal from one hash (Acklam's inverse normal CDF, as ``swarmwall.rng``)."""
    p = to_unit(h)
    if p < 0.02425:
        q = math.sqrt(-2.0 * math.log(p))
        return (((((_C[0] * q + _C[1]) * q + _C[2]) * q + _C[3]) * q + _C[4]) * q + _C[5]) / (
            (((_D[0] * q + _D[1]) * q + _D[2]) * q + _D[3]) * q + 1.0)
    if p > 1.0 - 0.02425:
        q = math.sqrt(-2.0 * math.log(1.0 - p))
        return -(((((_C[0] * q + _C[1]) * q + _C[2]) * q + _C[3]) * q + _C[4]) * q + _C[5]) / (
            (((_D[0] * q + _D[1]) * q + _D[2]) * q + _D[3]) * q + 1.0)
    q = p - 0.5
    r = q * q
    return (((((_A[0] * r + _A[1]) * r + _A[2]) * r + _A[3]) * r + _A[4]) * r + _A[5]) * q / (
        ((((_B[0] * r + _B[1]) * r + _B[2]) * r + _B[3]) * r + _B[4]) * r + 1.0)


def normal(seed: int, rep: int, step: int, robot: int, purpose: int, sub: int) -> float:
    return to_normal(key(seed, rep, step, robot, purpose, sub))
