"""Multi-seed training (train --seeds): one resumable run per seed, equal to uninterrupted runs."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")

from helpers import TINY_RL, same_run, tiny_rl  # noqa: E402
from swarmwall.errors import UserError  # noqa: E402
from swarmwall.experiments.seed_runs import parse_seeds, seed_dirs, train_seeds  # noqa: E402
from swarmwall.rl import checkpoint as ck  # noqa: E402


def test_parse_seeds():
    assert parse_seeds("0-4") == (0, 1, 2, 3, 4)
    assert parse_seeds("0,2,5") == (0, 2, 5)
    assert parse_seeds("5, 0-2,2") == (0, 1, 2, 5)
    for bad in ("", "a", "3-1", "1-", "-1"):
        with pytest.raises(UserError):
            parse_seeds(bad)


def test_seeds_train_resume_and_equal_uninterrupted_runs(tmp_path):
    cfg = tiny_rl()
    # uninterrupted, both seeds at once in a pool of two processes
    full = train_seeds(cfg, (0, 1), tmp_path / "a", jobs=2)
    assert [r["finished"] for r in full] == [True, True]
    # seed 1 interrupted mid-episode, then the same command for both seeds resumes it, starts seed 0
    part = train_seeds(cfg, (1,), tmp_path / "b", jobs=1, stop_after=137)
    assert part[0]["steps"] == 137 and not part[0]["finished"]
    m = json.loads((tmp_path / "b" / "seed-1" / "manifest.json").read_text())
    assert m["steps"] == 137 and m["seed"] == 1 and not m["finished"]
    done = train_seeds(cfg, (0, 1), tmp_path / "b", jobs=1)
    assert [(r["seed"], r["status"], r["steps"]) for r in done] == [(0, "new", 260), (1, "partial", 260)]
    for s in (0, 1):
        same_run(tmp_path / "a" / f"seed-{s}", tmp_path / "b" / f"seed-{s}")
    # the seeds differ from each other, and rerunning skips finished seeds
    c0, c1 = (ck.load(tmp_path / "a" / f"seed-{s}" / ck.CHECKPOINT_NAME, ck.CHECKPOINT_FORMAT) for s in (0, 1))
    assert any(not torch.equal(v, c1["net"][k]) for k, v in c0["net"].items() if v.is_floating_point())
    again = train_seeds(cfg, (0, 1), tmp_path / "b", jobs=1)
    assert [r["status"] for r in again] == ["finished", "finished"]
    assert sorted(seed_dirs(tmp_path / "b")) == [0, 1]
    m = json.loads((tmp_path / "b" / "seed-0" / "manifest.json").read_text())
    assert m["seed"] == 0 and m["config"]["run"]["seed"] == 0 and m["finished"] and m["wall_time_s"] > 0
    assert m["git_commit"] and len(m["learning_curve"]) == 2
    # a finished run kept without its checkpoint (a published policy and manifest) is not retrained
    (tmp_path / "b" / "seed-1" / ck.CHECKPOINT_NAME).unlink()
    kept = (tmp_path / "b" / "seed-1" / "policy.pt").read_bytes()
    assert [r["status"] for r in train_seeds(cfg, (1,), tmp_path / "b", jobs=1)] == ["finished"]
    assert (tmp_path / "b" / "seed-1" / "policy.pt").read_bytes() == kept
    # another config in the same directory is refused before anything trains
    with pytest.raises(UserError, match="another config"):
        train_seeds(tiny_rl("rl.lr=0.01"), (0, 1), tmp_path / "b", jobs=1)


def test_train_seeds_command(tmp_path):
    from typer.testing import CliRunner

    from swarmwall.cli import build_app

    runner = CliRunner()
    args = ["train", "--seeds", "3,4", "--out", str(tmp_path / "r"), "--jobs", "1", "--stop-after", "60",
            "--steps", "120"]
    for s in TINY_RL[:-1]:
        args += ["--set", s]
    r = runner.invoke(build_app(), args)
    assert r.exit_code == 0, r.output
    assert "seed 3: stopped at step 60" in r.output and "seed 4: stopped at step 60" in r.output
    # the seeds' progress together, as a plain line when stdout is not a terminal
    assert "train --seeds (2 seeds): 120/240 (50%)" in r.output, r.output
    r = runner.invoke(build_app(), [a for a in args if a not in ("--stop-after", "60")])
    assert r.exit_code == 0, r.output
    assert "seed 4: finished at step 120" in r.output
    assert "train --seeds (2 seeds): 240/240 (100%)" in r.output, r.output
    for bad, msg in ((["--seed", "1"], "drop --resume/--seed"), (["--executor", "slurm"], "local or ray")):
        r = runner.invoke(build_app(), args + bad)
        assert r.exit_code == 2 and msg in r.output, r.output


def test_a_run_being_extended_never_shows_its_old_finished_manifest(tmp_path):
    """While a finished run is continued to a longer budget, its checkpoints rewrite policy.pt: the
    manifest of the shorter run must not stay next to them saying "finished"."""
    from swarmwall.rl.run_dir import load_resume, train_run

    out = tmp_path / "run"
    out.mkdir()
    short = train_run(tiny_rl("rl.total_steps=120"), out, stop_after=None)
    assert short["finished"] and short["steps"] == 120
    cfg, ckpt = load_resume(out, 260)
    seen = []

    def look(pr) -> None:
        seen.append(json.loads((out / "manifest.json").read_text()))

    done = train_run(cfg, out, resume=ckpt, on_progress=look)
    assert seen and all(not m["finished"] and m["in_progress"] and m["steps"] == 120 and m["total_steps"] == 260
                        for m in seen)
    assert seen[0]["command"] == "train" and seen[0]["config"]["rl"]["total_steps"] == 260
    m = json.loads((out / "manifest.json").read_text())
    assert done["finished"] and m["finished"] and m["steps"] == 260 and "in_progress" not in m


def test_a_directory_in_training_is_refused(tmp_path):
    """Two trainers on one directory would overwrite each other's checkpoints: the second stops at once."""
    from typer.testing import CliRunner

    from swarmwall.cli import build_app
    from swarmwall.experiments.seed_runs import seed_dir
    from swarmwall.io import LOCK_NAME, dir_lock

    cfg = tiny_rl()
    with dir_lock(seed_dir(tmp_path / "r", 1), "training"):
        with pytest.raises(UserError, match=r"seed-1 is in use: another process \(pid \d+\) is training there"):
            train_seeds(cfg, (0, 1), tmp_path / "r", jobs=1)
        assert not (seed_dir(tmp_path / "r", 0) / ck.CHECKPOINT_NAME).exists()  # nothing trained
        with dir_lock(tmp_path / "one", "training"):
            r = CliRunner().invoke(build_app(), ["train", "--out", str(tmp_path / "one"), *sum(
                (["--set", s] for s in TINY_RL), [])])
            assert r.exit_code == 2 and "is in use" in r.output, r.output
    # a lock file left behind (its holder gone) is no one's output: the directory counts as empty
    assert [p.name for p in (tmp_path / "one").iterdir()] == [LOCK_NAME]
    r = CliRunner().invoke(build_app(), ["train", "--out", str(tmp_path / "one"), "--stop-after", "20", *sum(
        (["--set", s] for s in TINY_RL), [])])
    assert r.exit_code == 0, r.output
    assert [r["status"] for r in train_seeds(cfg, (1,), tmp_path / "r", jobs=1, stop_after=20)] == ["new"]


def test_logged_step_reads_the_last_complete_step_line(tmp_path):
    from swarmwall.experiments.seed_runs import LOG_NAME, logged_step

    assert logged_step(tmp_path) == 0  # no log yet
    log = tmp_path / LOG_NAME
    log.write_text("x" * 10_000 + "\nstep 5000/20000 eps 0.5 loss 1.0\neval at step 5000: ...\n"
                   "step 10000/20000 eps 0.1 loss 0.9\nstep 150")  # the last line still being written
    assert logged_step(tmp_path) == 10000
    log.write_text("step 60/120 stopped\n")
    assert logged_step(tmp_path) == 60
