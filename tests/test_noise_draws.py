"""The sensing noise's normals, drawn a lane at a time or in the vector passes of
``emit_readings``, equal the branchy inverse CDF of the robot-side generator (``robot.rng``, plain
Python) bit for bit."""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmwall import rng
from swarmwall.robot import rng as branchy
from swarmwall.world.sensing import _normals


def _hashes():
    """Random hashes, and hashes whose uniform falls at and around both tail boundaries and at
    the extremes (the uniform is the hash's 53 high bits)."""
    gen = np.random.default_rng(3)
    h = [int(x) * f for f in (1, 2) for x in gen.integers(0, 2**63, 4000, dtype=np.uint64)]
    top = 2**53
    for p in (0.02425, 1.0 - 0.02425):
        m = int(p * top)
        h += [(m + dm) << 11 for dm in range(-3, 4)]
    h += [0, 1 << 11, (top - 2) << 11, (top - 1) << 11, 2**64 - 1]
    return np.array(h, np.uint64)


def test_to_normal_equals_the_branchy_form():
    for h in _hashes():
        assert rng.to_normal(h) == branchy.to_normal(int(h)), int(h)


@njit(cache=True)
def _vector_normals(u):
    z = np.empty_like(u)
    _normals(u, z, u.shape[0])
    return z


def test_vector_normals_equal_to_normal_lane_by_lane():
    h = _hashes()
    u = np.array([rng.to_unit(x) for x in h])
    want = np.array([branchy.to_normal(int(x)) for x in h])
    for width in (14, 3, len(u)):  # K = 7's 14 lanes, a short tail loop, one long loop
        for start in range(0, len(u) - width + 1, max(width, 997)):
            np.testing.assert_array_equal(_vector_normals(u[start:start + width].copy()), want[start:start + width])
    assert sum(rng.in_tail(x) for x in u) > 300  # the boundary hashes and the random ones in the tails


def test_no_hash_gives_a_uniform_of_0_or_1():
    """(2**53 - 0.5) * 2**-53 rounds to 1.0, whose normal is nan in the kernels (and a log of 0 on a
    robot): the largest hash takes the largest float below 1 instead, on both sides, and its
    neighbour keeps its own value."""
    top = 2**64 - 1
    assert rng.to_unit(np.uint64(top)) == branchy.to_unit(top) == rng.ONE_BELOW < 1.0
    assert rng.to_unit(np.uint64(0)) == branchy.to_unit(0) == 2.0**-54
    below = (2**53 - 2) << 11
    assert rng.to_unit(np.uint64(below)) == branchy.to_unit(below) == (2**53 - 1.5) * 2.0**-53
    assert np.isfinite(rng.to_normal(np.uint64(top))) and rng.to_normal(np.uint64(top)) == branchy.to_normal(top)
