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


def _crafted_policy(tmp_path, **sensing) -> Path:
    """The shipped policy file with its stored config's sensing section changed."""
    import json

    from swarmwall.rl import checkpoint as ck
    from swarmwall.rl.policy import resolve_path

    data = ck.load(resolve_path(None), ck.POLICY_FORMAT)
    cfg = json.loads(data["config"])
    cfg["sensing"] = {**cfg.get("sensing", {}), **sensing}
    path = tmp_path / "crafted.pt"
    ck.save(path, {**data, "config": json.dumps(cfg)})
    return path


@pytest.mark.parametrize("sensing, match", [({"uwb_range": float("nan")}, "uwb_range"), ({"k": 3.5}, "k"),
                                            ({"k": 0}, "k"), ({"k": "three"}, "k"), ({"uwb_range": -1}, "uwb_range")])
def test_a_policy_files_stored_config_is_validated_before_export(tmp_path, sensing, match):
    """The robot reads k and the UWB range from the metadata: a crafted file's must not get there."""
    from swarmwall.errors import CheckpointError

    crafted = _crafted_policy(tmp_path, **sensing)
    with pytest.raises(CheckpointError, match=f"crafted.pt: its stored config is not valid: .*{match}"):
        ex.export(crafted, tmp_path / "p.onnx")
    assert not (tmp_path / "p.onnx").exists()
    res = CliRunner().invoke(build_app(), ["export", "--out", str(tmp_path / "p.onnx"), "--policy", str(crafted)])
    assert res.exit_code == 2 and res.output.count("\n") == 1 and "stored config is not valid" in res.output
    ok = _crafted_policy(tmp_path, uwb_range=4.5, k=5)  # valid values are what the metadata says
    meta = ex.export(ok, tmp_path / "ok.onnx")
    assert (meta["k"], meta["uwb_range"]) == ("5", "4.5")


def test_observations_the_model_cannot_take_are_one_line(model, tmp_path):
    for k in (0, 33):
        obs = tmp_path / f"k{k}.npz"
        np.savez(obs, tokens=np.zeros((4, k, 3), np.float32), mask=np.zeros((4, k), bool))
        with pytest.raises(ex.UserError, match=f"K = {k} neighbour slots"):
            ex.check(model, None, *np.load(obs).values())
        res = CliRunner().invoke(build_app(), ["export", "--out", str(tmp_path / "m.onnx"), "--check-obs", str(obs)])
        assert res.exit_code == 2 and res.output.splitlines()[-1].startswith("error: "), res.output
        assert "Traceback" not in res.output and f"K = {k}" in res.output
        assert not (tmp_path / "m.onnx").exists()  # refused before the model is written
    tokens = np.zeros((2, 7, 3), np.float32)
    tokens[1, 0, 0] = np.inf
    with pytest.raises(ex.UserError, match="non-finite"):
        ex.check(model, None, tokens, np.ones((2, 7), bool))


def test_the_check_runs_in_batches(model, monkeypatch):
    with np.load(FIXTURE) as data:
        tokens, mask = data["tokens"], data["mask"]
    whole = ex.check(model, None, tokens, mask)
    monkeypatch.setattr(ex, "CHECK_BATCH", 300)  # 2,000 observations in 7 calls
    assert ex.check(model, None, tokens, mask) == whole
