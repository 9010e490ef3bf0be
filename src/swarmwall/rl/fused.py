"""Fused greedy inference of the folded Q-network: one GEMM for the Q/K projection of all present
tokens, everything else in numba kernels that run in the step kernels' threading layer.

The eval-mode network is folded as in ``greedy._fold`` (BatchNorm into the token embedding,
1/sqrt(d) into the query projection, value, output projection and head into one map per head),
and restructured without changing the function:

- only present tokens are embedded and projected (padded ones never influence the output), so a
  robot with c sensed neighbours costs c tokens, not K;
- the key bias is dropped: it adds q_i . b_k to every score of query i, a term that depends only on
  the query, and the softmax over keys is invariant to it;
- the per-robot part (c x c scores per head, softmax, the pooled weights beta, the weighted sum of
  the embedded tokens and the folded head map) is one numba ``prange`` over robots, which recomputes
  the embedding of its tokens (3 inputs each) instead of reading it back.

The Q/K projection is the only large product, (V tokens, 128) x (128, 256): it runs through torch
with one thread (``precision="bf16"``: bfloat16 inputs and outputs on the AMX units, whose
results the kernel widens to fp32; ``"fp32"``: an fp32 GEMM), so torch's OpenMP pool never wakes.
``precision="table"`` replaces the embedding, the GEMM and the value terms by the exact
piecewise-affine table of ``rl.fused_table`` (fp32 arithmetic, no GEMM). ``default_precision()`` is
bf16 where the CPU has AMX and the table elsewhere, detected once (``has_amx``); docs/benchmarks.md
has the paired comparisons behind both defaults (the table's at paper scale; bf16's so far a
small ``evaluate`` check).
"""

from __future__ import annotations

import functools
from pathlib import Path

import numba
import numpy as np
from numba import prange

from swarmwall import runtime
from swarmwall.kernel.rollout import PolicyStage, run_block
from swarmwall.kernel.sense import wide_rows
from swarmwall.rl import fused_table, require_torch
from swarmwall.rl.gemm import gemm
from swarmwall.rl.greedy import GreedyPolicy, _fold
from swarmwall.rl.lanes import LANES, head_scores, softmax_pool
from swarmwall.rl.table_rollout import choose, table_scratch

torch = require_torch()

FUSED_PRECISIONS = ("fp32", "bf16", "table")
# Reassociation lets LLVM vectorise the dot products (another summation order, as any BLAS has).
_FAST = {"reassoc", "contract"}


@functools.cache
def has_amx() -> bool:
    """Whether this CPU has the AMX bfloat16 tile units (Linux ``/proc/cpuinfo`` flags) and torch
    can use them through oneDNN; the one place that decides the default precision."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    line = next((ln for ln in flags.splitlines() if ln.startswith("flags")), "")
    have = set(line.split(":", 1)[-1].split())
    return {"amx_bf16", "amx_tile"} <= have and torch.backends.mkldnn.is_available()


def default_precision() -> str:
    """bf16 where the CPU has AMX, the table (fp32 arithmetic) elsewhere."""
    return "bf16" if has_amx() else "table"


def fold_arrays(net) -> dict[str, np.ndarray]:
    """The eval-mode network (``QNetwork``) as the arrays of the fused kernels: its folded form
    (``greedy._fold``, the one derivation of the folded weights from the module's parameters) laid
    out for them, bit for bit the same numbers.

    Returns w_e (3, H) and b_e (H,) the token embedding with BatchNorm folded in; w_qk (H, 2H) the
    query (scaled by 1/sqrt(d)) and key projections, head n's query in columns n*d..(n+1)*d and its
    key in H + n*d..; b_q (H,) the scaled query bias (the key bias is dropped: see the module
    docstring); a (heads, H, A) the value, output and head projections of each head's pooled token
    sum; c (A,) their bias (paid when anyone is sensed); b_head (A,) the head's bias (all a robot
    that senses nobody gets). All float32.
    """
    f = _fold(net, torch.float32)
    with torch.no_grad():
        out = {"w_e": f["w_e"], "b_e": f["b_e"], "w_qk": torch.cat([*f["w_q"], *f["w_k"]], dim=1),
               "b_q": torch.cat(f["b_q"]), "a": torch.stack(f["a"]), "c": f["c"], "b_head": f["b_head"]}
        return {k: np.ascontiguousarray(v.detach().numpy(), np.float32) for k, v in out.items()}


def fold_views(net) -> tuple:
    """numpy views of the parameters and BatchNorm statistics ``fold_into`` reads (valid while they
    are updated in place, as the optimizer, the fused update and ``load_state_dict`` do)."""
    bn = net.norm
    return tuple(t.detach().numpy() for t in (
        net.embed.weight, net.embed.bias, bn.weight, bn.bias, bn.running_mean, bn.running_var,
        net.attn.in_proj_weight, net.attn.in_proj_bias, net.attn.out_proj.weight, net.attn.out_proj.bias,
        net.head.weight, net.head.bias)) + (np.float32(bn.eps), np.int64(net.heads))


@numba.njit(cache=True)
def fold_into(w_emb, b_emb, gamma, beta, mean, var, w_in, b_in, w_out, b_out, w_head, b_head_in, eps, heads,
              w_e, b_e, w_qk, b_q, a, a_t, c, b_head):
    """``fold_arrays`` written into preallocated arrays (its outputs, and a_t (A, heads * H) = a
    laid out as ``FusedPolicy`` reads it) in one call instead of ~20 torch operations; inputs as
    ``fold_views`` gives them: the same function as ``fold_arrays``, rounded differently (other
    summation orders than torch's matrix products; torch's vectorised BatchNorm arithmetic)."""
    hid = w_emb.shape[0]
    d = hid // heads
    n_act = w_head.shape[0]
    scale = np.float32(d ** -0.5)
    for u in range(hid):
        s = gamma[u] / np.sqrt(var[u] + eps)
        for i in range(w_emb.shape[1]):
            w_e[i, u] = w_emb[u, i] * s
        b_e[u] = (b_emb[u] - mean[u]) * s + beta[u]
        b_q[u] = b_in[u] * scale
    for j0 in range(0, hid, 16):  # the transpose in strips of 16 columns: 10x fewer cache misses
        for u in range(hid):
            for j in range(j0, min(j0 + 16, hid)):
                w_qk[j, u] = w_in[u, j] * scale
                w_qk[j, hid + u] = w_in[hid + u, j]
    w_ho = np.zeros((n_act, hid), np.float32)  # head @ out_proj
    for t in range(n_act):
        b_head[t] = b_head_in[t]
        acc_c = np.float32(0.0)
        for k in range(hid):
            wt = w_head[t, k]
            acc_c += wt * b_out[k]
            for j in range(hid):
                w_ho[t, j] += wt * w_out[k, j]
        for j in range(hid):
            acc_c += w_ho[t, j] * b_in[2 * hid + j]
        c[t] = acc_c
    for t in range(n_act):  # a_t[t, n*H + u] = sum over e in order of w_ho[t, n*d + e] w_v[n*d + e, u]
        for n in range(heads):
            row = a_t[t, n * hid:(n + 1) * hid]
            row[:] = 0.0
            for e in range(d):  # along u, the sums are independent: vectorised without reassociation
                wv = w_ho[t, n * d + e]
                w_v = w_in[2 * hid + n * d + e]
                for u in range(hid):
                    row[u] += wv * w_v[u]
            for u in range(hid):
                a[n, u, t] = row[u]


@numba.njit(parallel=True, cache=True, fastmath=_FAST)
def _embed_present(x, m, offsets, w_e, b_e, h, h_bits, out_bf16):
    """Embed the present tokens of x (M, K, 3) (mask m (M, K)) into h (V, H) float32, robot r's
    at rows offsets[r]..offsets[r + 1]; with ``out_bf16`` also write them rounded to bfloat16
    (nearest even) into out_bf16 (V, H) uint16, reading h's bits through h_bits (h viewed as uint32)."""
    mm, k = m.shape
    hid = w_e.shape[1]
    for r in prange(mm):
        row = offsets[r]
        for j in range(k):
            if not m[r, j]:
                continue
            x0, x1, x2 = x[r, j, 0], x[r, j, 1], x[r, j, 2]
            for u in range(hid):
                v = x0 * w_e[0, u] + x1 * w_e[1, u] + x2 * w_e[2, u] + b_e[u]
                h[row, u] = v if v > 0.0 else np.float32(0.0)
            if out_bf16.shape[0] > 0:
                for u in range(hid):
                    bits = h_bits[row, u]
                    out_bf16[row, u] = np.uint16((bits + np.uint32(0x7FFF) + ((bits >> 16) & np.uint32(1))) >> 16)
            row += 1


BLOCK_ROBOTS = 128  # robots per Q/K GEMM block: <= 7 * 128 = 896 tokens, an output of <= 0.9 MB


@numba.njit(parallel=True, cache=True, fastmath=_FAST)
def _attend(offsets, h, qk32, qk16, b_q, a_t, c, b_head, heads, q_out, n_chunks):
    """Q-values q_out (M, A) from the embedded present tokens h (V, H) and their Q/K projections,
    fp32 qk32 (V, 2H) or, when qk32 has no rows, bfloat16 bits qk16 (V, 2H) uint16; a_t (A,
    heads * H) is the folded head map, head n's rows at n*H..(n+1)*H. At most LANES tokens per robot."""
    mm = offsets.shape[0] - 1
    hid = h.shape[1]
    n_chunks = max(1, min(mm, n_chunks))
    for ch in prange(n_chunks):
        # per-chunk buffers; q is the fp32 view of the uint32 buffer the bf16 bits widen into
        q_bits = np.zeros((LANES + 1, hid), np.uint32)  # + 1: the padding query of an odd count
        q = q_bits.view(np.float32)
        kt_bits = np.zeros((hid, LANES), np.uint32)  # keys, transposed: feature x token
        kt = kt_bits.view(np.float32)
        e = np.empty((LANES + 1, LANES), np.float32)
        k_bits = np.empty((LANES + 1) * LANES, np.int32)
        scale = k_bits.view(np.float32)
        lane = np.empty(LANES, np.float32)
        beta = np.empty(LANES, np.float32)
        g = np.empty(heads * hid, np.float32)
        for r in range(ch * mm // n_chunks, (ch + 1) * mm // n_chunks):
            _attend_robot(r, offsets, h, qk32, qk16, b_q, a_t, c, b_head, heads, q_out,
                          q_bits, q, kt_bits, kt, e, k_bits, scale, lane, beta, g)


@numba.njit(cache=True, fastmath=_FAST, inline="always")
def _attend_robot(r, offsets, h, qk32, qk16, b_q, a_t, c, b_head, heads, q_out,
                  q_bits, q, kt_bits, kt, e, k_bits, scale, lane, beta, g):
    hid = h.shape[1]
    d = hid // heads
    n_act = b_head.shape[0]
    o = offsets[r]
    cnt = offsets[r + 1] - o
    for t in range(n_act):
        q_out[r, t] = b_head[t]
    if cnt == 0:
        return
    if qk32.shape[0] == 0:
        for i in range(cnt):
            for u in range(hid):
                q_bits[i, u] = np.uint32(qk16[o + i, u]) << 16
            for u in range(hid):
                kt_bits[u, i] = np.uint32(qk16[o + i, hid + u]) << 16
    else:
        for i in range(cnt):
            for u in range(hid):
                q[i, u] = qk32[o + i, u]
            for u in range(hid):
                kt[u, i] = qk32[o + i, hid + u]
    for i in range(cnt):
        for u in range(hid):
            q[i, u] += b_q[u]
    for j in range(LANES):
        lane[j] = np.float32(1.0) if j < cnt else np.float32(0.0)
    inv = np.float32(1.0) / np.float32(cnt)
    for n in range(heads):
        head_scores(q, kt, cnt, n * d, (n + 1) * d, e)
        softmax_pool(e, cnt, lane, inv, beta, k_bits, scale)
        for u in range(hid):
            g[n * hid + u] = 0.0
        for j in range(cnt):
            bj = beta[j]
            for u in range(hid):
                g[n * hid + u] += bj * h[o + j, u]
    for t in range(n_act):
        acc = c[t]
        for u in range(heads * hid):
            acc += g[u] * a_t[t, u]
        q_out[r, t] += acc


class FusedPolicy:
    """argmax_a Q(obs, a) of a ``QNetwork`` in eval mode through the fused kernels.

    Call with tokens (B, N, K, 3) float32 and mask (B, N, K) bool (any leading shape); returns int8
    actions of the leading shape, like ``policy.GreedyPolicy``. ``precision``: "fp32", "bf16"
    (the Q/K projection's inputs and outputs in bfloat16) or "table" (fp32, each token's query, key
    and value terms from the piecewise-affine table of ``rl.fused_table``, no GEMM), default ``default_precision()``.
    Observations of more than LANES neighbour slots go through the folded torch network
    (``policy.GreedyPolicy``) in the same precision. ``own_gemm``: the fp32 Q/K projection
    through ``rl.gemm`` (fixed rounding, what training acts with under ``rl.update = "simd"``)
    instead of torch's.
    """

    backend = "fused"

    def __init__(self, net, precision: str | None = None, own_gemm: bool = False):
        precision = precision or default_precision()
        if precision not in FUSED_PRECISIONS:
            raise ValueError(f"precision must be one of {FUSED_PRECISIONS}, got {precision!r}")
        if own_gemm and precision != "fp32":
            raise ValueError("own_gemm is an fp32 projection")
        self.precision = precision
        self.own_gemm = own_gemm
        self.net = net.eval()
        self._heads = int(net.heads)
        self._hid = int(net.hidden)
        self._views = None
        self.refold()

    @property
    def n_actions(self) -> int:
        """The modes it picks from: the network's outputs (``Session`` checks them against the controller's)."""
        return int(self.net.head.out_features)

    def refold(self) -> None:
        """Fold the network's current weights (and BatchNorm running statistics) again, whatever
        its train/eval mode: what training's acting step does after every update (with
        ``own_gemm``, through ``fold_into``)."""
        if self.own_gemm:
            if self._views is None:  # first fold: the arrays fold_into writes, shaped as fold_arrays'
                self._views = fold_views(self.net)
                self._f = {k: np.empty_like(v) for k, v in fold_arrays(self.net).items()}
                a = self._f["a"]
                self._a_t = np.empty((a.shape[2], a.shape[0] * a.shape[1]), np.float32)
            f = self._f
            fold_into(*self._views, f["w_e"], f["b_e"], f["w_qk"], f["b_q"], f["a"], self._a_t, f["c"], f["b_head"])
            return
        f = fold_arrays(self.net)
        self._f = f
        self._a_t = np.ascontiguousarray(f["a"].transpose(2, 0, 1).reshape(f["a"].shape[2], -1))
        w = torch.from_numpy(f["w_qk"])
        self._w_qk = w.to(torch.bfloat16) if self.precision == "bf16" else w
        self._table = None  # built on first use: training refolds every update and never asks

    def q_values(self, tokens: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Q-values (..., A) float32."""
        tok = np.ascontiguousarray(tokens, np.float32)
        msk = np.ascontiguousarray(mask, np.bool_)
        lead = tok.shape[:-2]
        k = tok.shape[-2]
        if k > LANES:
            return GreedyPolicy(self.net, "bf16" if self.precision == "bf16" else "fp32").q_values(tok, msk)
        x = tok.reshape(-1, k, 3)
        m = msk.reshape(-1, k)
        f = self._f
        n = m.shape[0]
        out = np.empty((n, f["b_head"].shape[0]), np.float32)
        if self.precision == "table":
            fused_table.attend(x, m, *self._table_args(), out, 64 * numba.get_num_threads())
            return out.reshape(*lead, out.shape[1])
        offsets = np.zeros(n + 1, np.int64)
        np.cumsum(m.sum(axis=1), out=offsets[1:])
        v = int(offsets[-1])
        h = np.empty((v, self._hid), np.float32)
        bf16 = self.precision == "bf16"
        h16 = np.empty((v if bf16 else 0, self._hid), np.uint16)
        _embed_present(x, m, offsets, f["w_e"], f["b_e"], h, h.view(np.uint32), h16)
        # Project and attend a block of robots at a time: one GEMM over every token of a large
        # batch writes tens of MB that are read back from memory, at about half the FLOP rate of
        # GEMMs whose output stays in cache (docs/benchmarks.md). Each row of a GEMM is the same
        # whatever rows are beside it, so the blocks give the one large GEMM's values.
        for r0 in range(0, max(n, 1), BLOCK_ROBOTS):
            r1 = min(r0 + BLOCK_ROBOTS, n)
            t0, t1 = int(offsets[r0]), int(offsets[r1])
            hb, ob = h[t0:t1], offsets[r0:r1 + 1] - t0
            qk32, qk16 = self._gemm(hb, h16[t0:t1] if bf16 else h16, t1 - t0)
            _attend(ob, hb, qk32, qk16, f["b_q"], self._a_t, f["c"], f["b_head"], self._heads, out[r0:r1],
                    64 * numba.get_num_threads())
        return out.reshape(*lead, out.shape[1])

    def _table_args(self) -> tuple:
        """The table policy's arrays as ``fused_table.robot_q`` takes them (w_e .. heads); the table
        is built on first use."""
        if self._table is None:
            self._table = fused_table.build_table(self._f)
        f, t = self._f, self._table
        return (f["w_e"], f["b_e"], t["w"], t["table"], t["cross_ptr"], t["cross_idx"], t["grid"], f["b_q"],
                f["c"], f["b_head"], np.int64(self._heads))

    def run_block(self, state, p, controller, steps: int, metrics_out: np.ndarray, cols: np.ndarray,
                  extra: bool, readings_out, save_every: int = 0, positions_out: np.ndarray | None = None):
        """``steps`` RL steps of ``state`` deciding inside one kernel call (``rl.table_rollout``): the
        ``kernel.rollout.run_block`` of this policy, bit-identical to stepping with it. None where it
        cannot (another precision than "table", more than LANES neighbour slots, rows of many
        robots): then the caller steps."""
        if self.precision != "table" or p.k > LANES or wide_rows(state, p):
            return None
        stage = PolicyStage(choose, table_scratch, self._table_args())
        return run_block(state, p, controller, steps, metrics_out, cols, extra=extra, readings_out=readings_out,
                         save_every=save_every, positions_out=positions_out, policy=stage)

    def _gemm(self, h: np.ndarray, h16: np.ndarray, v: int) -> tuple[np.ndarray, np.ndarray]:
        """The Q/K projection of the embedded tokens, through torch (``own_gemm``: ``rl.gemm``):
        (fp32 (V, 2H), bf16 bits)."""
        empty32 = np.empty((0, 2 * self._hid), np.float32)
        empty16 = np.empty((0, 2 * self._hid), np.uint16)
        if v == 0:
            return np.zeros((1, 2 * self._hid), np.float32), empty16
        if self.own_gemm:
            return gemm(h, self._f["w_qk"], np.empty((v, 2 * self._hid), np.float32)), empty16
        with runtime.torch_threads():
            if self.precision == "bf16":
                prod = torch.from_numpy(h16.view(np.int16)).view(torch.bfloat16) @ self._w_qk
                return empty32, prod.view(torch.int16).numpy().view(np.uint16)
            return (torch.from_numpy(h) @ self._w_qk).numpy(), empty16

    def __call__(self, tokens: np.ndarray, mask: np.ndarray) -> np.ndarray:
        return self.q_values(tokens, mask).argmax(axis=-1).astype(np.int8)
