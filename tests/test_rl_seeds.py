"""Multi-seed training (rl/seeds.py, ``swarmwall train --seeds``): one resumable run per seed; an
interrupted seed, continued by rerunning the command, ends equal to an uninterrupted run."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from typer.testing import CliRunner  # noqa: E402

from swarmwall.cli import build_app  # noqa: E402
from swarmwall.rl import checkpoint as ck  # noqa: E402
from swarmwall.rl.seeds import SeedsError, parse_seeds, seed_runs  # noqa: E402

TINY = ["world.robots_a=6", "world.robots_b=6", "rl.episode_steps=40", "rl.buffer_size=500",
        "rl.learning_starts=30", "rl.batch_size=16", "rl.hidden=16", "rl.target_every=25", "rl.eps_steps=50",
        "rl.eval_every=1000000", "rl.checkpoint_every=1000000"]


def train(*args: str):
    sets = [x for s in TINY for x in ("--set", s)]
    return CliRunner().invoke(build_app(), ["train", *args, "--steps", "90", *sets])


def test_parse_seeds():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("3, 0-1,7") == [3, 0, 1, 7]
    for bad in ("", "4-2", "a", "1,1", "-1"):
        with pytest.raises(SeedsError):
            parse_seeds(bad)


def test_two_seeds_one_interrupted_and_resumed_equal_uninterrupted_runs(tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    r = train("--seeds", "0-1", "--out", str(full))
    assert r.exit_code == 0, r.output
    # seed 0 stops (checkpointed) after 50 steps, mid-episode; rerunning the command for seeds 0-1
    # continues seed 0 from its checkpoint and trains seed 1 from scratch
    r = train("--seeds", "0", "--out", str(part), "--stop-after", "50")
    assert r.exit_code == 0, r.output
    assert ck.load(part / "seed-0" / ck.CHECKPOINT_NAME, ck.CHECKPOINT_FORMAT)["counters"]["step"] == 50
    r = train("--seeds", "0-1", "--out", str(part))
    assert r.exit_code == 0, r.output
    assert sorted(seed_runs(full)) == sorted(seed_runs(part)) == [0, 1]
    nets = {}
    for s in (0, 1):
        a = ck.load(full / f"seed-{s}" / ck.CHECKPOINT_NAME, ck.CHECKPOINT_FORMAT)
        b = ck.load(part / f"seed-{s}" / ck.CHECKPOINT_NAME, ck.CHECKPOINT_FORMAT)
        assert a["counters"]["step"] == b["counters"]["step"] == 90
        for name in ("net", "target"):
            for k, v in a[name].items():
                assert torch.equal(v, b[name][k]), (s, name, k)
        for k in ("obs", "action", "reward", "discount"):
            assert torch.equal(a["replay"][k], b["replay"][k]), (s, k)
        assert a["curve"] == b["curve"]
        assert (full / f"seed-{s}" / "manifest.json").is_file()
        nets[s] = a["net"]
    # the seeds are different runs
    assert any(not torch.equal(v, nets[1][k]) for k, v in nets[0].items() if v.is_floating_point())


def test_rerun_with_other_arguments_is_refused(tmp_path):
    r = train("--seeds", "0", "--out", str(tmp_path), "--stop-after", "0")
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(build_app(), ["train", "--seeds", "0", "--out", str(tmp_path), "--steps", "90"])
    assert r.exit_code == 2 and "other arguments" in r.output
    r = CliRunner().invoke(build_app(), ["train", "--seeds", "0", "--seed", "3", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "--seeds" in r.output


def test_evaluate_a_multi_seed_directory_on_fixed_replications(tmp_path):
    import json
    import shutil

    import numpy as np

    from swarmwall.config import load_config
    from swarmwall.experiments.seed_eval import evaluate_seeds
    from swarmwall.rl.checkpoint import save
    from swarmwall.rl.policy import load_policy, shipped_policy_path
    from swarmwall.rl.train import init_network, policy_payload
    from swarmwall.simulation import run

    (tmp_path / "seed-0").mkdir()
    shutil.copy(shipped_policy_path(), tmp_path / "seed-0" / ck.POLICY_NAME)
    other = load_config(None, ["run.seed=9"])
    (tmp_path / "seed-1").mkdir()
    save(tmp_path / "seed-1" / ck.POLICY_NAME, policy_payload(other, init_network(other), 0))
    cfg = load_config(None, ["run.reps=2", "run.steps=30", "run.seed=4", 'controller.precision="fp32"'])
    res = evaluate_seeds(cfg, tmp_path, [1, 3], reps_boot=200)
    assert res["seeds"] == [0, 1] and res["cases"] == [1, 3]
    # every seed on the same replications: each score is that seed's own rollout of reps 0..1
    for i, s in enumerate(res["seeds"]):
        pol = load_policy(tmp_path / f"seed-{s}", precision="fp32")
        for j, case in enumerate(res["cases"]):
            roll = run(cfg.replace(**{"run.case": case, "controller.name": "rl"}), policy=pol)
            assert list(roll.reps) == [0, 1]
            assert res["rl"]["mixing"][i][j] == float(roll.metric("mixing")[:, 1:].mean())
    sm = run(cfg.replace(**{"run.case": 3, "controller.name": "sm"}))
    assert res["sm"]["mixing"][1] == float(sm.metric("mixing")[:, 1:].mean())
    assert res["rl"]["coverage"][0] != res["rl"]["coverage"][1]  # two different policies
    for m in ("mixing", "coverage"):
        a = res["aggregate"][m]
        assert a["runs"] == 2 and a["tasks"] == 2
        assert a["iqm_ci"][0] <= a["iqm"] <= a["iqm_ci"][1]
        assert 0.0 <= a["probability_of_improvement"] <= 1.0
    r = CliRunner().invoke(build_app(), ["evaluate", "--policy", str(tmp_path), "--cases", "1", "--reps", "2",
                                         "--steps", "20", "--out", str(tmp_path / "ev")])
    assert r.exit_code == 0, r.output
    stored = json.loads((tmp_path / "ev" / "evaluate_seeds.json").read_text())
    assert stored["seeds"] == [0, 1] and np.isfinite(stored["aggregate"]["mixing"]["iqm"])
    assert "P(RL < SM)" in r.output
