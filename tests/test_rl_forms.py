"""Every form of the Q-network is derived from the torch module's parameters: for a network of
another shape (hidden 32, 2 heads, 5 actions) each one computes the module's own forward, and the
hand-written update its autograd gradients (docs/rl.md, "One network, its fast forms")."""

from __future__ import annotations

import copy

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from swarmwall.rl import lanes  # noqa: E402
from swarmwall.rl.fused import FusedPolicy  # noqa: E402
from swarmwall.rl.fused_update import FusedUpdate  # noqa: E402
from swarmwall.rl.greedy import GreedyPolicy, _fold  # noqa: E402
from swarmwall.rl.network import QNetwork  # noqa: E402

N_ACT = 5


@pytest.fixture(scope="module")
def net() -> QNetwork:
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(11)
        net = QNetwork(hidden=32, heads=2, dropout=0.2, n_actions=N_ACT)
        with torch.no_grad():  # away from the initialisation: non-trivial BatchNorm and Q-values
            net.norm.running_mean.normal_(0.0, 0.3)
            net.norm.running_var.uniform_(0.5, 2.0)
            net.norm.weight.normal_(1.0, 0.3)
            net.head.bias.normal_(0.0, 1.0)
    return net.eval()


def observations(n: int, k: int, seed: int):
    rng = np.random.default_rng(seed)
    tok = np.zeros((n, k, 3), np.float32)
    tok[..., 0] = rng.uniform(0.0, 1.0, (n, k))
    tok[..., 1] = rng.uniform(-1.0, 1.0, (n, k))
    tok[..., 2] = rng.integers(0, 2, (n, k))
    mask = rng.random((n, k)) < rng.uniform(0.0, 1.0, (n, 1))
    mask[: k + 1] = np.arange(k)[None, :] < np.arange(k + 1)[:, None]  # every count 0..k
    tok[~mask] = 0.0
    return tok, mask


def module_q(net, tok, mask) -> np.ndarray:
    with torch.inference_mode():
        return net(torch.from_numpy(tok), torch.from_numpy(mask)).numpy()


@pytest.mark.parametrize("form", ["greedy_fp32", "fused_fp32", "fused_own_gemm", "table"])
def test_every_fp32_form_is_the_module(net, form):
    tok, mask = observations(400, 7, seed=1)
    ref = module_q(net, tok, mask)
    pol = {"greedy_fp32": lambda: GreedyPolicy(net), "fused_fp32": lambda: FusedPolicy(net, "fp32"),
           "fused_own_gemm": lambda: FusedPolicy(net, "fp32", own_gemm=True),
           "table": lambda: FusedPolicy(net, "table")}[form]()
    q = pol.q_values(tok, mask)
    assert q.shape == (400, N_ACT) and q.dtype == np.float32
    np.testing.assert_allclose(q, ref, rtol=0, atol=1e-5 * max(1.0, np.abs(ref).max()))
    np.testing.assert_array_equal(pol(tok, mask), ref.argmax(axis=1))


@pytest.mark.parametrize("form", ["greedy_bf16", "fused_bf16"])
def test_bf16_forms_are_the_module_to_bfloat16_rounding(net, form):
    tok, mask = observations(400, 7, seed=2)
    ref = module_q(net, tok, mask)
    pol = GreedyPolicy(net, "bf16") if form == "greedy_bf16" else FusedPolicy(net, "bf16")
    q = pol.q_values(tok, mask)
    assert q.shape == (400, N_ACT)
    # bfloat16 keeps 8 significant bits of the Q/K projection: errors of ~1% of the scores
    assert np.abs(q - ref).max() <= 0.05 * max(1.0, np.abs(ref).max())


@pytest.mark.parametrize("precision", ["fp32", "bf16", "table"])
def test_more_slots_than_lanes_are_the_folded_torch_form(net, precision):
    tok, mask = observations(100, lanes.LANES + 3, seed=3)
    want = GreedyPolicy(net, "bf16" if precision == "bf16" else "fp32").q_values(tok, mask)
    np.testing.assert_array_equal(FusedPolicy(net, precision).q_values(tok, mask), want)


def test_onnx_graph_is_the_module(net):
    pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime")
    from swarmwall.rl.export import build_model

    model = build_model(_fold(net, torch.float32), {})
    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    tok, mask = observations(300, 7, seed=4)
    q, action = sess.run(["q_values", "action"], {"tokens": tok, "mask": mask})
    ref = module_q(net, tok, mask)
    assert q.shape == (300, N_ACT)
    np.testing.assert_allclose(q, ref, rtol=0, atol=1e-5 * max(1.0, np.abs(ref).max()))
    np.testing.assert_array_equal(action, ref.argmax(axis=1))


@pytest.mark.parametrize("own_gemm", [False, True])
def test_hand_written_update_is_autograd_for_five_actions(net, own_gemm):
    tok, mask = observations(64, 7, seed=5)
    rng = np.random.default_rng(6)
    batch = {"obs": torch.from_numpy(tok), "mask": torch.from_numpy(mask),
             "action": torch.from_numpy(rng.integers(0, N_ACT, 64)),
             "reward": torch.from_numpy(rng.normal(0, 1, 64).astype(np.float32)), "discount": torch.full((64,), 0.99)}
    next_q = rng.normal(0, 1, 64).astype(np.float32)
    mine, ref = copy.deepcopy(net).train(), copy.deepcopy(net).train()
    mine.drop.generator, ref.drop.generator = torch.Generator().manual_seed(0), torch.Generator().manual_seed(0)
    q = ref(batch["obs"], batch["mask"]).gather(1, batch["action"][:, None]).squeeze(1)
    loss = torch.nn.functional.smooth_l1_loss(q, batch["reward"] + batch["discount"] * torch.from_numpy(next_q))
    loss.backward()
    got = FusedUpdate(mine, own_gemm=own_gemm).loss_and_grads(batch, next_q)
    assert got == pytest.approx(float(loss.detach()), rel=1e-5)
    want = dict(ref.named_parameters())
    for name, p in mine.named_parameters():
        scale = float(want["embed.weight" if name == "embed.bias" else name].grad.abs().max())
        assert float((p.grad - want[name].grad).abs().max()) <= 1e-5 * scale + 1e-9, name
