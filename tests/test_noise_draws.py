"""The sensing noise's normals, drawn a lane at a time or in the vector passes of
``emit_readings``, equal the branchy inverse CDF they were written from, bit for bit."""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmwall import rng
from swarmwall.world.sensing import _normals


def to_normal_branchy(p):
    """rng.to_normal's inverse CDF as it was written with branches (Acklam's coefficients), in
    numpy's float arithmetic as in the kernels (the largest hash gives p == 1.0 after rounding,
    then nan: at odds 2**-53 a draw, left as it is)."""
    a, b, c, d = rng._A, rng._B, rng._C, rng._D
    p = np.float64(p)
    if p < 0.02425:
        q = np.sqrt(-2.0 * np.log(p))
        return (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) / (
            (((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0)
    if p > 1.0 - 0.02425:
        with np.errstate(divide="ignore", invalid="ignore"):
            q = np.sqrt(-2.0 * np.log(1.0 - p))
            return -(((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) / (
                (((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0)
    q = p - 0.5
    r = q * q
    return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q / (
        ((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0)


def same(x, y):
    return np.float64(x).tobytes() == np.float64(y).tobytes()


def _hashes():
    """Random hashes, and hashes whose uniform falls at and around both tail boundaries and at the
    extremes (the uniform is the hash's 53 high bits)."""
    gen = np.random.default_rng(3)
    h = [int(x) * f for f in (1, 2) for x in gen.integers(0, 2**63, 4000, dtype=np.uint64)]
    top = 2**53
    for p in (0.02425, 1.0 - 0.02425):
        m = int(p * top)
        h += [(m + dm) << 11 for dm in range(-3, 4)]
    h += [0, (top - 1) << 11, 1 << 11, (top - 2) << 11]
    return np.array(h, np.uint64)


def test_to_normal_equals_the_branchy_form():
    for h in _hashes():
        p = rng.to_unit(h)
        assert same(rng.to_normal(h), to_normal_branchy(p)), p


@njit(cache=True)
def _vector_normals(u):
    z = np.empty_like(u)
    _normals(u, z, u.shape[0])
    return z


def test_vector_normals_equal_to_normal_lane_by_lane():
    u = np.array([rng.to_unit(h) for h in _hashes()])
    for width in (14, 3, len(u)):  # K = 7's 14 lanes, a short tail loop, one long loop
        for start in range(0, len(u) - width + 1, max(width, 997)):
            lanes = u[start:start + width].copy()
            z = _vector_normals(lanes)
            assert all(same(z[t], to_normal_branchy(lanes[t])) for t in range(width))
    tails = u[[rng.in_tail(x) for x in u]]
    assert len(tails) > 300  # the boundary and extreme hashes and the random ones in the tails
