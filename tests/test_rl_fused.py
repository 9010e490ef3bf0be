"""The fused inference path (rl/fused.py) is the Q-network: Q-values, greedy actions on recorded
rollout observations, 0-7 neighbours, masks, permutation invariance, precision selection."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from swarmwall.rl import fused  # noqa: E402
from swarmwall.rl.fused import FusedPolicy  # noqa: E402
from swarmwall.rl.policy import GreedyPolicy, load_network, make_policy  # noqa: E402

OBS = Path(__file__).resolve().parent / "fixtures" / "rl_observations.npz"
FP32 = ("fp32", "table")  # the fused precisions that are fp32 arithmetic throughout


@pytest.fixture(scope="module")
def net():
    return load_network(None)[0]


def network_q(net, tok, mask) -> np.ndarray:
    """Q-values of the network's own (unfolded) eval-mode forward, fp32."""
    with torch.inference_mode():
        return net.eval()(torch.from_numpy(tok), torch.from_numpy(mask)).numpy()


def random_obs(n: int, k: int = 7, seed: int = 0, garbage: bool = False):
    rng = np.random.default_rng(seed)
    tok = np.empty((n, k, 3), np.float32)
    tok[..., 0] = rng.uniform(0.0, 1.0, (n, k))
    tok[..., 1] = rng.uniform(-1.0, 1.0, (n, k))
    tok[..., 2] = rng.integers(0, 2, (n, k))
    mask = rng.random((n, k)) < rng.uniform(0.0, 1.0, (n, 1))  # every count 0..k, holes anywhere
    if garbage:
        tok[~mask] = rng.normal(0.0, 50.0, (int((~mask).sum()), 3))
    else:
        tok[~mask] = 0.0
    return tok, mask


@pytest.mark.parametrize("precision", FP32)
def test_q_values_match_the_network_for_0_to_7_neighbours(net, precision):
    tok, mask = random_obs(3000)
    counts = mask.sum(axis=1)
    assert set(np.unique(counts)) == set(range(8))
    ref = network_q(net, tok, mask)
    q = FusedPolicy(net, precision).q_values(tok, mask)
    assert q.dtype == np.float32 and q.shape == ref.shape
    np.testing.assert_allclose(q, ref, rtol=0, atol=1e-4)
    # nobody sensed: the head's bias exactly
    np.testing.assert_array_equal(q[counts == 0], np.broadcast_to(net.head.bias.detach().numpy(),
                                                                  q[counts == 0].shape))


def test_padded_slots_are_never_seen(net):
    tok, mask = random_obs(500, seed=1)
    noisy, _ = random_obs(500, seed=1, garbage=True)
    for prec in fused.FUSED_PRECISIONS:
        pol = FusedPolicy(net, prec)
        np.testing.assert_array_equal(pol.q_values(tok, mask), pol.q_values(noisy, mask))


@pytest.mark.parametrize("precision", FP32)
def test_permutation_invariance(net, precision):
    tok, mask = random_obs(500, seed=2)
    perm = np.random.default_rng(3).permutation(7)
    pol = FusedPolicy(net, precision)
    # up to float rounding: another token order is another summation order (Q-values reach ~50
    # here, where one fp32 ulp is 4e-6; on an AVX2-only CPU the difference reached 1.1e-5)
    np.testing.assert_allclose(pol.q_values(tok[:, perm], mask[:, perm]), pol.q_values(tok, mask), rtol=1e-6,
                               atol=1e-5)


def test_any_leading_shape_and_fewer_slots(net):
    tok, mask = random_obs(24, k=5, seed=4)
    pol = FusedPolicy(net, "fp32")
    act = pol(tok.reshape(2, 3, 4, 5, 3), mask.reshape(2, 3, 4, 5))
    assert act.shape == (2, 3, 4) and act.dtype == np.int8
    np.testing.assert_array_equal(act.reshape(-1), network_q(net, tok, mask).argmax(axis=1))
    assert pol(tok[:0], mask[:0]).shape == (0,)


@pytest.mark.parametrize("precision", FP32)
def test_more_slots_than_lanes_fall_back_to_the_torch_network(net, precision):
    tok, mask = random_obs(200, k=fused.LANES + 3, seed=5)
    np.testing.assert_allclose(FusedPolicy(net, precision).q_values(tok, mask), network_q(net, tok, mask),
                               rtol=0, atol=1e-4)


def test_recorded_rollout_observations_give_the_networks_actions(net):
    data = np.load(OBS)
    tok, mask = data["tokens"], data["mask"]
    assert len(tok) >= 10_000 and set(np.unique(data["case"])) == {1, 2, 3, 4, 5}
    ref = network_q(net, tok, mask)
    for precision in FP32:
        q = FusedPolicy(net, precision).q_values(tok, mask)
        np.testing.assert_allclose(q, ref, rtol=0, atol=1e-4)
        np.testing.assert_array_equal(q.argmax(axis=1), ref.argmax(axis=1))
    np.testing.assert_array_equal(GreedyPolicy(net)(tok, mask), ref.argmax(axis=1))
    # bfloat16 Q/K: >= 99.9% the same actions; the others are near-ties of the fp32 network
    b16 = FusedPolicy(net, "bf16")(tok, mask)
    differ = b16 != ref.argmax(axis=1)
    assert differ.mean() <= 1e-3
    top2 = np.sort(ref, axis=1)[:, -2:]
    gap = top2[:, 1] - top2[:, 0]
    assert np.all(gap[differ] < np.quantile(gap, 0.05))


def test_precision_selection(net):
    assert isinstance(make_policy(net, "fp32"), GreedyPolicy)
    auto = make_policy(net, "auto")
    assert isinstance(auto, FusedPolicy) and auto.backend == "fused"
    assert auto.precision == ("bf16" if fused.has_amx() else "table") == fused.default_precision()
    assert make_policy(net, "bf16").precision == "bf16"
    assert make_policy(net, "table").precision == "table"
    with pytest.raises(ValueError, match="precision"):
        make_policy(net, "fp16")


@pytest.mark.parametrize("precision", FP32)
def test_absent_key_lanes_never_poison_a_robot(net, precision):
    # a robot with many strongly-attended neighbours, then robots with fewer: the key lanes the
    # later robots do not use still hold the first robot's keys in the kernel's buffers
    tok, mask = random_obs(400, seed=6)
    tok[::2] *= 40.0  # large tokens -> large scores
    mask[::2] = True
    q = FusedPolicy(net, precision).q_values(tok, mask)  # "table": these tokens are off its grid
    assert np.isfinite(q).all()
    np.testing.assert_allclose(q[1::2], network_q(net, tok[1::2], mask[1::2]), rtol=0, atol=1e-4)


@pytest.mark.parametrize("precision", fused.FUSED_PRECISIONS)
def test_a_batch_gives_the_same_values_in_blocks_or_in_one(net, precision, monkeypatch):
    """The GEMM paths project and attend BLOCK_ROBOTS robots at a time; every robot's Q-values
    are those of the whole batch in one block, bit for bit, at block edges and with empty robots."""
    pol = FusedPolicy(net, precision)
    for n in (0, 1, fused.BLOCK_ROBOTS - 1, fused.BLOCK_ROBOTS, fused.BLOCK_ROBOTS + 1, 3 * fused.BLOCK_ROBOTS + 7):
        tok, mask = random_obs(n, seed=n)
        mask[: n // 3] = False  # robots that sense nobody, a whole block of them for the largest n
        blocked = pol.q_values(tok, mask)
        with monkeypatch.context() as mp:
            mp.setattr(fused, "BLOCK_ROBOTS", max(n, 1))
            assert np.array_equal(pol.q_values(tok, mask), blocked), n
