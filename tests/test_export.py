"""``swarmwall export``: the ONNX model of the shipped policy against torch, on recorded rollout
observations (tests/fixtures/record_policy_observations.py) and on every neighbour count."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("onnx", reason="onnx is not installed (the onnx extra)")
pytest.importorskip("onnxruntime", reason="onnxruntime is not installed (the onnx extra)")

from typer.testing import CliRunner  # noqa: E402

from swarmwall.cli import build_app  # noqa: E402
from swarmwall.rl import export as ex  # noqa: E402
from swarmwall.rl.greedy import _fold  # noqa: E402
from swarmwall.rl.policy import load_network, load_policy  # noqa: E402

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "policy_observations.npz"


@pytest.fixture(scope="module")
def model(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("onnx") / "policy.onnx"
    ex.export(None, path)
    return path


def test_onnx_equals_torch_on_recorded_rollout_observations(model):
    with np.load(FIXTURE) as data:
        tokens, mask = data["tokens"], data["mask"]
    result = ex.check(model, None, tokens, mask)
    assert result.n == 2000 and result.neighbour_counts == tuple(range(8))
    assert result.action_mismatches == 0
    assert result.max_scaled_diff <= ex.TOLERANCE and result.ok
    assert result.max_abs_diff < 1e-4  # float32 rounding, for Q-values up to ~100


def test_neighbour_count_is_the_mask_and_metadata(model):
    import onnx

    sess = ex.session(model)
    rng = np.random.default_rng(3)
    net, _ = load_network(None)
    b_head = net.head.bias.detach().numpy()
    for count in range(8):
        tok = np.zeros((1, 7, 3), np.float32)
        tok[0, :count] = rng.uniform([0, -1, 0], [1, 1, 1], (count, 3))
        tok[0, :count, 2] = tok[0, :count, 2].round()  # the same-swarm bit
        mask = np.arange(7)[None] < count
        q, act = sess.run(None, {"tokens": tok, "mask": mask})
        junk = tok.copy()
        junk[0, count:] = rng.normal(size=(7 - count, 3))  # absent slots hold anything: never seen
        longer = np.concatenate([tok, rng.normal(size=(1, 5, 3)).astype(np.float32)], axis=1)  # k = 12
        q_junk, _ = sess.run(None, {"tokens": junk, "mask": mask})
        q_long, _ = sess.run(None, {"tokens": longer, "mask": np.pad(mask, ((0, 0), (0, 5)))})
        np.testing.assert_array_equal(q_junk, q)
        np.testing.assert_allclose(q_long, q, rtol=0, atol=1e-5 * max(1.0, np.abs(q).max()))
        q_torch = load_policy(None, precision="fp32").q_values(tok, mask)
        np.testing.assert_allclose(q, q_torch, rtol=0, atol=1e-5 * max(1.0, np.abs(q_torch).max()))
        assert act[0] == q_torch.argmax()
        if count == 0:  # a robot alone: the head's bias, the learned "alone" preference
            np.testing.assert_allclose(q[0], b_head, rtol=0, atol=1e-6)
    props = {p.key: p.value for p in onnx.load(model).metadata_props}
    assert props["opset"] == str(ex.OPSET) and props["format"] == ex.FORMAT
    assert props["k"] == "7" and float(props["uwb_range"]) == 3.0 and props["modes"].split(",")[2] == "standstill"
    assert onnx.load(model).opset_import[0].version == ex.OPSET


def test_folded_graph_has_the_folded_networks_weights():
    net, _ = load_network(None)
    import torch

    proto = ex.build_model(_fold(net, torch.float32), {})
    init = {t.name for t in proto.graph.initializer}
    assert {"w_embed", "b_embed", "w_query0", "w_key3", "a_head3", "c_any", "b_head"} <= init
    assert not any(node.op_type in ("BatchNormalization", "Dropout") for node in proto.graph.node)


def test_export_command(tmp_path):
    runner = CliRunner()
    out = tmp_path / "p.onnx"
    res = runner.invoke(build_app(), ["export", "--out", str(out), "--check-obs", str(FIXTURE)])
    assert res.exit_code == 0, res.output
    assert f"ONNX opset {ex.OPSET}" in res.output and "0 greedy actions differ" in res.output
    assert out.stat().st_size > 10_000
    res = runner.invoke(build_app(), ["export", "--out", str(tmp_path / "q.onnx"), "--check-steps", "5"])
    assert res.exit_code == 0, res.output  # fresh rollouts of the policy as the check
    assert "rollouts of cases 1, 3, 5 (5 steps)" in res.output
    for bad in (["--out", str(tmp_path)], ["--out", str(out), "--policy", str(tmp_path / "none.pt")],
                ["--out", str(out), "--check-obs", str(tmp_path / "p.onnx")], ["--out", str(out), "--check-steps", "0"],
                ["--out", str(out), "--check-steps", str(10**12)]):
        res = runner.invoke(build_app(), ["export", *bad])
        assert res.exit_code == 2 and res.output.count("\n") == 1 and res.output.startswith("error: "), res.output
