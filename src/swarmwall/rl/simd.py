"""Explicit vector code for the table policy's per-robot arithmetic (``fused_table.robot_q``),
written as LLVM IR through numba intrinsics where LLVM's auto-vectoriser does badly. For the
attention scores (``lanes.head_scores``) it vectorised the sum over the features and loaded the
transposed keys (a stride of LANES floats) with gathers: about one multiply-add a cycle, 40% of a
decision (docs/benchmarks.md).

- ``scores_lanes``: a score row is one vector of LANES = 8 keys; each feature's query element is
  broadcast and multiplied into the feature's 8 keys with one fused multiply-add, eight queries at
  a time (eight independent chains). The order of the sum is fixed (feature by feature, one
  correctly rounded fma each), whatever the CPU's vector width.
- ``project_cell``: a token's row of the table in vectors of CHUNK floats.
- ``softmax_pool_lanes``: ``lanes.softmax_pool`` a score row per vector.
- ``transpose_keys``: the keys of a robot's token rows, feature-major for ``scores_lanes``, in
  8 x 8 blocks transposed in registers (it replaced one scalar store per key element).

The last two round exactly as the scalar numba they replaced (no fastmath: no fma, no
reassociation), which tests/test_rl_simd.py checks bit for bit.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from swarmwall.rl.lanes import EXP_POLY, LANES, LN2_HI, LN2_LO, LOG2E

_F32 = ir.FloatType()
_VEC = ir.VectorType(_F32, LANES)
_I64 = ir.IntType(64)


def _c_array(ty, ndim: int, dtype=types.float32) -> bool:
    """Whether numba type ``ty`` is a C-contiguous array of ``ndim`` dimensions of ``dtype``."""
    return isinstance(ty, types.Array) and ty.ndim == ndim and ty.dtype == dtype and ty.layout == "C"


@intrinsic
def scores_lanes(typingctx, q, kt, e, f0, f1):
    """e[i, :] = sum over f0 <= f < f1 of q[i, f] * kt[f, :] for the queries i < LANES, in order of
    f with one fma per f. q (>= LANES, H), kt (H, LANES), e (>= LANES, LANES): C-contiguous float32
    (not checked at run time: ``fused_table.robot_buffers`` makes them); 0 <= f0 <= f1 <= H."""
    if not all(_c_array(a, 2) for a in (q, kt, e)):
        return None
    sig = types.void(q, kt, e, f0, f1)

    def codegen(context, builder, signature, args):
        qa, ka, ea = (context.make_array(signature.args[i])(context, builder, args[i]) for i in range(3))
        lo = context.cast(builder, args[3], signature.args[3], types.int64)
        hi = context.cast(builder, args[4], signature.args[4], types.int64)
        row = builder.extract_value(qa.shape, 1)
        fma = cgutils.get_or_insert_function(builder.module, ir.FunctionType(_VEC, [_VEC] * 3), f"llvm.fma.v{LANES}f32")
        acc = [cgutils.alloca_once_value(builder, ir.Constant(_VEC, [0.0] * LANES)) for _ in range(LANES)]
        with cgutils.for_range(builder, builder.sub(hi, lo), intp=_I64) as loop:
            f = builder.add(loop.index, lo)
            keys = builder.load(builder.bitcast(builder.gep(ka.data, [builder.mul(f, ir.Constant(_I64, LANES))]),
                                                _VEC.as_pointer()), align=4)
            for i in range(LANES):
                qi = builder.load(builder.gep(qa.data, [builder.add(builder.mul(ir.Constant(_I64, i), row), f)]))
                builder.store(builder.call(fma, [_splat(builder, qi, LANES), keys, builder.load(acc[i])]), acc[i])
        for i in range(LANES):
            dst = builder.bitcast(builder.gep(ea.data, [ir.Constant(_I64, LANES * i)]), _VEC.as_pointer())
            builder.store(builder.load(acc[i]), dst, align=4)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def transpose_keys(typingctx, rows, col0, kt):
    """kt[f, j] = rows[j, col0 + f] for f < H = kt.shape[0] and j < LANES: the keys of a robot's
    token rows, feature-major as ``scores_lanes`` reads them; each LANES x LANES block transposed
    in registers (three stages of two-input shuffles, each swapping the off-diagonal blocks of
    half the previous size), the features past the last whole block one by one. rows (LANES, >=
    col0 + H), kt (H, LANES): C-contiguous float32 (not checked at run time)."""
    if not (_c_array(rows, 2) and _c_array(kt, 2)):
        return None
    sig = types.void(rows, col0, kt)

    def codegen(context, builder, signature, args):
        ra, ka = (context.make_array(signature.args[i])(context, builder, args[i]) for i in (0, 2))
        c0 = context.cast(builder, args[1], signature.args[1], types.int64)
        width = builder.extract_value(ra.shape, 1)
        hid = builder.extract_value(ka.shape, 0)
        lanes = ir.Constant(_I64, LANES)

        def src(j, f):  # offset of rows[j, col0 + f]
            return builder.add(builder.mul(ir.Constant(_I64, j), width), builder.add(c0, f))

        with cgutils.for_range(builder, builder.udiv(hid, lanes), intp=_I64) as blk:
            f0 = builder.mul(blk.index, lanes)
            v = [builder.load(builder.bitcast(builder.gep(ra.data, [src(j, f0)]), _VEC.as_pointer()), align=4)
                 for j in range(LANES)]
            b = LANES // 2
            while b >= 1:
                nxt = list(v)
                for i in range(LANES):
                    if i & b:
                        continue
                    lo = [f if not f & b else LANES + f - b for f in range(LANES)]
                    hi = [f + b if not f & b else LANES + f for f in range(LANES)]
                    for dst, idx in ((i, lo), (i + b, hi)):
                        nxt[dst] = builder.shuffle_vector(v[i], v[i + b],
                                                          ir.Constant(ir.VectorType(ir.IntType(32), LANES), idx))
                v = nxt
                b //= 2
            for f in range(LANES):
                dst = builder.gep(ka.data, [builder.mul(builder.add(f0, ir.Constant(_I64, f)), lanes)])
                builder.store(v[f], builder.bitcast(dst, _VEC.as_pointer()), align=4)
        done = builder.mul(builder.udiv(hid, lanes), lanes)
        with cgutils.for_range(builder, builder.sub(hid, done), intp=_I64) as rest:
            f = builder.add(done, rest.index)
            for j in range(LANES):
                x = builder.load(builder.gep(ra.data, [src(j, f)]))
                builder.store(x, builder.gep(ka.data, [builder.add(builder.mul(f, lanes), ir.Constant(_I64, j))]))
        return context.get_dummy_value()

    return sig, codegen


CHUNK = 16  # floats per vector of ``project_cell``: one AVX-512 register, two AVX2 ones
_GROUP = 4  # vectors that ``project_cell`` adds each crossing unit to at once
_ROW = ir.VectorType(_F32, CHUNK)


@intrinsic
def project_cell(typingctx, cell, x0, x1, w, units, zs, n_units, out):
    """out[c] = (x0 * cell[0, c] + x1 * cell[1, c]) + cell[2, c], then out[c] += zs[p] * w[units[p], c]
    for p < n_units in order: a token's row of the table (``fused_table``: its cell's affine part,
    then its active crossing units), rounded as numba rounds those expressions without fastmath (no
    fma). cell (3, W), w (H, W), out (>= W,) float32 with W a multiple of CHUNK (not checked at run
    time: ``fused_table.build_table`` pads it); units (>= n_units,) int32, zs float32; all
    C-contiguous."""
    if not (_c_array(cell, 2) and _c_array(w, 2) and _c_array(units, 1, types.int32) and _c_array(zs, 1)
            and _c_array(out, 1)):
        return None
    sig = types.void(cell, x0, x1, w, units, zs, n_units, out)

    def codegen(context, builder, signature, args):
        ca, wa, ua, za, oa = (context.make_array(signature.args[i])(context, builder, args[i]) for i in (0, 3, 4, 5, 7))
        x0v, x1v = (_splat(builder, context.cast(builder, args[i], signature.args[i], types.float32), CHUNK)
                    for i in (1, 2))
        n = context.cast(builder, args[6], signature.args[6], types.int64)
        width = builder.extract_value(ca.shape, 1)
        acc = [cgutils.alloca_once(builder, _ROW) for _ in range(_GROUP)]

        def columns(c, k):  # the k vectors from column c: each unit's index and z read once for all k
            cols = [builder.add(c, ir.Constant(_I64, v * CHUNK)) for v in range(k)]
            for v, cv in enumerate(cols):
                t0, t1, t2 = (_load_row(builder, ca.data, builder.add(builder.mul(ir.Constant(_I64, r), width), cv))
                              for r in range(3))
                builder.store(builder.fadd(builder.fadd(builder.fmul(x0v, t0), builder.fmul(x1v, t1)), t2), acc[v])
            with cgutils.for_range(builder, n, intp=_I64) as unit:
                base = builder.mul(builder.sext(builder.load(builder.gep(ua.data, [unit.index])), _I64), width)
                z = _splat(builder, builder.load(builder.gep(za.data, [unit.index])), CHUNK)
                for v, cv in enumerate(cols):
                    wrow = _load_row(builder, wa.data, builder.add(base, cv))
                    builder.store(builder.fadd(builder.load(acc[v]), builder.fmul(z, wrow)), acc[v])
            for v, cv in enumerate(cols):
                builder.store(builder.load(acc[v]), builder.bitcast(builder.gep(oa.data, [cv]), _ROW.as_pointer()),
                              align=4)

        span = ir.Constant(_I64, _GROUP * CHUNK)
        groups = builder.udiv(width, span)
        with cgutils.for_range(builder, groups, intp=_I64) as g:
            columns(builder.mul(g.index, span), _GROUP)
        done = builder.mul(groups, span)
        with cgutils.for_range(builder, builder.udiv(builder.sub(width, done), ir.Constant(_I64, CHUNK)),
                               intp=_I64) as rest:
            columns(builder.add(done, builder.mul(rest.index, ir.Constant(_I64, CHUNK))), 1)
        return context.get_dummy_value()

    return sig, codegen


def _splat(builder, x, n):
    """<n x x.type> with every lane x."""
    undef = ir.Constant(ir.VectorType(x.type, n), ir.Undefined)
    one = builder.insert_element(undef, x, ir.Constant(ir.IntType(32), 0))
    return builder.shuffle_vector(one, undef, ir.Constant(ir.VectorType(ir.IntType(32), n), [0] * n))


def _load_row(builder, base, offset):
    return builder.load(builder.bitcast(builder.gep(base, [offset]), _ROW.as_pointer()), align=4)


@intrinsic
def softmax_pool_lanes(typingctx, e, cnt, inv, beta):
    """``lanes.softmax_pool`` with each score row as one vector: beta[j] = inv * sum over i < cnt of
    softmax(e[i, :cnt])[j], 0 in the lanes >= cnt. It rounds as that function does when compiled
    without fastmath (``lanes.exp_lanes``' polynomial operation for operation, the lanes summed in
    order), and where the lanes >= cnt hold finite scores its result is the same to the last bit
    (the row's best is taken over the lanes < cnt with NaN skipped, as numba's max skips it; its
    order can only change the sign of a zero best, which no later step sees). Unlike it, the lanes
    >= cnt are selected away, not multiplied by 0, so they may hold anything (NaN included). e (>=
    cnt, LANES) is left as it was; e and beta (LANES,): C-contiguous float32."""
    if not (_c_array(e, 2) and _c_array(beta, 1)):
        return None
    sig = types.void(e, cnt, inv, beta)

    def codegen(context, builder, signature, args):
        ea, ba = (context.make_array(signature.args[i])(context, builder, args[i]) for i in (0, 3))
        n = context.cast(builder, args[1], signature.args[1], types.int64)
        inv = context.cast(builder, args[2], signature.args[2], types.float32)
        i32v = ir.VectorType(ir.IntType(32), LANES)
        present = builder.icmp_signed("<", ir.Constant(i32v, list(range(LANES))),
                                      _splat(builder, builder.trunc(n, ir.IntType(32)), LANES))
        low = _vconst(-3.0e38)
        zero = _vconst(0.0)
        pooled = cgutils.alloca_once_value(builder, zero)
        with cgutils.for_range(builder, n, intp=_I64) as row:
            s = builder.load(builder.bitcast(builder.gep(ea.data, [builder.mul(row.index, ir.Constant(_I64, LANES))]),
                                             _VEC.as_pointer()), align=4)
            cand = builder.select(builder.and_(present, builder.fcmp_ordered("==", s, s)), s, low)
            best = _max_lanes(builder, cand)
            x = builder.select(present, _exp_lanes(builder, builder.fsub(s, _splat(builder, best, LANES))), zero)
            tot = ir.Constant(_F32, 0.0)
            for j in range(LANES):  # in order of the lanes, as the scalar loop adds them
                tot = builder.fadd(tot, builder.extract_element(x, ir.Constant(ir.IntType(32), j)))
            w = builder.fdiv(inv, tot)
            builder.store(builder.fadd(builder.load(pooled), builder.fmul(x, _splat(builder, w, LANES))), pooled)
        builder.store(builder.load(pooled), builder.bitcast(ba.data, _VEC.as_pointer()), align=4)
        return context.get_dummy_value()

    return sig, codegen


def _max_lanes(builder, x):
    """The largest lane of x (no NaN lanes), by halving."""
    width = LANES
    while width > 1:
        width //= 2
        hi = builder.shuffle_vector(x, x, ir.Constant(ir.VectorType(ir.IntType(32), LANES),
                                                      [width + j if j < width else j for j in range(LANES)]))
        x = builder.select(builder.fcmp_ordered(">", hi, x), hi, x)
    return builder.extract_element(x, ir.Constant(ir.IntType(32), 0))


def _vconst(x: float):
    return ir.Constant(_VEC, [float(np.float32(x))] * LANES)


def _exp_lanes(builder, x):
    """``lanes.exp_lanes`` of the vector x, operation for operation."""
    t = builder.select(builder.fcmp_ordered(">", _vconst(-87.0), x), _vconst(-87.0), x)  # max(x, -87)
    v = builder.select(builder.fcmp_ordered("<", _vconst(0.0), t), _vconst(0.0), t)  # min(t, 0)
    floor = cgutils.get_or_insert_function(builder.module, ir.FunctionType(_VEC, [_VEC]), f"llvm.floor.v{LANES}f32")
    kf = builder.call(floor, [builder.fadd(builder.fmul(v, _vconst(LOG2E)), _vconst(0.5))])
    f = builder.fsub(builder.fsub(v, builder.fmul(kf, _vconst(LN2_HI))), builder.fmul(kf, _vconst(LN2_LO)))
    y = _vconst(EXP_POLY[0])
    for c in EXP_POLY[1:]:
        y = builder.fadd(builder.fmul(y, f), _vconst(c))
    y = builder.fadd(builder.fadd(builder.fmul(builder.fmul(y, f), f), f), _vconst(1.0))
    i32v = ir.VectorType(ir.IntType(32), LANES)
    k = builder.shl(builder.add(builder.fptosi(kf, i32v), ir.Constant(i32v, [127] * LANES)),
                    ir.Constant(i32v, [23] * LANES))
    return builder.fmul(y, builder.bitcast(k, _VEC))
