"""The DQN update's forward and backward pass of the online Q-network, written out by hand.

``rl.update = "simd"`` (the default) and ``"fused"`` compute the TD loss and every parameter's gradient here
instead of through torch's autograd; the gradients are then clipped and applied by the same
``torch.optim.Adam`` as before, so the optimizer and the checkpoint do not change. It is the
function of ``QNetwork.forward`` + ``train.td_loss`` (same dropout draws from the same generator,
same BatchNorm batch statistics over the present tokens and the same running-statistics update),
computed in fewer and larger operations:

- only present tokens are embedded, normalised and projected (padded ones have no influence on
  the output, and their gradient is exactly zero), so the Q/K projection is one (V, 128) x
  (128, 256) GEMM for the V present tokens, and its backward two more (``rl.gemm`` under
  "simd", torch with one thread under "fused");
- everything after the pool is linear in the pooled token sums g (heads x 128 per robot), and the
  loss reads one Q-value per robot (its action), so the value, output and head projections and
  their gradients reduce to rank-4 products (``_dense``), about 0.1 MFLOP instead of ~13;
- the per-robot attention (c x c scores per head, softmax with ``lanes.exp_lanes``' vectorised
  exp, pool) and its backward, the embedding
  and BatchNorm and their backward are numba kernels (serial: one training world is one core's
  work, and a parallel launch on a loaded machine waits for a second core).

It is not bit-identical to autograd (other summation orders, BatchNorm statistics accumulated in
float64): tests/test_rl_update.py checks the loss and every gradient against autograd (relative
error ~1e-6) and that resume stays exact. The target network's Q-values come from the fused
inference path (``rl.fused.FusedPolicy``: the table under "simd", fp32 under "fused"), refolded at
every target copy.
"""

from __future__ import annotations

import numba
import numpy as np

from swarmwall.rl import require_torch
from swarmwall.rl.gemm import gemm
from swarmwall.rl.lanes import exp_lanes
from swarmwall.rl.network import QNetwork

torch = require_torch()

_FAST = {"reassoc", "contract"}


@numba.njit(cache=True, fastmath=_FAST)
def _offsets(m, offsets, x, x_p):
    """Present-token layout: offsets (M + 1,) of robot r's tokens in x_p (V, 3), gathered from x
    (M, K, 3) by mask m (M, K)."""
    mm, k = m.shape
    row = 0
    for r in range(mm):
        offsets[r] = row
        for j in range(k):
            if m[r, j]:
                x_p[row, 0], x_p[row, 1], x_p[row, 2] = x[r, j, 0], x[r, j, 1], x[r, j, 2]
                row += 1
    offsets[mm] = row


@numba.njit(cache=True, fastmath=_FAST)
def _embed_forward(x_p, w_e, b_e, gamma, beta, run_mean, run_var, eps, momentum, batch_stats, u, p,
                   xhat, y, h, inv_std):
    """Linear(3, H) -> BatchNorm -> ReLU -> dropout of the present tokens x_p (V, 3).

    w_e (H, 3), b_e, gamma, beta (H,); run_mean, run_var (H,) updated in place when
    ``batch_stats`` (batch statistics, biased variance for the norm, unbiased for the running
    variance), else used. u (V, H): the dropout draws (keep where u >= p; unused when p == 0).
    Writes xhat (V, H) the normalised tokens, y (V, H) the norm's output, h (V, H) the embedded
    tokens, inv_std (H,) the 1 / std the norm used. (Rows are taken as 1-d views throughout:
    loops over a view from 0 vectorise, 2-d indexing with offsets does not.)"""
    v, hid = xhat.shape
    w0, w1, w2 = w_e[:, 0].copy(), w_e[:, 1].copy(), w_e[:, 2].copy()
    mean = np.zeros(hid)
    for t in range(v):
        z = xhat[t]
        x0, x1, x2 = x_p[t, 0], x_p[t, 1], x_p[t, 2]
        for c in range(hid):
            z[c] = x0 * w0[c] + x1 * w1[c] + x2 * w2[c] + b_e[c]
            mean[c] += z[c]
    var = np.zeros(hid)
    if batch_stats:
        for c in range(hid):
            mean[c] /= v
        for t in range(v):
            z = xhat[t]
            for c in range(hid):
                dz = z[c] - mean[c]
                var[c] += dz * dz
        for c in range(hid):
            var[c] /= v
            inv_std[c] = 1.0 / np.sqrt(var[c] + eps)
            run_mean[c] = (1.0 - momentum) * run_mean[c] + momentum * mean[c]
            run_var[c] = (1.0 - momentum) * run_var[c] + momentum * var[c] * v / (v - 1)
    else:
        for c in range(hid):
            mean[c] = run_mean[c]
            inv_std[c] = 1.0 / np.sqrt(run_var[c] + eps)
    mean32 = mean.astype(np.float32)
    scale = np.float32(1.0 / (1.0 - p)) if p > 0.0 else np.float32(1.0)
    drop = p > 0.0
    for t in range(v):
        z, yt, ht = xhat[t], y[t], h[t]
        ut = u[t] if drop else u[0:0].reshape(-1)
        for c in range(hid):
            xh = (z[c] - mean32[c]) * inv_std[c]
            z[c] = xh
            yy = gamma[c] * xh + beta[c]
            yt[c] = yy
            a = yy if yy > 0.0 else np.float32(0.0)
            if drop and ut[c] < p:
                a = np.float32(0.0)
            ht[c] = a * scale


@numba.njit(cache=True, fastmath=_FAST)
def _embed_backward(x_p, dh, xhat, y, gamma, inv_std, batch_stats, u, p, dw_e, db_e, dgamma, dbeta):
    """Backward of ``_embed_forward``: dh (V, H) the gradient of h, overwritten with that of the
    norm's output; writes dw_e (H, 3), db_e, dgamma, dbeta (H,)."""
    v, hid = dh.shape
    scale = np.float32(1.0 / (1.0 - p)) if p > 0.0 else np.float32(1.0)
    drop = p > 0.0
    s_dy = np.zeros(hid)
    s_dyx = np.zeros(hid)
    for t in range(v):
        g, yt, xt = dh[t], y[t], xhat[t]
        ut = u[t] if drop else u[0:0].reshape(-1)
        for c in range(hid):
            gc = g[c] * scale
            if yt[c] <= 0.0 or (drop and ut[c] < p):
                gc = np.float32(0.0)
            g[c] = gc  # now dy
            s_dy[c] += gc
            s_dyx[c] += gc * xt[c]
    k1 = np.empty(hid, np.float32)
    k2 = np.empty(hid, np.float32)
    gs = np.empty(hid, np.float32)
    for c in range(hid):
        dgamma[c] = s_dyx[c]
        dbeta[c] = s_dy[c]
        gs[c] = gamma[c] * inv_std[c]
        k1[c] = s_dy[c] / v if batch_stats else 0.0
        k2[c] = s_dyx[c] / v if batch_stats else 0.0
    a0, a1, a2, a3 = np.zeros(hid), np.zeros(hid), np.zeros(hid), np.zeros(hid)
    for t in range(v):
        g, xt = dh[t], xhat[t]
        x0, x1, x2 = x_p[t, 0], x_p[t, 1], x_p[t, 2]
        for c in range(hid):
            dz = gs[c] * (g[c] - k1[c] - xt[c] * k2[c])
            a0[c] += dz * x0
            a1[c] += dz * x1
            a2[c] += dz * x2
            a3[c] += dz
    for c in range(hid):
        dw_e[c, 0], dw_e[c, 1], dw_e[c, 2], db_e[c] = a0[c], a1[c], a2[c], a3[c]


@numba.njit(cache=True, fastmath=_FAST)
def _attend_forward(offsets, h, qk, heads, att, g):
    """Per-robot attention and mean pool. h (V, H) embedded present tokens, qk (V, 2H) their query
    and key projections (biases included). Writes att (M, heads, K, K) the attention weights
    (query, key; the c x c top-left block of a robot with c tokens) and g (M, heads, H) the pooled
    sums sum_j beta_j h_j with beta_j = mean over queries of the weight on key j."""
    mm = offsets.shape[0] - 1
    hid = h.shape[1]
    d = hid // heads
    k = att.shape[3]
    sc = np.float32(d ** -0.5)
    e = np.empty(k * k, np.float32)  # one head's scores, row-major (query, key)
    k_bits = np.empty(k * k, np.int32)
    scale = k_bits.view(np.float32)
    for r in range(mm):
        o = offsets[r]
        cnt = offsets[r + 1] - o
        for n in range(heads):
            for u in range(hid):
                g[r, n, u] = 0.0
        if cnt == 0:
            continue
        inv = np.float32(1.0) / np.float32(cnt)
        c2 = cnt * cnt
        for n in range(heads):
            for i in range(cnt):
                best = np.float32(-3.0e38)
                q = qk[o + i, n * d:(n + 1) * d]  # 1-d views: loops from 0 vectorise
                for j in range(cnt):
                    kj = qk[o + j, hid + n * d:hid + (n + 1) * d]
                    s = np.float32(0.0)
                    for f in range(d):
                        s += q[f] * kj[f]
                    s *= sc
                    e[i * cnt + j] = s
                    best = max(best, s)
                for j in range(cnt):
                    e[i * cnt + j] -= best
            exp_lanes(e[:c2], k_bits, scale)
            for i in range(cnt):
                tot = np.float32(0.0)
                for j in range(cnt):
                    tot += e[i * cnt + j]
                w = np.float32(1.0) / tot
                for j in range(cnt):
                    att[r, n, i, j] = e[i * cnt + j] * w
            g_rn = g[r, n]
            for j in range(cnt):
                b = np.float32(0.0)
                for i in range(cnt):
                    b += att[r, n, i, j]
                b *= inv
                h_j = h[o + j]
                for u in range(hid):
                    g_rn[u] += b * h_j[u]


@numba.njit(cache=True, fastmath=_FAST)
def _attend_backward(offsets, h, qk, heads, att, dsel, action, a_fold, dqk, dh):
    """Backward of ``_attend_forward`` for the loss gradient dsel (M,) on Q[r, action[r]]: the
    pooled sums' gradient is dsel[r] * a_fold[action[r]] (a_fold (A, heads, H), ``_dense``).
    Writes dqk (V, 2H) and dh (V, H) (the pool's part of h's gradient; the projection's part is
    added by the caller)."""
    mm = offsets.shape[0] - 1
    hid = h.shape[1]
    d = hid // heads
    sc = np.float32(d ** -0.5)
    k = att.shape[3]
    dbeta = np.empty(k, np.float32)
    ds = np.empty((k, k), np.float32)
    beta = np.empty(k, np.float32)
    dg = np.empty(hid, np.float32)
    for r in range(mm):
        o = offsets[r]
        cnt = offsets[r + 1] - o
        for t in range(o, o + cnt):
            for u in range(2 * hid):
                dqk[t, u] = 0.0
            for u in range(hid):
                dh[t, u] = 0.0
        if cnt == 0:
            continue
        inv = np.float32(1.0) / np.float32(cnt)
        a = action[r]
        for n in range(heads):
            af = a_fold[a, n]
            for u in range(hid):
                dg[u] = dsel[r] * af[u]
            for j in range(cnt):
                b = np.float32(0.0)
                s = np.float32(0.0)
                for i in range(cnt):
                    b += att[r, n, i, j]
                beta[j] = b * inv
                h_j = h[o + j]
                dh_j = dh[o + j]
                for u in range(hid):
                    s += dg[u] * h_j[u]
                dbeta[j] = s * inv  # = d loss / d att[i, j] for every query i
                for u in range(hid):
                    dh_j[u] += beta[j] * dg[u]
            for i in range(cnt):
                dot = np.float32(0.0)
                for j in range(cnt):
                    dot += att[r, n, i, j] * dbeta[j]
                for j in range(cnt):
                    ds[i, j] = att[r, n, i, j] * (dbeta[j] - dot) * sc
            # the d contiguous features innermost, so that they vectorise
            for i in range(cnt):
                dq = dqk[o + i, n * d:(n + 1) * d]
                for j in range(cnt):
                    w = ds[i, j]
                    kj = qk[o + j, hid + n * d:hid + (n + 1) * d]
                    for f in range(d):
                        dq[f] += w * kj[f]
            for j in range(cnt):
                dk = dqk[o + j, hid + n * d:hid + (n + 1) * d]
                for i in range(cnt):
                    w = ds[i, j]
                    qi = qk[o + i, n * d:(n + 1) * d]
                    for f in range(d):
                        dk[f] += w * qi[f]


@numba.njit(cache=True, fastmath=_FAST)
def _dense(g, any_, action, td_target, w_v, b_v, w_o, b_o, w_head, b_head,
           a_fold, dw_v, db_v, dw_o, db_o, dw_head, db_head, dsel):
    """Q-values of the chosen actions, the Huber TD loss (mean, beta 1) and the gradients of the
    value, output and head projections, from the pooled sums g (M, heads, H).

    The map from g to the Q-values is affine: Q[r] = b_head + any_[r] * c + sum_n a_fold[:, n] . g[r, n]
    with a_fold (A, heads, H) = head . out_proj . value projection of head n (written here), so
    every weight gradient is a product of W's with T = sum_r dsel[r] e_{action[r]} g[r] (A, heads, H).
    any_ (M,) is 1 where the robot senses anyone; w_v (heads, d, H), b_v (heads, d) the value
    projection; w_o (H, H), b_o (H,); w_head (A, H), b_head (A,). Writes the gradients dw_v,
    db_v, dw_o, db_o, dw_head, db_head (their weights' shapes) and dsel (M,) d loss / d Q[r, action[r]].
    Returns the loss."""
    mm, heads, hid = g.shape
    d = hid // heads
    n_act = w_head.shape[0]
    who = np.zeros((n_act, hid), np.float32)  # head . out_proj
    for a in range(n_act):
        for u in range(hid):
            wa = w_head[a, u]
            for kk in range(hid):
                who[a, kk] += wa * w_o[u, kk]
    c = np.zeros(n_act, np.float32)
    for a in range(n_act):
        for n in range(heads):
            for u in range(hid):
                a_fold[a, n, u] = 0.0
            for e in range(d):
                wv = who[a, n * d + e]
                c[a] += wv * b_v[n, e]
                for u in range(hid):
                    a_fold[a, n, u] += wv * w_v[n, e, u]
        for u in range(hid):
            c[a] += w_head[a, u] * b_o[u]
    loss = 0.0
    t = np.zeros((n_act, heads, hid), np.float32)
    s = np.zeros(n_act, np.float32)
    for a in range(n_act):
        db_head[a] = 0.0
    for r in range(mm):
        a = action[r]
        q = b_head[a] + any_[r] * c[a]
        for n in range(heads):
            for u in range(hid):
                q += a_fold[a, n, u] * g[r, n, u]
        diff = q - td_target[r]
        ad = abs(diff)
        loss += 0.5 * diff * diff if ad < 1.0 else ad - 0.5
        gr = np.float32(min(max(diff, -1.0), 1.0) / mm)
        dsel[r] = gr
        db_head[a] += gr
        s[a] += gr * any_[r]
        for n in range(heads):
            for u in range(hid):
                t[a, n, u] += gr * g[r, n, u]
    tv = np.zeros((n_act, hid), np.float32)  # dQ^T v: the value projection's output, weighted
    for a in range(n_act):
        for n in range(heads):
            for e in range(d):
                acc = s[a] * b_v[n, e]
                for u in range(hid):
                    acc += t[a, n, u] * w_v[n, e, u]
                tv[a, n * d + e] = acc
    for u in range(hid):
        db_o[u] = 0.0
        for a in range(n_act):
            db_o[u] += w_head[a, u] * s[a]
        for kk in range(hid):
            acc = np.float32(0.0)
            for a in range(n_act):
                acc += w_head[a, u] * tv[a, kk]
            dw_o[u, kk] = acc
    for a in range(n_act):
        for u in range(hid):
            acc = s[a] * b_o[u]
            for kk in range(hid):
                acc += tv[a, kk] * w_o[u, kk]
            dw_head[a, u] = acc
    for n in range(heads):
        for e in range(d):
            db_v[n, e] = 0.0
            for u in range(hid):
                dw_v[n, e, u] = 0.0
            for a in range(n_act):
                wv = who[a, n * d + e]
                db_v[n, e] += wv * s[a]
                for u in range(hid):
                    dw_v[n, e, u] += wv * t[a, n, u]
    return loss / mm


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().numpy()


class FusedUpdate:
    """Loss and gradients of one DQN update of ``net`` (see the module docstring); holds the
    gradient tensors it assigns to the parameters' ``.grad``, and numpy views of the parameters
    and of those gradients (valid as long as the parameters are updated in place, as the
    optimizer and ``load_state_dict`` do)."""

    def __init__(self, net: QNetwork, own_gemm: bool = False):
        self.net = net
        self.own_gemm = own_gemm
        hid, heads = net.hidden, net.heads
        d = hid // heads
        self.grads = {name: torch.zeros_like(p) for name, p in net.named_parameters()}
        self._pairs = [(p, self.grads[name]) for name, p in net.named_parameters()]
        bn = net.norm
        w_in, b_in = net.attn.in_proj_weight.detach(), net.attn.in_proj_bias.detach()
        self._w_qk, self._b_qk = w_in[:2 * hid], b_in[:2 * hid]
        self._embed = (_np(net.embed.weight), _np(net.embed.bias), _np(bn.weight), _np(bn.bias),
                       _np(bn.running_mean), _np(bn.running_var), float(bn.eps), float(bn.momentum))
        self._dense_w = (_np(w_in[2 * hid:]).reshape(heads, d, hid), _np(b_in[2 * hid:]).reshape(heads, d),
                         _np(net.attn.out_proj.weight), _np(net.attn.out_proj.bias), _np(net.head.weight),
                         _np(net.head.bias))
        g = {name: _np(t) for name, t in self.grads.items()}
        gw_in, gb_in = g["attn.in_proj_weight"], g["attn.in_proj_bias"]
        self._dense_g = (gw_in[2 * hid:].reshape(heads, d, hid), gb_in[2 * hid:].reshape(heads, d),
                         g["attn.out_proj.weight"], g["attn.out_proj.bias"], g["head.weight"], g["head.bias"])
        self._g_qk = self.grads["attn.in_proj_weight"][:2 * hid]
        self._g_bqk = self.grads["attn.in_proj_bias"][:2 * hid]
        self._embed_g = (g["embed.weight"], g["embed.bias"], g["norm.weight"], g["norm.bias"])
        self._gamma = _np(bn.weight)

    def loss_and_grads(self, batch: dict[str, torch.Tensor], next_q: np.ndarray) -> float:
        """The TD loss of ``batch`` (``ReplayBuffer.sample``) against the target Q-values next_q
        (B,) float32 of its next observations; sets every parameter's ``.grad`` (and updates the
        BatchNorm running statistics and dropout generator as the training forward would)."""
        net = self.net
        hid, heads = net.hidden, net.heads
        x = batch["obs"].numpy()
        m = batch["mask"].numpy()
        action = batch["action"].numpy()
        mm, k = m.shape
        offsets = np.empty(mm + 1, np.int64)
        x_p = np.empty((int(m.sum()), 3), np.float32)
        _offsets(m, offsets, x, x_p)
        v = len(x_p)
        td_target = (batch["reward"] + batch["discount"] * torch.from_numpy(next_q)).numpy()

        drop = net.drop
        p = float(drop.p)
        # the same dropout draws as SeededDropout on the (V, H) present tokens
        u = (torch.rand((v, hid), generator=drop.generator, dtype=torch.float32).numpy() if p > 0.0
             else np.empty((0, hid), np.float32))
        batch_stats = v >= 2
        xhat = np.empty((v, hid), np.float32)
        y = np.empty((v, hid), np.float32)
        h = np.empty((v, hid), np.float32)
        inv_std = np.empty(hid, np.float32)
        _embed_forward(x_p, *self._embed, batch_stats, u, p, xhat, y, h, inv_std)
        if batch_stats:
            net.norm.num_batches_tracked.add_(1)
        h_t = torch.from_numpy(h)
        if self.own_gemm:
            w_qk = _np(self._w_qk)  # (2H, H): its transpose is the (H, 2H) right factor
            qk = gemm(h, np.ascontiguousarray(w_qk.T), np.empty((v, 2 * hid), np.float32), bias=_np(self._b_qk))
        else:
            qk = torch.addmm(self._b_qk, h_t, self._w_qk.T).numpy()
        att = np.zeros((mm, heads, k, k), np.float32)
        g = np.empty((mm, heads, hid), np.float32)
        _attend_forward(offsets, h, qk, heads, att, g)

        any_ = (offsets[1:] > offsets[:-1]).astype(np.float32)
        a_fold = np.empty((net.head.out_features, heads, hid), np.float32)
        dsel = np.empty(mm, np.float32)
        loss = _dense(g, any_, action, td_target, *self._dense_w, a_fold, *self._dense_g, dsel)
        dqk = np.empty((v, 2 * hid), np.float32)
        dh = np.empty((v, hid), np.float32)
        _attend_backward(offsets, h, qk, heads, att, dsel, action, a_fold, dqk, dh)
        dqk_t = torch.from_numpy(dqk)
        if self.own_gemm:
            gemm(dqk, h, _np(self._g_qk), trans_a=True)
            gemm(dqk, w_qk, dh, accumulate=True)
        else:
            torch.mm(dqk_t.T, h_t, out=self._g_qk)
            torch.from_numpy(dh).addmm_(dqk_t, self._w_qk)
        torch.sum(dqk_t, dim=0, out=self._g_bqk)
        _embed_backward(x_p, dh, xhat, y, self._gamma, inv_std, batch_stats, u, p, *self._embed_g)
        for prm, grad in self._pairs:
            prm.grad = grad
        return float(loss)


class ClipAdam:
    """``clip_grad_norm_`` + ``Adam(fused=True).step()`` of ``opt`` without their per-call Python
    (grouping, hooks, state lookups): the same torch kernels on the same tensors in the same order
    (``_foreach_norm``, the stacked norm, ``_foreach_mul_`` by the clamped coefficient, then
    ``_fused_adam_``), so the result is bit-identical to theirs (tests/test_rl_update.py). The
    first call (no optimizer state yet) and any optimizer it does not cover (several parameter
    groups, amsgrad, weight decay, not fused, a torch without these kernels) take torch's own path."""

    def __init__(self, opt: torch.optim.Optimizer, max_norm: float):
        self.opt = opt
        self.max_norm = float(max_norm)
        self.params = [p for g in opt.param_groups for p in g["params"]]
        g = opt.param_groups[0]
        self.direct = (len(opt.param_groups) == 1 and isinstance(opt, torch.optim.Adam) and g.get("fused")
                       and not g["amsgrad"] and g["weight_decay"] == 0 and not g["maximize"]
                       and hasattr(torch, "_fused_adam_") and hasattr(torch, "_foreach_norm"))

    def clip(self) -> torch.Tensor:
        """Clip the gradients to ``max_norm`` in place; returns their norm before clipping."""
        grads = [p.grad for p in self.params]
        if not self.direct:
            return torch.nn.utils.clip_grad_norm_(self.params, self.max_norm)
        total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads, 2.0)), 2.0)
        torch._foreach_mul_(grads, torch.clamp(self.max_norm / (total + 1e-6), max=1.0))
        return total

    def step(self) -> None:
        state = self.opt.state
        if not self.direct or any(len(state[p]) == 0 for p in self.params):
            self.opt.step()
            return
        g = self.opt.param_groups[0]
        beta1, beta2 = g["betas"]
        sts = [state[p] for p in self.params]
        steps = [s["step"] for s in sts]
        torch._foreach_add_(steps, 1)
        torch._fused_adam_(self.params, [p.grad for p in self.params], [s["exp_avg"] for s in sts],
                           [s["exp_avg_sq"] for s in sts], [], steps, amsgrad=False, lr=g["lr"], beta1=beta1,
                           beta2=beta2, weight_decay=0.0, eps=g["eps"], maximize=False, grad_scale=None,
                           found_inf=None)
