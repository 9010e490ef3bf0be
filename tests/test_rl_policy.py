"""The shipped policy and the policy loader: loads, reproduces its manifest, clear errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from swarmwall.config import validate  # noqa: E402
from swarmwall.rl.checkpoint import CheckpointError  # noqa: E402
from swarmwall.rl.policy import (  # noqa: E402
    GreedyPolicy,
    load_network,
    load_policy,
    shipped_policies,
    shipped_policy_path,
)
from swarmwall.rl.train import evaluate_controller, reproduction_check  # noqa: E402

MANIFEST = shipped_policy_path().parent / "manifest.json"


def manifest() -> dict:
    return json.loads(MANIFEST.read_text())


def test_shipped_policy_loads_with_its_manifest():
    pol = load_policy(None)
    net, meta = load_network(None)
    m = manifest()
    assert meta["steps"] == m["steps"] and m["command"] == "train"
    assert not pol.net.training
    assert {"config", "seed", "git_commit", "wall_time_s", "learning_curve", "final_eval", "check"} <= set(m)
    assert len(m["learning_curve"]) == m["steps"] // m["config"]["rl"]["episode_steps"]
    tok = np.zeros((2, 3, 7, 3), np.float32)
    mask = np.zeros((2, 3, 7), bool)
    mask[0, 0, :2] = True
    act = pol(tok, mask)
    assert act.shape == (2, 3) and set(np.unique(act)) <= {0, 1, 2, 3}


@pytest.mark.parametrize("name", sorted(shipped_policies()))
def test_every_shipped_policy_reproduces_its_recorded_check_exactly(name):
    # each manifest was recorded with the exact fp32 torch network, the path precision="fp32" selects
    path = shipped_policies()[name]
    m = json.loads((path.parent / "manifest.json").read_text())
    assert m["command"] == "train" and {"config", "seed", "git_commit", "wall_time_s", "learning_curve"} <= set(m)
    got = reproduction_check(validate(m["config"]), load_policy(name, precision="fp32"))
    want = m["check"]
    for key, value in want.items():
        assert got[key] == value, key


@pytest.mark.slow
def test_shipped_policy_reproduces_its_recorded_evaluation_of_case_1_exactly():
    m = manifest()
    cfg = validate(m["config"])
    cfg = cfg.replace(**{"rl.cases": [1]})
    got = evaluate_controller(cfg, "rl", load_policy(None, precision="fp32"))
    assert got["1"] == m["final_eval"]["rl"]["1"]


def test_folded_inference_is_the_network():
    net, _ = load_network(None)
    g = torch.Generator().manual_seed(0)
    tok = torch.rand(500, 7, 3, generator=g) * torch.tensor([1.0, 2.0, 1.0]) - torch.tensor([0.0, 1.0, 0.0])
    mask = torch.rand(500, 7, generator=g) < 0.7
    mask[:10] = False
    with torch.inference_mode():
        ref = net.eval()(tok, mask).numpy()  # the module's own forward
    fast = GreedyPolicy(net).q_values(tok.numpy(), mask.numpy())
    assert np.allclose(ref, fast, atol=1e-4)
    b16 = GreedyPolicy(net, "bf16").q_values(tok.numpy(), mask.numpy())
    assert (b16.argmax(1) == ref.argmax(1)).mean() >= 0.95


def test_policy_paths_and_errors(tmp_path):
    run_dir = shipped_policy_path().parent
    assert load_network(run_dir)[1]["steps"] == manifest()["steps"]
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_policy(tmp_path / "missing.pt")
    with pytest.raises(CheckpointError, match="neither"):
        load_policy(tmp_path)
    bad = tmp_path / "bad.pt"
    torch.save({"format": "swarmwall-dqn-policy", "version": 1, "net": {"x": torch.zeros(1)}, "hidden": 128,
                "heads": 4, "dropout": 0.2}, bad)
    with pytest.raises(CheckpointError, match="do not match"):
        load_policy(bad)


def test_simulator_imports_without_torch():
    code = ("import sys; import swarmwall, swarmwall.simulation, swarmwall.cli; swarmwall.cli.build_app(); "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).parent)


@pytest.mark.parametrize("command", [["train"], ["simulate", "--controller", "rl", "--steps", "2", "--reps", "1"]])
def test_missing_torch_is_one_line_error(tmp_path, command):
    code = ("import sys; sys.modules['torch'] = None; from swarmwall.cli import main; "
            f"sys.argv = ['swarmwall', *{command!r}, '--out', sys.argv[1]]; main()")
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "PyTorch" in r.stderr


def test_train_and_evaluate_commands_end_to_end(tmp_path):
    from typer.testing import CliRunner

    from swarmwall.cli import build_app

    app = build_app()
    runner = CliRunner()
    small = ["world.robots_a=6", "world.robots_b=6", "rl.episode_steps=50", "rl.buffer_size=500",
             "rl.learning_starts=50", "rl.batch_size=16", "rl.hidden=16", "rl.eval_every=100",
             "rl.eval_reps=1", "rl.eval_steps=20", "rl.cases=[3]", "rl.checkpoint_every=60"]
    args = ["train", "--out", str(tmp_path / "run"), "--steps", "120", "--stop-after", "70", "--quiet"]
    for s in small:
        args += ["--set", s]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    m = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert m["steps"] == 70 and not m["finished"]
    r = runner.invoke(app, ["train", "--resume", str(tmp_path / "run"), "--quiet"])
    assert r.exit_code == 0, r.output
    m = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert m["steps"] == 120 and m["finished"] and len(m["learning_curve"]) == 2
    assert [e["step"] for e in m["eval_curve"]] == [100, 120]
    assert (tmp_path / "run" / "learning_curve.png").stat().st_size > 0
    r = runner.invoke(app, ["train", "--out", str(tmp_path / "run")])
    assert r.exit_code == 2 and "--resume" in r.output

    r = runner.invoke(app, ["evaluate", "--policy", str(tmp_path / "run"), "--case", "3", "--reps", "2",
                            "--steps", "30", "--out", str(tmp_path / "ev"), "--set", "world.robots_a=6",
                            "--set", "world.robots_b=6"])
    assert r.exit_code == 0, r.output
    ev = json.loads((tmp_path / "ev" / "evaluate.json").read_text())
    stats = {(row["controller"], row["metric"], row["statistic"]) for row in ev["rows"]}
    assert ("rl", "mixing", "settling time (steps)") in stats and ("sm", "coverage A", "at step 100") not in stats
    for row in ev["rows"]:
        assert row["lo"] <= row["value"] + 1e-9 or "settling" in row["statistic"]
    assert (tmp_path / "ev" / "evaluate.csv").read_text().startswith("controller,metric,statistic")


def test_shipped_policies_by_name(tmp_path, monkeypatch):
    import shutil

    from swarmwall.rl import policy as P

    assert P.shipped_policies()["paper"] == shipped_policy_path()
    by_name, default = load_network("paper")[0], load_network(None)[0]
    for k, v in default.state_dict().items():
        assert torch.equal(by_name.state_dict()[k], v), k
    with pytest.raises(CheckpointError, match="shipped: paper"):
        load_policy("no-such-policy")
    # a variant in policies/NAME/ is found by its name
    root = tmp_path / "policies"
    (root / "variant").mkdir(parents=True)
    shutil.copy(shipped_policy_path(), root / "policy.pt")
    shutil.copy(shipped_policy_path(), root / "variant" / "policy.pt")
    monkeypatch.setattr(P, "_policies_dir", lambda: root)
    assert sorted(P.shipped_policies()) == ["paper", "variant"]
    assert P.resolve_path("variant") == root / "variant" / "policy.pt"
    pol = load_policy("variant", precision="fp32")
    assert pol(np.zeros((1, 7, 3), np.float32), np.zeros((1, 7), bool)).shape == (1,)
