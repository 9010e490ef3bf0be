"""The Q-network of the RL-FSM hybrid (MODEL.md, "The RL-FSM hybrid controller").

Per neighbour token (d / range, AoA / pi, same bit): Linear(3, 128) -> BatchNorm -> ReLU ->
Dropout(0.2); then 4-head masked self-attention over the tokens (128 = 4 x 32), a masked mean over
the tokens, and Linear(128, 4) Q-values, one per mode.

The paper says the first layer maps "3n" inputs. Read literally (one Linear on the concatenation of
n tokens), it would depend on the neighbours' order and on n, which contradicts the paper's own
claims of a variable-size, permutation-invariant observation; so the layer is applied to each token
(its 3 features) with shared weights, and only attention and pooling mix tokens.

Padding: slots whose mask is False are never seen. BatchNorm's training statistics are computed over
the present tokens only (the padded ones are gathered out before the norm and scattered back as
zeros), attention masks them as keys, and the pool averages present tokens only. A robot that senses
nobody pools to the zero vector, so its Q-values are the head's bias: a learned "alone" preference,
never NaN.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from swarmwall.controllers.rl import N_ACTIONS  # the paper's four modes; rl_seek's net has 5 (n_actions)

TOKEN_DIM = 3


class SeededDropout(nn.Module):
    """Dropout drawing its masks from its own ``torch.Generator`` (``self.generator``, set by the
    trainer), so that training never touches torch's global RNG and a checkpoint can store the
    generator state to resume bit-identically. Without a generator it falls back to the global
    RNG, like nn.Dropout. Identity in eval mode."""

    def __init__(self, p: float):
        super().__init__()
        self.p = float(p)
        self.generator: torch.Generator | None = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0.0:
            return x
        keep = torch.rand(x.shape, generator=self.generator, dtype=x.dtype) >= self.p
        return x * keep * (1.0 / (1.0 - self.p))

    def extra_repr(self) -> str:
        return f"p={self.p}"


class QNetwork(nn.Module):
    """Q-values (..., 4) of observations tokens (..., K, 3) float32 with mask (..., K) bool."""

    def __init__(self, hidden: int = 128, heads: int = 4, dropout: float = 0.2, n_actions: int = N_ACTIONS):
        super().__init__()
        if hidden % heads:
            raise ValueError(f"hidden ({hidden}) must be a multiple of heads ({heads})")
        self.hidden = hidden
        self.heads = heads
        self.embed = nn.Linear(TOKEN_DIM, hidden)
        self.norm = nn.BatchNorm1d(hidden)
        self.drop = SeededDropout(dropout)
        self.attn = nn.MultiheadAttention(hidden, heads, batch_first=True)
        self.head = nn.Linear(hidden, n_actions)

    def _embed(self, x: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
        """Per-token Linear -> BatchNorm (present tokens only) -> ReLU -> Dropout; (M, K, H),
        padded tokens exactly zero."""
        h = self.embed(x)
        present = h[m]  # (V, H)
        if self.training and present.shape[0] < 2:
            # BatchNorm cannot estimate a variance from < 2 values: use the running statistics.
            normed = F.batch_norm(present, self.norm.running_mean, self.norm.running_var, self.norm.weight,
                                  self.norm.bias, False, 0.0, self.norm.eps)
        else:
            normed = self.norm(present)
        out = h.new_zeros(h.shape)
        out[m] = self.drop(F.relu(normed))
        return out

    def forward(self, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        x, m, lead = _flatten(tokens, mask)
        h = self._embed(x, m)
        return self._attend_pool_head(h, m).reshape(*lead, -1)

    def _attend_pool_head(self, h: torch.Tensor, m: torch.Tensor):
        """Attention, masked mean pool and head on embedded tokens h (M, K, H): Q-values (M, A).

        The pool is a weighted sum over queries of the attention output, and the value and output
        projections are affine, so both commute with it: pooled = W_o (W_v (sum_k beta_k h_k) + b_v)
        + b_o with beta_k = mean over present queries of the attention weight on key k. This is the
        same function as nn.MultiheadAttention followed by the pool (the textbook form in
        tests/test_rl_network.py; a test compares them) with the V and output projections done once
        per robot instead of once per token, which halves the cost of an update.
        """
        mm, k, hid = h.shape
        nh = self.heads
        d = hid // nh
        w_in = self.attn.in_proj_weight
        b_in = self.attn.in_proj_bias
        present = m.to(h.dtype)
        count = present.sum(dim=1, keepdim=True)
        any_ = (count > 0).to(h.dtype)  # (M, 1): 0 for a robot that senses nobody
        qk = F.linear(h, w_in[: 2 * hid], b_in[: 2 * hid])
        q, kk = qk.view(mm, k, 2, nh, d).permute(2, 0, 3, 1, 4)  # (M, nh, K, d) each
        scores = (q @ kk.transpose(-1, -2)) * (d ** -0.5)  # (M, nh, Kq, Kk)
        key_pad = ~m & (count > 0)  # alone rows attend over their zero padding (weights unused)
        scores = scores.masked_fill(key_pad[:, None, None, :], float("-inf"))
        # By hand: cheaper on CPU than torch.softmax over a last dimension of 7 (docs/benchmarks.md).
        e = (scores - scores.amax(dim=-1, keepdim=True)).exp()
        att = e / e.sum(dim=-1, keepdim=True)
        qw = present / count.clamp(min=1.0)  # (M, Kq): weight of each query in the mean pool
        beta = (att * qw[:, None, :, None]).sum(dim=2)  # (M, nh, Kk), sums to any_
        g = beta @ h  # (M, nh, H)
        w_v = w_in[2 * hid :].view(nh, d, hid)
        b_v = b_in[2 * hid :].view(nh, d)
        v = torch.einsum("mnh,ndh->mnd", g, w_v) + b_v * any_[:, :, None]
        pooled = F.linear(v.reshape(mm, hid), self.attn.out_proj.weight) + self.attn.out_proj.bias * any_
        return self.head(pooled)



def _flatten(tokens: torch.Tensor, mask: torch.Tensor):
    if tokens.shape[-1] != TOKEN_DIM or tokens.shape[:-1] != mask.shape:
        raise ValueError(f"tokens (..., K, {TOKEN_DIM}) and mask (..., K) expected, got "
                         f"{tuple(tokens.shape)} and {tuple(mask.shape)}")
    k = tokens.shape[-2]
    return tokens.reshape(-1, k, TOKEN_DIM), mask.reshape(-1, k).bool(), tokens.shape[:-2]


def build_network(rl_cfg) -> QNetwork:
    """The network of an ``RLConfig`` (hidden width, heads, dropout; one output per mode of the
    controller it drives, ``rl.controller``)."""
    from swarmwall.controllers import get_controller

    return QNetwork(hidden=rl_cfg.hidden, heads=rl_cfg.heads, dropout=rl_cfg.dropout,
                    n_actions=get_controller(rl_cfg.controller).n_modes)
