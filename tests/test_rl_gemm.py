"""rl.gemm: each element is its products summed in order with one fma each, whatever the blocking,
so the result is the same on every CPU; and training's simd pieces (the numba fold, the acting
policy on the own GEMM) compute the network's function."""

from __future__ import annotations

import numba
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from swarmwall.rl import gemm as G  # noqa: E402

SHAPES = [(448, 128, 256), (13, 17, 80), (7, 5, 3), (1, 1, 1), (6, 40, 64), (25, 3, 129), (0, 4, 16), (4, 0, 16)]


def _in_order(a: np.ndarray, b: np.ndarray, init: np.ndarray) -> np.ndarray:
    """The definition: acc = fma(a[i, p], b[p, j], acc) for p in order, in float32. The product of
    two float32 is exact in float64, so each step is the float32 rounding of an exact sum (but for
    the rare double rounding of float64 first, never met on these draws)."""
    acc = init.astype(np.float32).copy()
    a64, b64 = a.astype(np.float64), b.astype(np.float64)
    for p in range(a.shape[1]):
        acc = (acc.astype(np.float64) + a64[:, p:p + 1] * b64[p:p + 1, :]).astype(np.float32)
    return acc


def _draws(m, k, n, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((m, k)).astype(np.float32)
    b = rng.standard_normal((k, n)).astype(np.float32)
    return a, b, rng.standard_normal(n).astype(np.float32), rng.standard_normal((m, n)).astype(np.float32)


@pytest.mark.parametrize(("m", "k", "n"), SHAPES)
def test_gemm_is_its_definition_bit_for_bit(m, k, n):
    a, b, bias, c0 = _draws(m, k, n)
    assert np.array_equal(G.gemm(a, b, np.full((m, n), np.nan, np.float32)), _in_order(a, b, np.zeros((m, n))))
    assert np.array_equal(G.gemm(a, b, np.empty((m, n), np.float32), bias=bias),
                          _in_order(a, b, np.broadcast_to(bias, (m, n))))
    assert np.array_equal(G.gemm(a, b, c0.copy(), accumulate=True), _in_order(a, b, c0))
    at = np.ascontiguousarray(a.T)
    assert np.array_equal(G.gemm(at, b, np.empty((m, n), np.float32), trans_a=True),
                          _in_order(a, b, np.zeros((m, n))))


@pytest.mark.parametrize("blocking", [(1, 1, 1), (2, 1, 4), (4, 3, 8), (6, 4, 16), (3, 2, 16)])
def test_every_blocking_gives_the_same_bits(blocking):
    kernel = G.make_gemm(*blocking)

    @numba.njit
    def run(a, b, c, bias, accumulate):
        kernel(a, a.shape[1], 1, b, c, bias, accumulate, np.empty(blocking[0] * b.shape[0], np.float32))

    for m, k, n in SHAPES[:6]:
        a, b, bias, c0 = _draws(m, k, n, seed=m + n)
        want = G.gemm(a, b, np.empty((m, n), np.float32), bias=bias)
        got = np.empty((m, n), np.float32)
        run(a, b, got, bias, np.int64(0))
        assert np.array_equal(got, want), (blocking, m, k, n)


def test_gemm_refuses_what_it_cannot_compute():
    a, b, _, _ = _draws(4, 3, 16)
    with pytest.raises(ValueError, match="do not match"):
        G.gemm(a, b, np.empty((4, 15), np.float32))
    with pytest.raises(ValueError, match="float32"):
        G.gemm(a.astype(np.float64), b, np.empty((4, 16), np.float32))
    with pytest.raises(ValueError, match="C-contiguous"):
        G.gemm(np.asfortranarray(a), b, np.empty((4, 16), np.float32))


def test_numba_fold_is_the_torch_fold():
    from swarmwall.rl.fused import FusedPolicy, fold_arrays
    from swarmwall.rl.network import QNetwork

    torch.manual_seed(4)
    net = QNetwork(hidden=32, heads=4, dropout=0.2)
    with torch.no_grad():
        net.norm.running_mean.normal_(0.0, 0.3)
        net.norm.running_var.uniform_(0.5, 2.0)
        net.norm.weight.normal_(1.0, 0.3)
    want = fold_arrays(net.eval())
    got = FusedPolicy(net, "fp32", own_gemm=True)
    for k, v in want.items():
        assert got._f[k].shape == v.shape and np.allclose(got._f[k], v, rtol=1e-5, atol=1e-6 * np.abs(v).max()), k
    assert np.array_equal(got._a_t, got._f["a"].transpose(2, 0, 1).reshape(got._a_t.shape))
