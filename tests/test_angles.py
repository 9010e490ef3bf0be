"""The branch-free angle helpers of the sensing equal their plain branchy forms bit for bit."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmwall.world.sensing import _T, _WRAP_LOOP_MAX, TWO_PI, fast_atan2, wrap_angle


def atan2_branchy(y, x):
    """fast_atan2 as it was written with branches, in the same IEEE operations (numpy's division:
    x / 0 is inf or nan, as in the kernels, not an exception)."""
    ax, ay = abs(x), abs(y)
    if ax == 0.0 and ay == 0.0:
        return 0.0
    swap = ay > ax
    with np.errstate(divide="ignore", invalid="ignore"):
        z = float(np.float64(ax) / ay if swap else np.float64(ay) / ax)
    z2 = z * z
    r = z * (_T[0] + z2 * (_T[1] + z2 * (_T[2] + z2 * (_T[3] + z2 * (_T[4] + z2 * (_T[5] + z2 * (
        _T[6] + z2 * _T[7])))))))
    if swap:
        r = 0.5 * math.pi - r
    if x < 0.0:
        r = math.pi - r
    return -r if y < 0.0 else r


def wrap_loops(a):
    if abs(a) > _WRAP_LOOP_MAX:
        with np.errstate(invalid="ignore"):
            a = float(np.fmod(a, TWO_PI))
    while a >= math.pi:
        a -= TWO_PI
    while a < -math.pi:
        a += TWO_PI
    return a


def _same(u, v):
    return (math.isnan(u) and math.isnan(v)) or (u == v and math.copysign(1, u) == math.copysign(1, v))


special = st.sampled_from([0.0, -0.0, 1.0, -1.0, 1e-300, -1e-300, 1e300, math.inf, -math.inf, math.nan])
coord = st.one_of(special, st.floats(-20, 20, allow_nan=False))


@settings(max_examples=300, deadline=None)
@given(coord, coord)
def test_fast_atan2_equals_its_branchy_form(y, x):
    assert _same(fast_atan2(y, x), atan2_branchy(y, x))


@settings(max_examples=300, deadline=None)
@given(st.one_of(special, st.floats(-8 * math.pi, 8 * math.pi), st.sampled_from([math.pi, -math.pi, 3 * math.pi])))
def test_wrap_angle_equals_its_loops(a):
    assert _same(wrap_angle(a), wrap_loops(a))


def test_fast_atan2_on_many_random_angles():
    rng = np.random.default_rng(0)
    for y, x in rng.standard_normal((2000, 2)):
        assert fast_atan2(y, x) == atan2_branchy(float(y), float(x))
