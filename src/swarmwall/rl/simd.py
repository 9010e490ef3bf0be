"""Explicit vector arithmetic for the table policy's attention, written as LLVM IR (numba
intrinsics) where LLVM's auto-vectoriser does badly: for ``lanes.head_scores`` it vectorises the
sum over features and loads the keys with gathers (their stride is LANES floats), which left the
scores at about one multiply-add a cycle, 40% of a decision (docs/benchmarks.md).

Here a score row is one vector of LANES = 8 keys: each feature's query element is broadcast and
multiplied into the feature's row of transposed keys with a fused multiply-add, eight queries at a
time (eight independent chains, so the adds do not wait on each other). The order of the sum is
fixed (feature by feature, one correctly rounded fma each), so the result does not depend on the
CPU's vector width.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from swarmwall.rl.lanes import LANES

_F32 = ir.FloatType()
_VEC = ir.VectorType(_F32, LANES)
_I64 = ir.IntType(64)


def _c_float32_matrix(ty) -> bool:
    return isinstance(ty, types.Array) and ty.dtype == types.float32 and ty.ndim == 2 and ty.layout == "C"


@intrinsic
def scores_lanes(typingctx, q, kt, e, f0, f1):
    """e[i, :] = sum over f0 <= f < f1 of q[i, f] * kt[f, :] for the queries i < LANES, in order of
    f with one fma per f. q (>= LANES, H), kt (H, LANES), e (>= LANES, LANES): C-contiguous float32
    (not checked at run time: ``fused_table.robot_buffers`` makes them); 0 <= f0 <= f1 <= H."""
    if not all(_c_float32_matrix(a) for a in (q, kt, e)):
        return None
    sig = types.void(q, kt, e, f0, f1)

    def codegen(context, builder, signature, args):
        qa, ka, ea = (context.make_array(signature.args[i])(context, builder, args[i]) for i in range(3))
        lo = context.cast(builder, args[3], signature.args[3], types.int64)
        hi = context.cast(builder, args[4], signature.args[4], types.int64)
        row = builder.extract_value(qa.shape, 1)
        fma = cgutils.get_or_insert_function(builder.module, ir.FunctionType(_VEC, [_VEC] * 3), f"llvm.fma.v{LANES}f32")
        splat = ir.Constant(ir.VectorType(ir.IntType(32), LANES), [0] * LANES)
        undef = ir.Constant(_VEC, ir.Undefined)
        acc = [cgutils.alloca_once_value(builder, ir.Constant(_VEC, [0.0] * LANES)) for _ in range(LANES)]
        with cgutils.for_range(builder, builder.sub(hi, lo), intp=_I64) as loop:
            f = builder.add(loop.index, lo)
            keys = builder.load(builder.bitcast(builder.gep(ka.data, [builder.mul(f, ir.Constant(_I64, LANES))]),
                                                _VEC.as_pointer()), align=4)
            for i in range(LANES):
                qi = builder.load(builder.gep(qa.data, [builder.add(builder.mul(ir.Constant(_I64, i), row), f)]))
                qv = builder.shuffle_vector(builder.insert_element(undef, qi, ir.Constant(ir.IntType(32), 0)),
                                            undef, splat)
                builder.store(builder.call(fma, [qv, keys, builder.load(acc[i])]), acc[i])
        for i in range(LANES):
            dst = builder.bitcast(builder.gep(ea.data, [ir.Constant(_I64, LANES * i)]), _VEC.as_pointer())
            builder.store(builder.load(acc[i]), dst, align=4)
        return context.get_dummy_value()

    return sig, codegen
