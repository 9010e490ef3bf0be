"""A float32 matrix product whose rounding is fixed by its definition, for training's GEMMs.

``gemm(a, b, c)``: c[i, j] = init + sum over p of a[i, p] * b[p, j], summed in order of p with
one correctly rounded fused multiply-add per term (``llvm.fma``: exact on every CPU, a library
call where the CPU has no FMA unit); init is 0, bias[j], or c[i, j] itself (``accumulate``).

The blocking (a block of c's rows x columns held in vector registers while the k loop runs over a
packed copy of the block's rows of a and a panel of b) only decides which elements are computed
when, never the order of an element's sum, so the result is the same to the last bit on every
CPU and for every blocking (tests/test_rl_gemm.py), unlike a BLAS library's. It is chosen for the
register file: 6 rows x 4 vectors of 16 floats (24 of AVX-512's 32 registers), else 4 rows x 3
vectors of 8 floats (12 of AVX2's 16).

Why not torch's: on this project's AMD VM torch's MKL sgemm runs the update's (~450 x 128) x
(128 x 256) products at 70-85 GFLOP/s, this kernel at 150-185 (benchmarks/bench_gemm.py), and MKL's
rounding depends on the code path it dispatches for on each CPU.
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import binding as llvm
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

_F32 = ir.FloatType()
_I64 = ir.IntType(64)


def host_blocking() -> tuple[int, int, int]:
    """(rows, vectors, floats per vector) of the accumulator block for this CPU."""
    features = llvm.get_host_cpu_features()
    return (6, 4, 16) if features.get("avx512f", False) else (4, 3, 8)


def _arr(ty, ndim: int) -> bool:
    return isinstance(ty, types.Array) and ty.ndim == ndim and ty.dtype == types.float32 and ty.layout == "C"


def make_gemm(rows: int, vecs: int, width: int):
    """The intrinsic ``gemm_(a, sa_m, sa_k, b, c, bias, accumulate, pack)`` with blocks of ``rows``
    rows x ``vecs`` vectors of ``width`` floats."""

    @intrinsic
    def gemm_(typingctx, a, sa_m, sa_k, b, c, bias, accumulate, pack):
        return _typed(a, b, c, bias, pack, accumulate, sa_m, sa_k, rows, vecs, width)

    return gemm_


def _typed(a, b, c, bias, pack, accumulate, sa_m, sa_k, rows_, vecs_, width_):
    """c (M, N) = init + (a as (M, K) with element strides sa_m, sa_k) @ b (K, N); init is c's own
    values where ``accumulate`` is nonzero, else bias (N,). pack (>= rows_ * K,) is scratch for a
    block of a's rows, laid out k-major. All float32, C-contiguous; shapes are the caller's to
    check (``gemm``)."""
    if not (isinstance(a, types.Array) and a.dtype == types.float32 and a.layout == "C"
            and all(_arr(x, nd) for x, nd in ((b, 2), (c, 2), (bias, 1), (pack, 1)))):
        return None
    sig = types.void(a, sa_m, sa_k, b, c, bias, accumulate, pack)

    def codegen(context, builder, signature, args):
        aa, ba, ca, biasa, pa = (context.make_array(signature.args[i])(context, builder, args[i])
                                 for i in (0, 3, 4, 5, 7))
        sm, sk, md = (context.cast(builder, args[i], signature.args[i], types.int64) for i in (1, 2, 6))
        k = builder.extract_value(ba.shape, 0)
        m = builder.extract_value(ca.shape, 0)
        n = builder.extract_value(ca.shape, 1)
        own_init = builder.icmp_signed("!=", md, _const(0))

        def pack_rows(i0, rows):
            """pack[p * rows + r] = a[i0 + r, p]: the block's a in the order the k loop reads it."""
            with cgutils.for_range(builder, k, intp=_I64) as loop:
                for r in range(rows):
                    src = builder.add(builder.mul(builder.add(i0, _const(r)), sm), builder.mul(loop.index, sk))
                    dst = builder.add(builder.mul(loop.index, _const(rows)), _const(r))
                    builder.store(builder.load(builder.gep(aa.data, [src])), builder.gep(pa.data, [dst]))

        def block(i0, j0, rows, vecs, width):
            """The rows x (vecs * width) block of c at (i0, j0), its rows of a packed."""
            vt = ir.VectorType(_F32, width)
            fma = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vt, [vt] * 3),
                                                 f"llvm.fma.v{width}f32")

            def vec_at(base, off):
                return builder.bitcast(builder.gep(base, [off]), vt.as_pointer())

            c_at = [[vec_at(ca.data, builder.add(builder.mul(builder.add(i0, _const(r)), n), _const_add(builder, j0,
                                                                                                       v * width)))
                     for v in range(vecs)] for r in range(rows)]
            acc = [[cgutils.alloca_once(builder, vt) for _ in range(vecs)] for _ in range(rows)]
            for r in range(rows):
                for v in range(vecs):
                    from_bias = builder.load(vec_at(biasa.data, _const_add(builder, j0, v * width)), align=4)
                    builder.store(builder.select(own_init, builder.load(c_at[r][v], align=4), from_bias), acc[r][v])
            b_row = builder.gep(ba.data, [j0])
            with cgutils.for_range(builder, k, intp=_I64) as loop:
                p = loop.index
                b_p = builder.gep(b_row, [builder.mul(p, n)])
                bv = [builder.load(vec_at(b_p, _const(v * width)), align=4) for v in range(vecs)]
                a_p = builder.gep(pa.data, [builder.mul(p, _const(rows))])
                for r in range(rows):
                    xs = _splat(builder, builder.load(builder.gep(a_p, [_const(r)])), width)
                    for v in range(vecs):
                        builder.store(builder.call(fma, [xs, bv[v], builder.load(acc[r][v])]), acc[r][v])
            for r in range(rows):
                for v in range(vecs):
                    builder.store(builder.load(acc[r][v]), c_at[r][v], align=4)

        def columns(i0, rows):
            """The block rows i0 .. i0 + rows, every column."""
            pack_rows(i0, rows)
            span = _const(vecs_ * width_)
            panels = builder.udiv(n, span)
            with cgutils.for_range(builder, panels, intp=_I64) as jp:
                block(i0, builder.mul(jp.index, span), rows, vecs_, width_)
            done = builder.mul(panels, span)
            vectors = builder.udiv(builder.sub(n, done), _const(width_))
            with cgutils.for_range(builder, vectors, intp=_I64) as jv:
                block(i0, builder.add(done, builder.mul(jv.index, _const(width_))), rows, 1, width_)
            done = builder.add(done, builder.mul(vectors, _const(width_)))
            with cgutils.for_range(builder, builder.sub(n, done), intp=_I64) as js:
                block(i0, builder.add(done, js.index), rows, 1, 1)

        full = builder.udiv(m, _const(rows_))
        with cgutils.for_range(builder, full, intp=_I64) as ib:
            columns(builder.mul(ib.index, _const(rows_)), rows_)
        with cgutils.for_range(builder, builder.sub(m, builder.mul(full, _const(rows_))), intp=_I64) as it:
            columns(builder.add(builder.mul(full, _const(rows_)), it.index), 1)
        return context.get_dummy_value()

    return sig, codegen


def _const(x: int):
    return ir.Constant(_I64, x)


def _const_add(builder, x, y: int):
    return builder.add(x, _const(y)) if y else x


def _splat(builder, x, width: int):
    one = builder.insert_element(ir.Constant(ir.VectorType(_F32, width), ir.Undefined), x,
                                 ir.Constant(ir.IntType(32), 0))
    return builder.shuffle_vector(one, ir.Constant(ir.VectorType(_F32, width), ir.Undefined),
                                  ir.Constant(ir.VectorType(ir.IntType(32), width), [0] * width))


BLOCKING = host_blocking()
_gemm = make_gemm(*BLOCKING)
_PACK = BLOCKING[0]


@numba.njit(cache=True)
def _gemm_nn(a, b, c, bias, accumulate):
    _gemm(a, a.shape[1], 1, b, c, bias, accumulate, np.empty(_PACK * b.shape[0], np.float32))


@numba.njit(cache=True)
def _gemm_tn(a, b, c, bias, accumulate):
    _gemm(a, 1, a.shape[1], b, c, bias, accumulate, np.empty(_PACK * b.shape[0], np.float32))


def gemm(a: np.ndarray, b: np.ndarray, c: np.ndarray, bias: np.ndarray | None = None, accumulate: bool = False,
         trans_a: bool = False) -> np.ndarray:
    """c = init + a @ b (``trans_a``: a.T @ b), in place, returned; init = bias (N,) (default 0),
    or c itself with ``accumulate``. a (M, K) (``trans_a``: (K, M)), b (K, N), c (M, N):
    C-contiguous float32 (checked: ValueError)."""
    if bias is None:
        bias = np.zeros(b.shape[1], np.float32)
    if any(x.dtype != np.float32 or not x.flags.c_contiguous for x in (a, b, c, bias)):
        raise ValueError("gemm takes C-contiguous float32 arrays")
    m, ka = (a.shape[1], a.shape[0]) if trans_a else a.shape
    if b.shape[0] != ka or c.shape != (m, b.shape[1]) or bias.shape != (b.shape[1],):
        raise ValueError(f"gemm shapes do not match: a {a.shape} (trans_a={trans_a}), b {b.shape}, c {c.shape}, "
                         f"bias {bias.shape}")
    (_gemm_tn if trans_a else _gemm_nn)(a, b, c, bias, np.int64(accumulate))
    return c
