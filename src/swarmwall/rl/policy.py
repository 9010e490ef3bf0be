"""Greedy policies from trained Q-networks, for ``simulate --controller rl`` and evaluation.

``load_policy(None)`` loads the policy shipped in ``swarmwall/policies/``; a path may name a policy
file, a training checkpoint, or a run directory holding either. Its ``precision`` picks the
arithmetic: "fp32" is this module's ``GreedyPolicy``, the exact fp32 torch network (folded) that the
recorded results were made with; "bf16", "table" and "auto" (the default: bf16 where the CPU has
AMX, the fp32 table elsewhere) are ``rl.fused.FusedPolicy``. Both kinds carry ``precision`` and ``backend`` ("torch" or
"fused") for the manifests.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from swarmwall import runtime
from swarmwall.config import RLConfig
from swarmwall.rl import require_torch

torch = require_torch()  # the entry point of `simulate --controller rl`: a one-line error without torch

from swarmwall.rl.checkpoint import (  # noqa: E402
    CHECKPOINT_FORMAT,
    CHECKPOINT_NAME,
    POLICY_FORMAT,
    POLICY_NAME,
    CheckpointError,
    load,
    stored_config,
)
from swarmwall.rl.network import QNetwork  # noqa: E402

# Observations per forward pass: bounds the (rows, heads, K, K) attention intermediates at a few
# tens of MB while keeping each matmul large enough to run at full speed.
CHUNK = 8192
PRECISIONS = ("fp32", "bf16")  # of GreedyPolicy
LOAD_PRECISIONS = ("auto", "fp32", "bf16", "table")  # of load_policy / controller.precision
# Torch intra-op threads of a policy call: see swarmwall.runtime.
POLICY_THREADS = runtime.POLICY_THREADS


class GreedyPolicy:
    """argmax_a Q(obs, a) of a network in eval mode (BatchNorm running statistics, no dropout).

    Call with tokens (B, N, K, 3) float32 and mask (B, N, K) bool (any leading shape); returns int8
    actions of the leading shape. ``fold=False`` runs the network's own forward (what training acts
    with); ``fold=True`` (inference) first folds the eval-mode network into fewer operations: the
    BatchNorm into the token embedding, 1/sqrt(d) into the query projection, and the value, output
    and head projections (all affine after the pool) into one (heads x 128 -> 4) map, so the only
    per-token work left is the embedding, the Q/K projection and the 7 x 7 attention weights. The
    folded form is the same function up to float rounding (a test compares Q-values). Calls run
    with ``threads`` torch threads (default POLICY_THREADS = 1; None leaves torch's setting).
    ``precision="bf16"`` also runs the Q/K projection in bfloat16; docs/benchmarks.md reports how
    often its actions agree with fp32.
    """

    backend = "torch"

    def __init__(self, net: QNetwork, precision: str = "fp32", fold: bool = True,
                 threads: int | None = POLICY_THREADS):
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        self.net = net.eval()
        self.threads = threads  # None: leave torch's setting alone
        self.precision = precision
        self.fold = fold
        self._qk_dtype = torch.bfloat16 if precision == "bf16" else None
        if fold:
            self._folded = _fold(self.net, self._qk_dtype or torch.float32)

    @torch.inference_mode()
    def q_values(self, tokens: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Q-values (..., 4) float32."""
        tok = torch.from_numpy(np.ascontiguousarray(tokens, np.float32))
        msk = torch.from_numpy(np.ascontiguousarray(mask, bool))
        lead = tok.shape[:-2]
        k = tok.shape[-2]
        tok = tok.reshape(-1, k, 3)
        msk = msk.reshape(-1, k)
        out = torch.empty(tok.shape[0], self.net.head.out_features)
        for s in range(0, tok.shape[0], CHUNK):
            x, m = tok[s:s + CHUNK], msk[s:s + CHUNK]
            if self.fold:
                out[s:s + CHUNK] = _folded_q(self._folded, x, m)
            else:
                h = self.net._embed(x, m)
                out[s:s + CHUNK] = self.net._attend_pool_head(h, m, self._qk_dtype)
        return out.reshape(*lead, -1).numpy()

    def __call__(self, tokens: np.ndarray, mask: np.ndarray) -> np.ndarray:
        with runtime.torch_threads(self.threads):
            return self.q_values(tokens, mask).argmax(axis=-1).astype(np.int8)


def _fold(net: QNetwork, qk_dtype: torch.dtype) -> dict:
    """The eval-mode network as a few matrices (see GreedyPolicy)."""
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
    h = torch.addmm(f["b_e"], x.reshape(-1, 3), f["w_e"]).relu_().view(mm, k, hid)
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


def network_from_payload(data: dict, source: str) -> QNetwork:
    """The Q-network of a loaded policy file or checkpoint. Its shape is validated like a config's
    (``rl.hidden``, ``rl.heads``, ``rl.dropout``) before anything is allocated, so a plausible but
    wrong payload (heads = 0, hidden = 10**9) is refused with one line."""
    try:
        shape = {k: data[k] for k in ("hidden", "heads", "dropout")}
    except KeyError as err:
        raise CheckpointError(f"{source}: no {err.args[0]!r} entry (damaged or foreign file)") from None
    try:
        rl = RLConfig(**{k: v.item() if isinstance(v, torch.Tensor) and v.numel() == 1 else v
                         for k, v in shape.items()})
    except ValidationError as err:
        e = err.errors()[0]
        where = ".".join(str(x) for x in e["loc"]) or "network shape"
        raise CheckpointError(f"{source}: implausible network shape: {where}: "
                              f"{e['msg'].removeprefix('Value error, ')}") from None
    try:
        net = QNetwork(hidden=rl.hidden, heads=rl.heads, dropout=rl.dropout)
        net.load_state_dict(data["net"])
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as err:
        raise CheckpointError(f"{source}: network weights do not match the Q-network "
                              f"({type(err).__name__}: {str(err).splitlines()[0][:120]})") from None
    return net.eval()


# The shipped policy that ``path=None`` means: the paper config, seed 0 (the files at the top of
# swarmwall/policies/). Other shipped policies live in swarmwall/policies/NAME/ (policy.pt and its
# manifest.json) and are selected by NAME.
DEFAULT_SHIPPED = "paper"


def _policies_dir() -> Path:
    return Path(str(resources.files("swarmwall") / "policies"))


def shipped_policies() -> dict[str, Path]:
    """The shipped policies by name: their policy files (``DEFAULT_SHIPPED`` plus every
    subdirectory of swarmwall/policies/ holding a policy file)."""
    root = _policies_dir()
    out = {DEFAULT_SHIPPED: root / POLICY_NAME}
    if root.is_dir():
        out.update({d.name: d / POLICY_NAME for d in sorted(root.iterdir()) if (d / POLICY_NAME).is_file()})
    return out


def shipped_policy_path(name: str = DEFAULT_SHIPPED) -> Path:
    return shipped_policies()[name]


def resolve_path(path: str | Path | None) -> Path:
    """The policy or checkpoint file of ``path``: None (the default shipped policy), the NAME of a
    shipped policy, a file, or a run directory holding policy.pt or checkpoint.pt."""
    shipped = shipped_policies()
    if path is None or (isinstance(path, str) and path in shipped and not Path(path).exists()):
        p = shipped[DEFAULT_SHIPPED if path is None else path]
        if not p.is_file():
            raise CheckpointError(f"no shipped policy {path or DEFAULT_SHIPPED!r} in this installation ({p}); "
                                  "pass --policy PATH")
        return p
    p = Path(path)
    if not p.exists() and isinstance(path, str) and "/" not in path and not path.endswith(".pt"):
        raise CheckpointError(f"no shipped policy or file {path!r} (shipped: {', '.join(shipped)})")
    if p.is_dir():
        for name in (POLICY_NAME, CHECKPOINT_NAME):
            if (p / name).is_file():
                return p / name
        raise CheckpointError(f"{p} holds neither {POLICY_NAME} nor {CHECKPOINT_NAME}")
    return p


def load_network(path: str | Path | None) -> tuple[QNetwork, dict]:
    """The network of a policy file / checkpoint / run directory (None: shipped) and its metadata
    (everything in the file but the weights)."""
    p = resolve_path(path)
    data = load(p, (POLICY_FORMAT, CHECKPOINT_FORMAT))
    meta = {k: v for k, v in data.items() if k in ("format", "version", "hidden", "heads", "dropout", "steps")}
    if "config" in data:
        meta["config"] = stored_config(data, p)
    return network_from_payload(data, str(p)), meta


def make_policy(net: QNetwork, precision: str = "auto"):
    """The greedy policy of ``net`` in one of LOAD_PRECISIONS (see the module docstring)."""
    if precision not in LOAD_PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(LOAD_PRECISIONS)}, got {precision!r}")
    if precision == "fp32":
        return GreedyPolicy(net)
    from swarmwall.rl.fused import FusedPolicy, default_precision

    return FusedPolicy(net, default_precision() if precision == "auto" else precision)


def is_loaded_policy(policy) -> bool:
    """Whether ``policy`` is one that ``load_policy`` makes (not an injected callable)."""
    from swarmwall.rl.fused import FusedPolicy

    return isinstance(policy, GreedyPolicy | FusedPolicy)


def load_policy(path: str | Path | None = None, precision: str = "auto"):
    """The greedy policy of ``path`` (None: the shipped one) in ``precision`` (LOAD_PRECISIONS)."""
    net, _ = load_network(path)
    return make_policy(net, precision)


def policy_for(cfg, policy=None):
    """The policy ``cfg``'s controller needs: ``policy`` if given, else ``cfg.controller.policy``
    (None: the shipped one) in ``cfg.controller.precision``; None for controllers that take no policy."""
    from swarmwall.controllers import get_controller

    if not get_controller(cfg.controller.name).needs_policy:
        return None
    return policy if policy is not None else load_policy(cfg.controller.policy, cfg.controller.precision)
