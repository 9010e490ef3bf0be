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
