"""The greedy policy of a trained Q-network in torch (``GreedyPolicy``), folded for inference
(``_fold``, ``_folded_q``).

``_fold`` is the one derivation of the folded weights from the torch module's parameters (every
shape read from the module: token width, hidden width, heads, actions): ``GreedyPolicy`` runs them
in torch, ``fused.fold_arrays`` lays them out for the fused kernels and the table
(``rl.fused_table``), and ``rl.export`` writes them into the ONNX graph. Each form is checked
against the module's own forward (docs/rl.md, "One network, its fast forms")."""

from __future__ import annotations

import numpy as np

from swarmwall import runtime
from swarmwall.rl import require_torch

torch = require_torch()

from swarmwall.rl.network import QNetwork  # noqa: E402

# Observations per forward pass: bounds the (rows, heads, K, K) attention intermediates at a few
# tens of MB while keeping each matmul large enough to run at full speed.
CHUNK = 8192
PRECISIONS = ("fp32", "bf16")  # of GreedyPolicy
# Torch intra-op threads of a policy call: see swarmwall.runtime.
POLICY_THREADS = runtime.POLICY_THREADS


class GreedyPolicy:
    """argmax_a Q(obs, a) of a network in eval mode (BatchNorm running statistics, no dropout),
    through its folded form (``_fold``).

    Call with tokens (B, N, K, 3) float32 and mask (B, N, K) bool (any leading shape); returns int8
    actions of the leading shape. The eval-mode network is first folded into fewer operations: the
    BatchNorm into the token embedding, 1/sqrt(d) into the query projection, and the value, output
    and head projections (all affine after the pool) into one (heads x H -> A) map, so the only
    per-token work left is the embedding, the Q/K projection and the K x K attention weights. The
    folded form is the same function up to float rounding (tests compare its Q-values with the
    network's forward). Calls run with ``threads`` torch threads (default POLICY_THREADS = 1; None
    leaves torch's setting). ``precision="bf16"`` also runs the Q/K projection in bfloat16 (what
    ``FusedPolicy`` in bf16 falls back to for more than ``lanes.LANES`` neighbour slots);
    docs/benchmarks.md reports how often its actions agree with fp32.
    """

    backend = "torch"

    def __init__(self, net: QNetwork, precision: str = "fp32", threads: int | None = POLICY_THREADS):
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        self.net = net.eval()
        self.threads = threads  # None: leave torch's setting alone
        self.precision = precision
        self._folded = _fold(self.net, torch.bfloat16 if precision == "bf16" else torch.float32)

    @property
    def n_actions(self) -> int:
        """The modes it picks from: the network's outputs (``Session`` checks them against the controller's)."""
        return int(self.net.head.out_features)

    @torch.inference_mode()
    def q_values(self, tokens: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Q-values (..., A) float32, one per mode."""
        tok = torch.from_numpy(np.ascontiguousarray(tokens, np.float32))
        msk = torch.from_numpy(np.ascontiguousarray(mask, bool))
        lead = tok.shape[:-2]
        k = tok.shape[-2]
        tok = tok.reshape(-1, k, tok.shape[-1])
        msk = msk.reshape(-1, k)
        out = torch.empty(tok.shape[0], self._folded["b_head"].shape[0])
        for s in range(0, tok.shape[0], CHUNK):
            out[s:s + CHUNK] = _folded_q(self._folded, tok[s:s + CHUNK], msk[s:s + CHUNK])
        return out.reshape(*lead, -1).numpy()

    def __call__(self, tokens: np.ndarray, mask: np.ndarray) -> np.ndarray:
        with runtime.torch_threads(self.threads):
            return self.q_values(tokens, mask).argmax(axis=-1).astype(np.int8)


def _fold(net: QNetwork, qk_dtype: torch.dtype) -> dict:
    """The eval-mode network as a few matrices (see GreedyPolicy), the Q/K projections in
    ``qk_dtype``: w_e (T, H) and b_e (H,) the token embedding with BatchNorm folded in; per head n,
    w_q[n], w_k[n] (H, d) and b_q[n], b_k[n] (d,) its query (1/sqrt(d) folded in) and key
    projections; a[n] (H, A) its value, output and head projections; c (A,) their bias (paid when
    anyone is sensed); b_head (A,)."""
    with torch.no_grad():
        hid, nh = net.hidden, net.heads
        d = hid // nh
        bn = net.norm
        s = bn.weight / torch.sqrt(bn.running_var + bn.eps)
        w_e = (net.embed.weight * s[:, None]).T.contiguous()  # (3, H)
        b_e = (net.embed.bias - bn.running_mean) * s + bn.bias
        w_in, b_in = net.attn.in_proj_weight, net.attn.in_proj_bias
        scale = d ** -0.5
        # One (H, d) projection per head and role, so that each product is a contiguous (M, K, d)
        # tensor the batched matmuls take without a transposing copy.
        w_q = [(w_in[n * d:(n + 1) * d] * scale).T.contiguous().to(qk_dtype) for n in range(nh)]
        b_q = [(b_in[n * d:(n + 1) * d] * scale).to(qk_dtype) for n in range(nh)]
        w_k = [w_in[hid + n * d:hid + (n + 1) * d].T.contiguous().to(qk_dtype) for n in range(nh)]
        b_k = [b_in[hid + n * d:hid + (n + 1) * d].to(qk_dtype) for n in range(nh)]
        w_v = w_in[2 * hid:].view(nh, d, hid)
        b_v = b_in[2 * hid:]
        w_ho = net.head.weight @ net.attn.out_proj.weight  # (A, H): head after output projection
        a = torch.einsum("and,ndh->nha", w_ho.view(-1, nh, d), w_v)  # (nh, H, A)
        c = w_ho @ b_v + net.head.weight @ net.attn.out_proj.bias  # (A,), paid only if anyone is sensed
        return {"w_e": w_e, "b_e": b_e, "w_q": w_q, "b_q": b_q, "w_k": w_k, "b_k": b_k,
                "a": [a[n].contiguous() for n in range(nh)], "c": c, "b_head": net.head.bias.clone(),
                "heads": nh, "d": d, "hidden": hid, "dtype": qk_dtype}


def _folded_q(f: dict, x: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """Q-values (M, A) of tokens x (M, K, 3), mask m (M, K), from the folded matrices."""
    mm, k, _ = x.shape
    hid = f["hidden"]
    h = torch.addmm(f["b_e"], x.reshape(-1, f["w_e"].shape[0]), f["w_e"]).relu_().view(mm, k, hid)
    h.mul_(m[..., None])  # padded tokens: exactly zero
    hq = h.view(-1, hid).to(f["dtype"])
    count = m.sum(dim=1, keepdim=True).to(h.dtype)
    any_ = (count > 0).to(h.dtype)
    key_pad = (~m & (count > 0))[:, None, :]  # (M, 1, Kk)
    qw = (m.to(h.dtype) / count.clamp(min=1.0))[:, None, :]  # (M, 1, Kq): weight of each query in the pool
    q_out = any_ * f["c"] + f["b_head"]
    for n in range(f["heads"]):
        q = torch.addmm(f["b_q"][n], hq, f["w_q"][n]).view(mm, k, -1)
        kk = torch.addmm(f["b_k"][n], hq, f["w_k"][n]).view(mm, k, -1)
        scores = torch.bmm(q, kk.transpose(1, 2)).float()  # (M, Kq, Kk)
        scores.masked_fill_(key_pad, float("-inf"))
        e = (scores - scores.amax(dim=-1, keepdim=True)).exp_()
        att = e.div_(e.sum(dim=-1, keepdim=True))
        beta = torch.bmm(qw, att)  # (M, 1, Kk)
        g = torch.bmm(beta, h).view(mm, hid)  # (M, H)
        q_out = q_out + g @ f["a"][n]
    return q_out
