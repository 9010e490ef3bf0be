"""The per-robot arithmetic of the fused attention kernels: a robot senses at most LANES = 8
neighbours, so its keys fit one 8-wide vector and every loop below runs over whole lanes, with the
lanes of absent keys multiplied by 0 rather than branched around (branches stop LLVM vectorising).
Used by the GEMM inference kernels (``rl.fused``) and the training update (``rl.fused_update``);
every function is inlined into its caller's kernel (and compiled with the caller's fastmath
flags). The table policy (``rl.fused_table``) has its own vector code in ``rl.simd``, which
computes ``softmax_pool`` operation for operation.
"""

from __future__ import annotations

import numba
import numpy as np

_FAST = {"reassoc", "contract"}

LANES = 8
LOG2E = np.float32(1.4426950408889634)
LN2_HI = np.float32(0.693359375)
LN2_LO = np.float32(-2.12194440e-4)
# the degree-6 polynomial of the Cephes expf, highest coefficient first (``rl.simd`` reads it too)
EXP_POLY = tuple(np.float32(c) for c in (1.9875691500e-4, 1.3981999507e-3, 8.3334519073e-3, 4.1665795894e-2,
                                          1.6666665459e-1, 5.0000001201e-1))


@numba.njit(cache=True, fastmath=_FAST, inline="always")
def exp_lanes(x, k_bits, scale):
    """exp of x (L,) float32 in place, for x <= 0 (softmax arguments): Cody-Waite range
    reduction and the degree-6 polynomial of the Cephes expf (relative error ~1e-7), written so
    that it vectorises (libm's exp does not); 2^k is built in k_bits (int32) and read through its
    float32 view ``scale``. Arguments are clamped to [-87, 0]: the lanes of absent keys hold stale
    scores of any size, which the caller multiplies by 0 (an overflowed 2^k would make that NaN)."""
    for j in range(x.shape[0]):
        v = min(max(x[j], np.float32(-87.0)), np.float32(0.0))
        kf = np.floor(v * LOG2E + np.float32(0.5))
        f = v - kf * LN2_HI - kf * LN2_LO
        y = EXP_POLY[0]
        y = y * f + EXP_POLY[1]
        y = y * f + EXP_POLY[2]
        y = y * f + EXP_POLY[3]
        y = y * f + EXP_POLY[4]
        y = y * f + EXP_POLY[5]
        x[j] = y * f * f + f + np.float32(1.0)
        k_bits[j] = (np.int32(kf) + np.int32(127)) << 23
    for j in range(x.shape[0]):
        x[j] *= scale[j]


@numba.njit(cache=True, fastmath=_FAST, inline="always")
def softmax_pool(e, cnt, lane, inv, beta, k_bits, scale):
    """beta[j] = inv * sum_i softmax(e[i, :cnt])[j] over the rows i < cnt of the scores e
    (LANES + 1, LANES), overwritten; lanes >= cnt get 0. k_bits, scale: exp_lanes' buffers of
    e.size elements."""
    for i in range(cnt):
        best = np.float32(-3.0e38)
        for j in range(cnt):
            best = max(best, e[i, j])
        for j in range(LANES):
            e[i, j] -= best
    flat = e.reshape(-1)
    exp_lanes(flat[:cnt * LANES], k_bits, scale)
    for j in range(LANES):
        beta[j] = 0.0
    for i in range(cnt):
        tot = np.float32(0.0)
        for j in range(LANES):
            e[i, j] *= lane[j]
            tot += e[i, j]
        w = inv / tot
        for j in range(LANES):
            beta[j] += e[i, j] * w


@numba.njit(cache=True, fastmath=_FAST, inline="always")
def head_scores(q, kt, cnt, f0, f1, e):
    """e[i, j] = q[i, f0:f1] . kt[f0:f1, j] for the queries i < cnt (rounded up to even: row cnt
    of q and e is padding) and every key lane j; q (LANES + 1, H), kt (H, LANES), e (LANES + 1,
    LANES) float32."""
    for i in range(0, cnt, 2):
        # scores of queries i and i + 1 (a padding row when i + 1 == cnt) against all key lanes,
        # in scalars so that they stay in registers (two independent FMA chains)
        a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = np.float32(0.0)
        b0 = b1 = b2 = b3 = b4 = b5 = b6 = b7 = np.float32(0.0)
        for f in range(f0, f1):
            qa = q[i, f]
            qb = q[i + 1, f]
            k0, k1, k2, k3 = kt[f, 0], kt[f, 1], kt[f, 2], kt[f, 3]
            k4, k5, k6, k7 = kt[f, 4], kt[f, 5], kt[f, 6], kt[f, 7]
            a0 += qa * k0
            a1 += qa * k1
            a2 += qa * k2
            a3 += qa * k3
            a4 += qa * k4
            a5 += qa * k5
            a6 += qa * k6
            a7 += qa * k7
            b0 += qb * k0
            b1 += qb * k1
            b2 += qb * k2
            b3 += qb * k3
            b4 += qb * k4
            b5 += qb * k5
            b6 += qb * k6
            b7 += qb * k7
        e[i, 0], e[i, 1], e[i, 2], e[i, 3], e[i, 4], e[i, 5], e[i, 6], e[i, 7] = a0, a1, a2, a3, a4, a5, a6, a7
        e[i + 1, 0], e[i + 1, 1], e[i + 1, 2], e[i + 1, 3] = b0, b1, b2, b3
        e[i + 1, 4], e[i + 1, 5], e[i + 1, 6], e[i + 1, 7] = b4, b5, b6, b7
