"""The hand-written DQN update (rl.update = "simd" and "fused") equals torch autograd's, and the
acting policy that training refolds equals a freshly folded one."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from swarmwall.rl.fused import FusedPolicy  # noqa: E402
from swarmwall.rl.fused_update import FusedUpdate  # noqa: E402
from swarmwall.rl.network import QNetwork  # noqa: E402

OBS = Path(__file__).resolve().parent / "fixtures" / "rl_observations.npz"


def _batch(n: int, seed: int, alone: int = 0, present: int | None = None) -> dict:
    """A replay-like batch of recorded observations; ``alone`` robots sense nobody; with
    ``present`` only that many tokens of the whole batch are present."""
    d = np.load(OBS)
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(d["tokens"]), n, replace=False)
    mask = d["mask"][idx].copy()
    mask[:alone] = False
    if present is not None:
        keep = np.zeros(mask.size, bool)
        keep[np.flatnonzero(mask.reshape(-1))[:present]] = True
        mask = keep.reshape(mask.shape)
    return {"obs": torch.from_numpy(d["tokens"][idx].copy()), "mask": torch.from_numpy(mask),
            "action": torch.from_numpy(rng.integers(0, 4, n)),
            "reward": torch.from_numpy(rng.normal(0, 1, n).astype(np.float32)),
            "discount": torch.full((n,), 0.99)}


def _net(hidden: int, dropout: float, seed: int) -> QNetwork:
    torch.manual_seed(seed)
    net = QNetwork(hidden=hidden, heads=4, dropout=dropout)
    with torch.no_grad():  # away from the initialisation: non-trivial BatchNorm statistics
        net.norm.running_mean.normal_(0.0, 0.3)
        net.norm.running_var.uniform_(0.5, 2.0)
        net.norm.weight.normal_(1.0, 0.3)
        net.norm.bias.normal_(0.0, 0.3)
    net.drop.generator = torch.Generator().manual_seed(seed)
    return net


@pytest.mark.parametrize("own_gemm", [False, True])
@pytest.mark.parametrize(("hidden", "dropout", "alone", "present"),
                         [(128, 0.2, 3, None), (32, 0.0, 0, None), (32, 0.2, 0, 1), (36, 0.2, 0, None)])
def test_fused_loss_and_gradients_equal_autograd(hidden, dropout, alone, present, own_gemm):
    net = _net(hidden, dropout, seed=hidden)
    batch = _batch(64, seed=hidden, alone=alone, present=present)
    next_q = np.random.default_rng(1).normal(0, 1, 64).astype(np.float32)
    ref = copy.deepcopy(net).train()
    ref.drop.generator = torch.Generator()
    ref.drop.generator.set_state(net.drop.generator.get_state())
    td = batch["reward"] + batch["discount"] * torch.from_numpy(next_q)
    q = ref(batch["obs"], batch["mask"]).gather(1, batch["action"][:, None]).squeeze(1)
    loss = torch.nn.functional.smooth_l1_loss(q, td)
    loss.backward()

    got = FusedUpdate(net, own_gemm=own_gemm).loss_and_grads(batch, next_q)
    assert got == pytest.approx(float(loss.detach()), rel=1e-5)
    grads = dict(ref.named_parameters())
    for name, p in net.named_parameters():
        want = grads[name].grad
        # embed.bias's true gradient is 0 (BatchNorm removes it): compare against the weight's scale
        scale = float(grads["embed.weight" if name == "embed.bias" else name].grad.abs().max())
        assert float((p.grad - want).abs().max()) <= 1e-5 * scale + 1e-9, name
    for b in ("running_mean", "running_var"):
        assert torch.allclose(getattr(net.norm, b), getattr(ref.norm, b), rtol=1e-6, atol=1e-7), b
    assert int(net.norm.num_batches_tracked) == int(ref.norm.num_batches_tracked)
    assert torch.equal(net.drop.generator.get_state(), ref.drop.generator.get_state())  # same draws


@pytest.mark.parametrize("own_gemm", [False, True])
def test_refolded_acting_policy_equals_a_fresh_one(own_gemm):
    net = _net(32, 0.2, seed=3).eval()
    d = np.load(OBS)
    tok, mask = d["tokens"][:500], d["mask"][:500]
    acting = FusedPolicy(net, "fp32", own_gemm=own_gemm)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))
        net.norm.running_mean.add_(0.2)
    net.train()  # refold ignores the mode: the folded function is always the eval-mode one
    acting.refold()
    fresh = FusedPolicy(copy.deepcopy(net), "fp32", own_gemm=own_gemm)
    assert np.array_equal(acting.q_values(tok, mask), fresh.q_values(tok, mask))
    with torch.no_grad():
        want = net.eval()(torch.from_numpy(tok), torch.from_numpy(mask)).numpy()
    assert np.abs(acting.q_values(tok, mask) - want).max() <= 1e-4 * max(1.0, np.abs(want).max())


def test_a_checkpoint_from_before_rl_update_resumes_with_autograd_and_fp32_evaluations(tmp_path):
    import json

    from helpers import tiny_config
    from swarmwall.rl import checkpoint as ck
    from swarmwall.rl.run_dir import load_resume
    from swarmwall.rl.train import train

    cfg = tiny_config("rl.total_steps=3", "rl.learning_starts=1", "rl.batch_size=4", "rl.hidden=8",
                      "rl.eval_every=1000000", "rl.checkpoint_every=1000000", robots=4)
    train(cfg, tmp_path, final_eval=False)
    path = tmp_path / ck.CHECKPOINT_NAME
    data = ck.load(path, ck.CHECKPOINT_FORMAT)
    new = load_resume(tmp_path)[0].rl
    assert (new.update, new.eval_precision) == ("simd", "table")
    old = json.loads(data["config"])
    del old["rl"]["update"], old["rl"]["eval_precision"]
    data["config"] = json.dumps(old)
    ck.save(path, data)
    resumed = load_resume(tmp_path)[0].rl
    assert (resumed.update, resumed.eval_precision) == ("autograd", "fp32")


def test_direct_clip_and_adam_equal_torch_bitwise():
    from swarmwall.rl.fused_update import ClipAdam

    nets = [_net(32, 0.2, seed=5) for _ in range(2)]
    nets[1].load_state_dict(nets[0].state_dict())
    opts = [torch.optim.Adam(n.parameters(), lr=1e-3, fused=True) for n in nets]
    direct = ClipAdam(opts[1], 0.05)
    assert direct.direct
    gen = torch.Generator().manual_seed(0)
    for _ in range(4):  # the first step initialises the state through torch's own path
        for a, b in zip(nets[0].parameters(), nets[1].parameters(), strict=True):
            a.grad = torch.randn(a.shape, generator=gen)
            b.grad = a.grad.clone()
        norm = torch.nn.utils.clip_grad_norm_(nets[0].parameters(), 0.05)
        opts[0].step()
        assert torch.equal(direct.clip(), norm)
        direct.step()
    for a, b in zip(nets[0].parameters(), nets[1].parameters(), strict=True):
        assert torch.equal(a, b)
    for a, b in zip(opts[0].state.values(), opts[1].state.values(), strict=True):
        assert all(torch.equal(a[k], b[k]) for k in ("step", "exp_avg", "exp_avg_sq"))
