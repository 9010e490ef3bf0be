"""``train --seeds`` and ``evaluate`` on hostile input: bounded seed ranges and replication ids, the
single-run directory checks, damaged seed manifests, training memory in the budget, and no worker
process that outlives a killed command."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

torch = pytest.importorskip("torch")

from typer.testing import CliRunner  # noqa: E402

from helpers import TINY_RL, TINY_ROBOTS, tiny_rl  # noqa: E402
from swarmwall import budget  # noqa: E402
from swarmwall.cli import build_app  # noqa: E402
from swarmwall.config import ConfigError, load_config  # noqa: E402
from swarmwall.errors import ExperimentError, UserError  # noqa: E402
from swarmwall.experiments.seed_runs import (  # noqa: E402
    MAX_SEED,
    MAX_SEEDS,
    STOP_GRACE_S,
    parse_seeds,
    seed_dir,
    seed_status,
)
from swarmwall.rl import checkpoint as ck  # noqa: E402

SETS = [f"world.robots_a={TINY_ROBOTS}", f"world.robots_b={TINY_ROBOTS}", *TINY_RL[:-1]]


def _cli(*args: str):
    return CliRunner().invoke(build_app(), list(args))


def _one_line_error(res, *needles: str) -> None:
    assert res.exit_code == 2, res.output
    assert res.output.count("\n") <= 2 and res.output.splitlines()[-1].startswith("error: "), res.output
    assert "Traceback" not in res.output
    for n in needles:
        assert n in res.output, res.output


def test_seed_ranges_are_bounded_without_listing_them():
    t0 = time.perf_counter()
    for text, count in (("0-1000000000", "1,000,000,001"), ("0-99999999999", "100,000,000,000"),
                        ("0-100000", "100,001"), ("0-999,500-1499", "1,500"), (f"0-{MAX_SEED}", f"{MAX_SEED + 1:,}")):
        with pytest.raises(UserError, match=f"names {count} seeds, over the limit of {MAX_SEEDS:,}"):
            parse_seeds(text)
    assert time.perf_counter() - t0 < 1.0  # counted from the ranges, never listed
    assert len(parse_seeds(f"0-600,300-{MAX_SEEDS - 1}")) == MAX_SEEDS  # overlaps count once
    assert parse_seeds(f"{MAX_SEED}") == (MAX_SEED,)
    for bad, match in ((f"{MAX_SEED + 1}", "past the largest master seed"), ("9" * 5000, "expects seeds"),
                       (f"0-{'9' * 30}", "expects seeds")):
        with pytest.raises(UserError, match=match):
            parse_seeds(bad)


def test_train_seeds_writes_only_where_train_may(tmp_path):
    sets = sum((["--set", s] for s in SETS), [])
    (tmp_path / "rep").mkdir()
    (tmp_path / "rep" / "manifest.json").write_text('{"command": "reproduce"}')
    (tmp_path / "sim").mkdir()
    (tmp_path / "sim" / "manifest.json").write_text('{"command": "simulate"}')
    (tmp_path / "user").mkdir()
    (tmp_path / "user" / "notes.txt").write_text("mine")
    (tmp_path / "user2" / "seed-0").mkdir(parents=True)
    (tmp_path / "user2" / "seed-0" / "notes.txt").write_text("mine")
    for d, force, msg in (("rep", False, "never writes there"), ("rep", True, "never writes there"),
                          ("sim", False, "use --force"), ("user", False, "use --force"),
                          ("user2", False, "use --force")):
        res = _cli("train", "--seeds", "0-1", "--out", str(tmp_path / d), "--jobs", "1", *sets,
                   *(["--force"] if force else []))
        _one_line_error(res, msg)
        assert not (tmp_path / d / "seed-1").exists()
    assert (tmp_path / "user" / "notes.txt").read_text() == "mine"


MANIFESTS = [
    ("garbage", "not JSON"), ("[]", "not a JSON object"), ("{}", "config: Field required"),
    (None, "finished: Field required"), ({"finished": "yes"}, "finished: Input should be a valid boolean"),
    ({"steps": -1}, "steps: Input should be greater than or equal to 0"),
    ({"steps": 10**6}, "past total_steps"),
    ({"finished": True, "wall_time_s": float("nan")}, "wall_time_s: Input should be a finite number"),
    ({"finished": True, "wall_time_s": -1.0}, "wall_time_s: Input should be greater than or equal to 0"),
    ({"config": {"world": {"dt": -1}}}, "its config is not valid"),
    ({"config": "x"}, "config: Input should be a valid dictionary"),
]


@pytest.mark.parametrize("content, match", MANIFESTS)
def test_a_damaged_seed_manifest_is_one_line_naming_it(tmp_path, content, match):
    cfg = tiny_rl()
    d = seed_dir(tmp_path / "r", 0)
    d.mkdir(parents=True)
    (d / ck.CHECKPOINT_NAME).write_bytes(b"")  # never read: the manifest is read first
    if isinstance(content, str):
        text = content
    else:  # a manifest of the right run, one field changed (None: "finished" left out)
        m = {"command": "train", "config": cfg.replace(**{"run.seed": 0}).to_dict(), "steps": 100,
             "total_steps": cfg.rl.total_steps, "finished": False, **(content or {})}
        if content is None:
            del m["finished"]
        text = json.dumps(m)
    (d / "manifest.json").write_text(text)
    with pytest.raises(ExperimentError, match=match) as err:
        seed_status(cfg.replace(**{"run.seed": 0}), d)
    assert str(d / "manifest.json") in str(err.value)
    res = _cli("train", "--seeds", "0", "--out", str(tmp_path / "r"), "--jobs", "1",
               *sum((["--set", s] for s in TINY_RL), []))
    _one_line_error(res, str(d / "manifest.json"), match)


def test_replication_ids_are_bounded():
    for start, reps in ((2**63 - 1, 2), (999_999, 2), (-1, 2)):
        res = _cli("evaluate", "--rep-start", str(start), "--reps", str(reps), "--steps", "5")
        _one_line_error(res, "must lie in 0 .. 999,999")
    from swarmwall.experiments.seed_eval import evaluate_seeds

    for ids in ([-1], [10**6], []):
        with pytest.raises(ConfigError, match="replication ids"):
            evaluate_seeds(tiny_rl(), {}, (1,), ids)


def test_a_training_update_and_parallel_seeds_are_in_the_memory_budget(monkeypatch, tmp_path):
    monkeypatch.setenv(budget.MEMORY_ENV, "50")
    big = ["rl.hidden=4096", "rl.batch_size=65536", "sensing.k=32"]
    with pytest.raises(ConfigError, match=r"training run would hold about \d+ GB in memory, over the limit of 50 GB"):
        budget.check_training(load_config(None, big))
    with pytest.raises(ConfigError, match="over the limit"):  # acting over 4096 worlds of 60 robots
        budget.check_training(load_config(None, ["rl.num_envs=4096", "rl.hidden=4096"]))
    small = load_config(None, ["rl.buffer_size=10000000"])  # about 4 GB
    budget.check_training(small)
    with pytest.raises(ConfigError, match=r"40 training runs \(40 at once\) would hold about"):
        budget.check_training(small, runs=40, parallel=40)
    budget.check_training(small, runs=40, parallel=1)
    for args in (["--out", str(tmp_path / "one")], ["--seeds", "0-3", "--out", str(tmp_path / "many")]):
        res = _cli("train", *args, *sum((["--set", s] for s in big), []))
        _one_line_error(res, "would hold about", "GB in memory")
    assert not list(tmp_path.iterdir())  # refused before any directory was made


def test_an_evaluations_policy_is_in_the_memory_budget(monkeypatch):
    """100,000 replications of 60 robots hold about 10 GB of worlds, and the policy's pass over their
    6 million observations ten times that."""
    monkeypatch.setenv(budget.MEMORY_ENV, "50")
    res = _cli("evaluate", "--reps", "100000", "--steps", "1")
    _one_line_error(res, "this evaluation (RL and SM) would hold about 1", "GB in memory")


# --- no orphans ---------------------------------------------------------------------------------------

def _alive_in_session(sid: int) -> list[int]:
    """Live processes of session ``sid`` (a psutil-free scan of /proc; zombies are dead)."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        state, _ppid, _pgrp, session = stat[stat.rindex(")") + 2:].split()[:4]
        if int(session) == sid and state not in "ZX":
            out.append(int(entry))
    return out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="scans /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT], ids=["KILL", "TERM", "INT"])
def test_no_process_of_train_seeds_outlives_it(tmp_path, sig):
    """The parent alone gets the signal (as from `kill PID` or a job scheduler): its workers and the
    multiprocessing resource tracker must be gone within seconds, their checkpoints resumable."""
    root = tmp_path / "r"
    cmd = [sys.executable, "-c", "from swarmwall.cli import main; main()", "train", "--seeds", "0-1", "--jobs", "2",
           "--out", str(root), "--steps", "1000000"]
    for s in (*SETS, "rl.checkpoint_every=50"):
        cmd += ["--set", s]
    # a session of its own: every process it starts stays in it, whichever process group it joins
    err = tmp_path / "stderr"
    with open(err, "wb") as f:
        parent = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=f, start_new_session=True)
    dirs = [seed_dir(root, s) for s in (0, 1)]
    try:
        deadline = time.monotonic() + 600  # two fresh interpreters import torch and numba (or compile) first
        while not all((d / ck.CHECKPOINT_NAME).is_file() for d in dirs):
            assert parent.poll() is None and time.monotonic() < deadline, err.read_text()
            time.sleep(0.2)
        assert len(_alive_in_session(parent.pid)) >= 4  # parent, two workers, the resource tracker
        os.kill(parent.pid, sig)
        t0 = time.monotonic()
        rc = parent.wait(30)
        # a worker stops within about 2 s; one that cannot (starved of CPU by a loaded machine) is
        # killed STOP_GRACE_S after the signal, its last checkpoint kept
        while (left := _alive_in_session(parent.pid)) and time.monotonic() < t0 + STOP_GRACE_S + 5:
            time.sleep(0.1)
        took = time.monotonic() - t0
        assert not left, f"still running {took:.1f} s after the parent got signal {sig}: {left}"
        if sig != signal.SIGKILL:
            assert rc == 130 and "interrupted; completed work is kept" in err.read_text(), err.read_text()
    finally:
        for pid in _alive_in_session(parent.pid):
            os.kill(pid, signal.SIGKILL)
        if parent.poll() is None:
            parent.kill()
    from swarmwall.experiments.seed_runs import train_seeds

    steps = []
    for d in dirs:  # each seed stopped checkpointed: it resumes from its checkpoint
        steps.append(ck.load(d / ck.CHECKPOINT_NAME, ck.CHECKPOINT_FORMAT)["counters"]["step"])
        m = json.loads((d / "manifest.json").read_text())
        assert not m["finished"] and m["steps"] <= steps[-1] and 0 < steps[-1] < 1_000_000
    again = train_seeds(tiny_rl("rl.checkpoint_every=50", "rl.total_steps=1000000"), (0,), root, jobs=1,
                        stop_after=10)
    assert [(r["status"], r["steps"]) for r in again] == [("partial", steps[0] + 10)]
