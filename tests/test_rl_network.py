"""The Q-network: shapes, masks, permutation invariance, eval mode, the fast forward."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from swarmwall.rl.network import QNetwork  # noqa: E402
from swarmwall.rl.policy import GreedyPolicy  # noqa: E402


def make_net(seed: int = 0, **kw) -> QNetwork:
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return QNetwork(**kw)


def batch(m: int = 40, k: int = 7, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    tok = torch.rand(m, k, 3, generator=g) * torch.tensor([1.0, 2.0, 1.0]) - torch.tensor([0.0, 1.0, 0.0])
    tok[..., 2] = (tok[..., 2] > 0.5).float()
    n = torch.randint(0, k + 1, (m,), generator=g)
    n[:k + 1] = torch.arange(k + 1)  # every count 0..7 present
    mask = torch.arange(k)[None, :] < n[:, None]
    return tok * mask[..., None], mask


def test_shapes_and_layers_match_the_model():
    net = make_net().eval()
    tok, mask = batch()
    assert net(tok, mask).shape == (40, 4)
    assert net(tok.reshape(4, 10, 7, 3), mask.reshape(4, 10, 7)).shape == (4, 10, 4)
    assert net.embed.in_features == 3 and net.embed.out_features == 128
    assert net.attn.num_heads == 4 and net.attn.head_dim == 32
    assert net.head.in_features == 128 and net.head.out_features == 4
    assert net.drop.p == 0.2


def test_zero_to_seven_neighbours_finite_and_alone_is_the_bias():
    net = make_net().eval()
    tok, mask = batch()
    with torch.no_grad():
        q = net(tok, mask)
    assert torch.isfinite(q).all()
    alone = ~mask.any(dim=1)
    assert alone.any()
    assert torch.allclose(q[alone], net.head.bias.expand(int(alone.sum()), 4))


@pytest.mark.parametrize("training", [False, True])
def test_absent_neighbours_change_nothing(training):
    net = make_net()
    net.train(training)
    net.drop.p = 0.0  # dropout draws differ per call; the masking is what is tested in train mode
    tok, mask = batch()
    junk = tok + (~mask)[..., None] * torch.randn(tok.shape, generator=torch.Generator().manual_seed(5)) * 9
    with torch.no_grad():
        a = net(tok, mask)
        b = net(junk, mask)
    assert torch.allclose(a, b, atol=1e-6)
    if training:  # BatchNorm's batch statistics come from the present tokens only: two updates
        h = net.embed(tok)[mask]  # with momentum 0.1 from 0 give 0.19 * their mean
        assert torch.allclose(net.norm.running_mean, 0.19 * h.mean(0), atol=1e-5)


def test_permutation_invariance():
    net = make_net().eval()
    tok, mask = batch()
    g = torch.Generator().manual_seed(3)
    perm = torch.stack([torch.randperm(7, generator=g) for _ in range(tok.shape[0])])
    tok_p = torch.gather(tok, 1, perm[..., None].expand(-1, -1, 3))
    mask_p = torch.gather(mask, 1, perm)
    with torch.no_grad():
        assert torch.allclose(net(tok, mask), net(tok_p, mask_p), atol=1e-5)


def textbook_forward(net, tokens, mask):
    """The textbook form of the network (nn.MultiheadAttention on every token, then the masked
    mean), to check the fused ``forward`` against."""
    k = tokens.shape[-2]
    x, m = tokens.reshape(-1, k, 3), mask.reshape(-1, k).bool()
    h = net._embed(x, m)
    alone = ~m.any(dim=1)
    # A row with no key at all would give NaN softmax weights; let such rows attend over their
    # (zero) padding instead: their output is discarded by the pool below anyway.
    key_pad = ~m & ~alone[:, None]
    a, _ = net.attn(h, h, h, key_padding_mask=key_pad, need_weights=False)
    w = m.to(a.dtype)
    pooled = (a * w[..., None]).sum(dim=1) / w.sum(dim=1, keepdim=True).clamp(min=1.0)
    return net.head(pooled).reshape(*tokens.shape[:-2], -1)


def test_fast_forward_equals_textbook_attention():
    net = make_net().eval()
    tok, mask = batch(200)
    with torch.no_grad():
        assert torch.allclose(net(tok, mask), textbook_forward(net, tok, mask), atol=1e-5)


def test_eval_mode_is_deterministic_and_train_mode_is_not():
    net = make_net()
    tok, mask = batch()
    net.train()
    with torch.no_grad():
        net(tok, mask)  # move the running statistics off their initial values
        assert not torch.equal(net(tok, mask), net(tok, mask))  # dropout
    net.eval()
    with torch.no_grad():
        a = net(tok, mask)
        assert torch.equal(a, net(tok, mask))
        # eval uses the running statistics, so a row's Q-values do not depend on the batch
        assert torch.allclose(net(tok[:3], mask[:3]), a[:3], atol=1e-6)


def test_greedy_policy_numpy_interface():
    net = make_net()
    pol = GreedyPolicy(net)
    assert not net.training
    tok, mask = batch()
    act = pol(tok.numpy().reshape(2, 20, 7, 3), mask.numpy().reshape(2, 20, 7))
    assert act.shape == (2, 20) and act.dtype == np.int8
    with torch.no_grad():
        assert np.array_equal(act.reshape(-1), net(tok, mask).argmax(1).numpy())
