"""The explicit vector code of the table policy (rl/simd.py): the scores against float64 products,
the projection and the softmax pool against the scalar numba they replace, bit for bit, the keys'
transpose against numpy's, and the
table kernel's arithmetic against the context it is inlined into by the RL rollout kernel."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from numba.core.errors import TypingError

from swarmwall.rl.lanes import LANES, softmax_pool
from swarmwall.rl.simd import CHUNK, project_cell, scores_lanes, softmax_pool_lanes, transpose_keys


@numba.njit
def _scores(q, kt, e, f0, f1):
    scores_lanes(q, kt, e, f0, f1)


@pytest.mark.parametrize(("f0", "f1"), [(0, 32), (32, 64), (96, 128), (5, 6), (7, 7), (0, 128)])
def test_scores_equal_the_float64_product(f0, f1):
    rng = np.random.default_rng(f0 * 1000 + f1)
    q = rng.standard_normal((LANES + 1, 128)).astype(np.float32)
    kt = rng.standard_normal((128, LANES)).astype(np.float32)
    e = np.full((LANES + 1, LANES), np.nan, np.float32)
    _scores(q, kt, e, f0, f1)
    ref = q[:LANES, f0:f1].astype(np.float64) @ kt[f0:f1].astype(np.float64)
    np.testing.assert_allclose(e[:LANES], ref, rtol=0, atol=1e-5 * max(1.0, np.abs(ref).max()))
    assert np.isnan(e[LANES]).all()  # rows past LANES are not written


def test_scores_are_the_sum_in_order_of_features():
    # the sum is one fma per feature in order of f: on these values any other order rounds otherwise
    q = np.zeros((LANES, 3), np.float32)
    q[:, :] = [1.0, 1.0, 1.0]
    kt = np.zeros((3, LANES), np.float32)
    kt[:, 0] = [1.0, 1e-8, -1.0]
    e = np.empty((LANES, LANES), np.float32)
    _scores(q, kt, e, 0, 3)
    assert e[0, 0] == np.float32(np.float32(1.0 + 1e-8) - 1.0) == 0.0  # (1 + 1e-8) rounds to 1 first
    kt[:, 0] = [1.0, -1.0, 1e-8]
    _scores(q, kt, e, 0, 3)
    assert e[0, 0] == np.float32(1e-8)  # 1 - 1 is exact, then + 1e-8


def test_scores_reject_arrays_they_cannot_read_as_rows():
    q = np.zeros((LANES, 16), np.float32)
    e = np.zeros((LANES, LANES), np.float32)
    with pytest.raises(TypingError):
        _scores(q, np.zeros((LANES, 16), np.float32).T, e, 0, 16)  # F-ordered keys
    with pytest.raises(TypingError):
        _scores(q.astype(np.float64), np.zeros((16, LANES), np.float32), e, 0, 16)


def test_table_kernel_computes_as_in_the_rollout_kernel():
    """``rl.table_rollout`` inlines ``robot_q`` into a kernel compiled without fastmath flags: the
    batch kernel that stepping calls must give the same Q-values to the last bit, or a near-tie
    would part the two paths."""
    pytest.importorskip("torch")
    from swarmwall.rl import fused_table as ft
    from swarmwall.rl.policy import load_policy

    pol = load_policy(None, "table")
    args = pol._table_args()
    rng = np.random.default_rng(3)
    n, k = 3000, 7
    tok = np.stack([rng.uniform(0.0, 1.1, (n, k)), rng.uniform(-1.0, 1.0, (n, k)),
                    rng.integers(0, 2, (n, k))], axis=2).astype(np.float32)
    mask = rng.random((n, k)) < 0.85
    out = {}
    for name, kern in (("batch", ft.attend), ("plain", numba.njit(ft.attend.py_func))):
        out[name] = np.empty((n, pol._f["b_head"].shape[0]), np.float32)
        kern(tok, mask, *args, out[name], 16)
    np.testing.assert_array_equal(out["batch"], out["plain"])


@numba.njit
def _cell(cell, x0, x1, w, units, zs, n, out):
    project_cell(cell, x0, x1, w, units, zs, n, out)


@numba.njit
def _cell_scalar(cell, x0, x1, w, units, zs, n, out):
    """What project_cell computes, in numba without fastmath."""
    for c in range(cell.shape[1]):
        out[c] = x0 * cell[0, c] + x1 * cell[1, c] + cell[2, c]
    for p in range(n):
        for c in range(cell.shape[1]):
            out[c] += zs[p] * w[units[p], c]


@pytest.mark.parametrize("n", [0, 1, 5, 18])
@pytest.mark.parametrize("chunks", [1, 3, 4, 17])  # whole groups of 4 vectors, and the rest
def test_project_cell_rounds_as_the_scalar_expressions(n, chunks):
    rng = np.random.default_rng(n * 100 + chunks)
    width = chunks * CHUNK
    cell = (rng.standard_normal((3, width)) * 10.0).astype(np.float32)
    w = rng.standard_normal((40, width)).astype(np.float32)
    units = rng.permutation(40)[:max(n, 1)].astype(np.int32)
    zs = rng.uniform(0.0, 3.0, max(n, 1)).astype(np.float32)
    x0, x1 = np.float32(0.731), np.float32(-0.42)
    a = np.full(width + 1, np.nan, np.float32)
    b = np.empty(width, np.float32)
    _cell(cell, x0, x1, w, units, zs, n, a)
    _cell_scalar(cell, x0, x1, w, units, zs, n, b)
    np.testing.assert_array_equal(a[:width], b)
    assert np.isnan(a[width])  # nothing past the cell's width is written


@numba.njit
def _pool(e, cnt, inv, beta):
    softmax_pool_lanes(e, cnt, inv, beta)


@numba.njit
def _pool_scalar(e, cnt, lane, inv, beta, k_bits):
    softmax_pool(e, cnt, lane, inv, beta, k_bits, k_bits.view(np.float32))


@pytest.mark.parametrize("cnt", range(1, LANES + 1))
def test_softmax_pool_lanes_equals_the_scalar_function(cnt):
    rng = np.random.default_rng(cnt)
    for scale in (0.1, 10.0, 300.0):  # 300: scores far below the best clamp at -87
        e = (rng.standard_normal((LANES + 1, LANES)) * scale).astype(np.float32)
        e[0, 0] = np.nan if cnt == 3 and scale == 10.0 else e[0, 0]  # numba's max and min on NaN
        e[1, 0] = e[1, cnt - 1] = 0.0 if scale == 0.1 else e[1, 0]  # a zero best, or a tie
        lane = (np.arange(LANES) < cnt).astype(np.float32)
        inv = np.float32(1.0) / np.float32(cnt)
        a, b = np.empty(LANES, np.float32), np.empty(LANES, np.float32)
        e_before = e.copy()
        _pool(e, cnt, inv, a)
        np.testing.assert_array_equal(e, e_before)
        _pool_scalar(e.copy(), cnt, lane, inv, b, np.empty((LANES + 1) * LANES, np.int32))
        np.testing.assert_array_equal(a, b)
        if cnt < LANES:  # the lanes >= cnt are selected away, whatever they hold
            e[:, cnt:] = np.nan
            _pool(e, cnt, inv, a)
            np.testing.assert_array_equal(a, b)


@numba.njit
def _transpose(rows, col0, kt):
    transpose_keys(rows, col0, kt)


@pytest.mark.parametrize(("hid", "col0"), [(128, 128), (32, 0), (36, 5), (4, 3), (8, 1)])
def test_transpose_keys_is_the_transpose(hid, col0):
    rng = np.random.default_rng(hid + col0)
    rows = rng.standard_normal((LANES, col0 + hid + 3)).astype(np.float32)
    rows[2, col0] = np.nan  # moved, not computed with
    kt = np.full((hid, LANES), -1.0, np.float32)
    _transpose(rows, col0, kt)
    np.testing.assert_array_equal(kt.view(np.uint32), np.ascontiguousarray(rows[:, col0:col0 + hid].T).view(np.uint32))
