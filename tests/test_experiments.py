"""The reproduce pipeline: plan, chunked runner, resume after a real kill, refusal of a changed
config, full/unwritable output directories."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from helpers import standin_policy, tiny_config
from swarmwall.cli import build_app
from swarmwall.config import load_config
from swarmwall.errors import UserError
from swarmwall.experiments import runner as runner_mod
from swarmwall.experiments.chunks import simulate_chunk
from swarmwall.experiments.executors import LocalExecutor
from swarmwall.experiments.plan import Chunk, ExperimentError, Plan, build_plan, sweep_sizes
from swarmwall.experiments.results import read_cell
from swarmwall.experiments.runner import Runner


def tiny_plan(controllers=("sm", "crw"), cases=(1, 3), reps=4, steps=30, sweep=None, chunk_reps=2,
              extra=()) -> Plan:
    base = tiny_config(*extra)
    return build_plan(base, controllers=controllers, cases=cases, n_reps=reps, steps=steps, sweep=sweep,
                      chunk_reps=chunk_reps)


def tables(out: Path) -> dict[str, object]:
    """Every chunk file's table, by path relative to ``out``."""
    return {str(p.relative_to(out)): pq.read_table(p) for p in sorted((out / "cells").rglob("*.parquet"))}


def assert_same_results(a: Path, b: Path) -> None:
    ta, tb = tables(a), tables(b)
    assert ta.keys() == tb.keys() and ta
    for k in ta:
        assert ta[k].equals(tb[k]), k


def cli(args: list[str]):
    return CliRunner().invoke(build_app(), args)


def test_paper_plan_has_the_papers_cells():
    plan = build_plan(load_config(None), sweep=sweep_sizes(10))
    grid = [c for c in plan.cells if c.kind == "grid"]
    sweep = [c for c in plan.cells if c.kind == "sweep"]
    assert len(grid) == 5 * 2 * 2 + 5
    assert {(c.controller, c.timer_s) for c in grid if c.controller != "crw"} == {
        ("sm", 0.0), ("sm", 3.0), ("rl", 0.0), ("rl", 3.0)}
    assert all(c.reps == 100 and c.steps == 5000 and c.robots_a == c.robots_b == 30 for c in grid)
    assert len(sweep) == 2 * 10 * 10
    assert {c.robots_a for c in sweep} == set(range(10, 101, 10))
    assert all(c.case == 1 and c.reps == 2 for c in sweep)
    assert len({c.id for c in plan.cells}) == len(plan.cells)
    # chunks tile every cell's replications exactly once
    for c in plan.cells[:3] + plan.cells[-2:]:
        reps = np.concatenate([ch.rep_ids for ch in plan.chunks(c)])
        assert np.array_equal(reps, np.arange(c.reps))
    assert sweep_sizes(30) == (10, 40, 70, 100)


def test_cell_config_overrides_only_its_fields():
    base = load_config(None, ["sensing.r_enc=0.8"])
    plan = build_plan(base, controllers=("sm",), cases=(4,), timers=(0.0,), n_reps=7, steps=11)
    cfg = plan.cells[0].config(base)
    assert (cfg.controller.name, cfg.controller.timer_s, cfg.run.case, cfg.run.reps, cfg.run.steps) == (
        "sm", 0.0, 4, 7, 11)
    assert cfg.sensing.r_enc == 0.8


def test_chunks_reassemble_the_uncut_cell():
    """A cell cut into chunks gives exactly the rows of the cell run in one piece (any chunking)."""
    plan = tiny_plan(controllers=("rl",), cases=(3,), reps=5, steps=25, chunk_reps=2)
    cell = plan.cells[0]
    whole = simulate_chunk(plan, Chunk(cell, 0, 5), standin_policy).table
    parts = [simulate_chunk(plan, ch, standin_policy).table for ch in plan.chunks(cell)]
    import pyarrow as pa

    assert pa.concat_tables(parts).equals(whole)
    snap = simulate_chunk(plan, plan.chunks(cell)[0], standin_policy).snapshot
    assert list(snap["steps"]) == [0, 1, 25]
    # step 0 of the snapshot is the stored initial layout; the last frame is where the rows end
    assert snap["positions"].shape == (3, 12, 2)


def test_rl_cells_without_a_policy_fail_clearly(tmp_path):
    plan = tiny_plan(controllers=("rl",), cases=(1,))

    def missing(cfg):
        raise ExperimentError("the RL cells need the trained policy: none")

    with pytest.raises(ExperimentError, match="RL cells need the trained policy"):
        Runner(tmp_path / "o", plan, policy_loader=missing)
    res = cli(["reproduce", "--out", str(tmp_path / "o"), "--controllers", "rl", "--cases", "1", "--reps", "2",
               "--steps", "5", "--sweep-step", "0", "--policy", str(tmp_path / "nope.pt"), "--no-figures"])
    assert res.exit_code == 2
    assert res.output.startswith("error:") and "policy" in res.output and len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "o" / "cells").exists()


def _cmd(out: Path, *extra: str) -> list[str]:
    return ["reproduce", "--out", str(out), "--controllers", "sm,crw", "--cases", "3", "--timers", "3",
            "--reps", "6", "--steps", "150", "--chunk-reps", "2", "--sweep-step", "0", "--no-figures",
            "--set", "world.robots_a=8", "--set", "world.robots_b=8", *extra]


def test_resume_after_kill_gives_identical_results(tmp_path):
    ref, out = tmp_path / "ref", tmp_path / "killed"
    exe = [sys.executable, "-m", "swarmwall.cli"]
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    proc = subprocess.Popen(exe + _cmd(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        deadline = time.monotonic() + 60
        # kill as soon as the first chunk is on disk: its cell is then half done
        while not (out / "cells").exists() or not list((out / "cells").rglob("*.parquet")):
            assert proc.poll() is None, "the run ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    manifest = json.loads((out / "manifest.json").read_text())
    assert not manifest["complete"]
    n_before = len(tables(out))
    assert 1 <= n_before < 6
    res = cli(_cmd(out))
    assert res.exit_code == 0, res.output
    assert cli(_cmd(ref)).exit_code == 0
    assert_same_results(out, ref)
    assert json.loads((out / "manifest.json").read_text())["complete"]
    assert not [p for p in (out / "cells").rglob(".*")]  # no temporaries left


def test_changed_config_is_refused_unless_forced(tmp_path):
    out = tmp_path / "o"
    small = ["--reps", "2", "--steps", "30", "--cases", "3", "--controllers", "sm,crw", "--sweep-step", "0",
             "--no-figures", "--set", "world.robots_a=5", "--set", "world.robots_b=5"]
    assert cli(["reproduce", "--out", str(out), *small]).exit_code == 0
    before = tables(out)
    res = cli(["reproduce", "--out", str(out), *small, "--set", "sensing.r_enc=0.7"])
    assert res.exit_code == 2
    assert "different configuration" in res.output and "sensing.r_enc" in res.output
    assert len(res.output.strip().splitlines()) == 1
    assert tables(out).keys() == before.keys()
    assert all(before[k].equals(v) for k, v in tables(out).items())
    # more replications changes the plan too
    res = cli(["reproduce", "--out", str(out), *small, "--reps", "3"])
    assert res.exit_code == 2 and "--force" in res.output
    # --force replaces the results: every chunk is simulated again under the new encounter distance
    meta = out / "cells/grid-sm-case3-t0-a5-b5/r00000-00002.json"
    old_digest = json.loads(meta.read_text())["digest"]
    res = cli(["reproduce", "--out", str(out), *small, "--set", "sensing.r_enc=0.7", "--force"])
    assert res.exit_code == 0, res.output
    after = tables(out)
    assert after.keys() == before.keys()
    assert json.loads(meta.read_text())["digest"] != old_digest
    key = "cells/grid-sm-case3-t0-a5-b5/r00000-00002.parquet"
    assert not after[key].equals(before[key])
    assert json.loads((out / "manifest.json").read_text())["config"]["sensing"]["r_enc"] == 0.7


def test_force_reuses_chunks_that_still_match(tmp_path):
    out = tmp_path / "o"
    plan = tiny_plan(controllers=("sm",), cases=(1,))
    Runner(out, plan).run(LocalExecutor())
    stamp = {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*.parquet")}
    bigger = tiny_plan(controllers=("sm", "crw"), cases=(1,))
    with pytest.raises(ExperimentError, match="different"):
        Runner(out, bigger).prepare()
    done, pending = Runner(out, bigger, force=True).prepare()
    assert {ch.cell.controller for ch in pending} == {"crw"}
    assert len(done) == len(stamp)
    assert all(p.stat().st_mtime_ns == t for p, t in stamp.items())


def test_a_policy_path_is_not_part_of_a_chunks_identity(tmp_path):
    out = tmp_path / "o"
    Runner(out, tiny_plan(controllers=("sm",), cases=(1,))).run(LocalExecutor())
    sm_stamp = {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*.parquet")}

    def with_rl(path: str) -> Plan:
        return build_plan(tiny_config(f'controller.policy="{path}"'), controllers=("sm", "rl"), cases=(1,),
                          n_reps=4, steps=30, chunk_reps=2)

    # adding a policy: only the RL chunks are new, the SM ones are reused
    first = Runner(out, with_rl(str(tmp_path / "a.pt")), policy=standin_policy, force=True)
    done, pending = first.prepare()
    assert {ch.cell.controller for ch in pending} == {"rl"} and len(done) == len(sm_stamp)
    first.run(LocalExecutor())
    assert all(p.stat().st_mtime_ns == t for p, t in sm_stamp.items())
    # the same policy under another path: every chunk is reused; another policy: the RL ones are redone
    moved = Runner(out, with_rl(str(tmp_path / "b.pt")), policy=standin_policy, force=True)
    assert moved.prepare()[1] == []
    other = Runner(out, with_rl(str(tmp_path / "b.pt")), policy=lambda t, m: np.zeros(t.shape[:-2], np.int8),
                   force=True)
    assert {ch.cell.controller for ch in other.prepare()[1]} == {"rl"}


def test_full_disk_keeps_completed_chunks(tmp_path, monkeypatch):
    out, ref = tmp_path / "o", tmp_path / "ref"
    args = ["reproduce", "--out", str(out), "--reps", "4", "--steps", "20", "--cases", "1", "--controllers", "sm",
            "--timers", "3", "--chunk-reps", "1", "--sweep-step", "0", "--no-figures",
            "--set", "world.robots_a=5", "--set", "world.robots_b=5"]
    real = runner_mod.atomic_write_bytes
    calls = {"n": 0}

    def flaky(path, data, root=None):
        calls["n"] += Path(path).suffix == ".parquet"
        if calls["n"] == 3:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        real(path, data, root)

    monkeypatch.setattr(runner_mod, "atomic_write_bytes", flaky)
    res = cli(args)
    assert res.exit_code == 2
    msg = res.stderr.strip()  # stdout has the progress lines of the chunks before
    assert len(msg.splitlines()) == 1 and msg.startswith("error:") and "disk is full" in msg
    assert "2 completed chunks are kept" in msg
    kept = tables(out)
    assert len(kept) == 2
    assert not [p for p in (out / "cells").rglob(".*")]
    monkeypatch.setattr(runner_mod, "atomic_write_bytes", real)
    assert cli(args).exit_code == 0
    assert cli([a if a != str(out) else str(ref) for a in args]).exit_code == 0
    assert_same_results(out, ref)
    # the chunks written before the failure were kept as they were
    assert all(kept[k].equals(tables(out)[k]) for k in kept)


def test_unwritable_output_dir_is_one_line_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    res = cli(["reproduce", "--out", str(blocker / "sub"), "--reps", "2", "--steps", "5", "--cases", "1",
               "--controllers", "crw", "--sweep-step", "0", "--no-figures"])
    assert res.exit_code == 2
    assert res.output.startswith("error: cannot write to output directory") and len(res.output.splitlines()) == 1


def test_bad_options_are_one_line_errors(tmp_path):
    base = ["reproduce", "--out", str(tmp_path / "o"), "--no-figures"]
    for extra, needle in ((["--controllers", "sm,nope"], "unknown controller"),
                          (["--cases", "1,x"], "--cases"), (["--executor", "dask"], "unknown executor"),
                          (["--chunk-reps", "0"], "chunk-reps"), (["--band", "iqr"], "--band"),
                          (["--address", "x:1"], "--address"), (["--threads", "0"], "--threads"),
                          (["--reps", "0"], "--reps")):
        res = cli(base + extra)
        assert res.exit_code == 2, extra
        assert needle in res.output and len(res.output.strip().splitlines()) == 1, res.output
    assert not (tmp_path / "o").exists() or not (tmp_path / "o" / "cells").exists()


def test_read_cell_sorted_and_complete(tmp_path):
    plan = tiny_plan(controllers=("crw",), cases=(5,), reps=5, steps=7, chunk_reps=2)
    Runner(tmp_path, plan).run(LocalExecutor())
    t = read_cell(tmp_path, plan.cells[0].id)
    assert t.num_rows == 5 * 8
    assert t.column("rep").to_pylist() == sorted(t.column("rep").to_pylist())
    assert set(t.column_names) >= {"cell", "kind", "controller", "case", "timer_s", "robots_a", "robots_b",
                                   "rep", "step", "coverage_a", "coverage_b", "mixing"}
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert m["complete"] and m["cells"][plan.cells[0].id]["wall_time_s"] > 0
    assert {"config", "seed", "runs", "digest", "plan"} <= m.keys()
    assert m["runs"][-1]["versions"]["numpy"] == np.__version__


def test_ray_missing_is_a_clear_message(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # makes ``import ray`` fail
    res = cli(["reproduce", "--out", str(tmp_path / "o"), "--executor", "ray", "--controllers", "crw",
               "--cases", "1", "--reps", "2", "--steps", "5", "--sweep-step", "0", "--no-figures"])
    assert res.exit_code == 2
    assert "needs Ray" in res.output and "swarmwall[ray]" in res.output


def test_two_runs_into_one_directory_are_refused(tmp_path):
    plan = tiny_plan(controllers=("crw",), cases=(1,), reps=2, steps=5)
    first = Runner(tmp_path, plan)
    with first.lock():
        with pytest.raises(UserError, match=r"is in use: another process \(pid \d+\) is writing results there"):
            Runner(tmp_path, plan).run(LocalExecutor())
    assert Runner(tmp_path, plan).run(LocalExecutor())["complete"]


def test_policy_is_only_consulted_by_rl_cells():
    plan = tiny_plan(controllers=("sm", "crw"), cases=(3,), reps=2, steps=5)

    def boom(tokens, mask):
        raise AssertionError("a non-RL cell evaluated the policy")

    for ch in plan.all_chunks():
        assert simulate_chunk(plan, ch, boom).table.num_rows == 2 * 6


def _age(out: Path, section: str) -> None:
    """Make DIR look written by an older swarmwall whose config had no ``section`` (its digests are
    those of its own dumps, as that version computed them)."""
    from swarmwall.experiments.plan import _sha, plan_digest_of

    m = json.loads((out / "manifest.json").read_text())
    m["config"].pop(section, None)
    m["digest"] = plan_digest_of(m["config"], m["plan"], None)
    (out / "manifest.json").write_text(json.dumps(m))
    for meta in (out / "cells").rglob("r*.json"):
        d = json.loads(meta.read_text())
        d["identity"]["config"].pop(section, None)
        d["digest"] = _sha(d["identity"])
        meta.write_text(json.dumps(d))


def test_a_grown_config_schema_still_resumes(tmp_path):
    """Results written before a new config section existed are reused while it holds its defaults,
    and refused when it does not."""
    plan = tiny_plan(controllers=("sm",), cases=(1,))
    Runner(tmp_path, plan).run(LocalExecutor())
    _age(tmp_path, "minimal")
    done, pending = Runner(tmp_path, plan).prepare()
    assert not pending and len(done) == len(plan.all_chunks())
    section = plan.base.to_dict()["minimal"]
    key, value = next((k, v) for k, v in section.items() if isinstance(v, float | int) and not isinstance(v, bool))
    _age(tmp_path, "minimal")
    changed = tiny_plan(controllers=("sm",), cases=(1,), extra=[f"minimal.{key}={value * 2 + 1}"])
    with pytest.raises(ExperimentError, match=f"minimal.{key}"):
        Runner(tmp_path, changed).prepare()


def test_progress_line_weights_cells_and_shows_part_and_eta():
    import io

    from rich.console import Console

    from swarmwall.commands.progress import hms as _hms
    from swarmwall.commands.reproduce import RichProgress
    from swarmwall.experiments import cost

    plan = build_plan(tiny_config(), controllers=("sm", "rl"), cases=(1,), timers=(3.0,), n_reps=4, steps=10,
                      chunk_reps=2)
    chunks = plan.all_chunks()  # sm r0-2, sm r2-4, rl r0-2, rl r2-4
    with RichProgress(Console(file=io.StringIO())) as prog:
        prog._t0 -= 1000  # as if the run had been going for a while (no concurrency correction)
        prog.start(plan, [], chunks)
        task = prog.bar.tasks[0]
        assert task.fields["extra"] == "cells 0/2  grid/sm" and task.fields["eta"] == "ETA -:--:--"
        assert task.total == pytest.approx(sum(cost.units(c) for c in chunks) / prog.unit)
        prog.chunk_started(chunks[0])
        prog.chunk_done(chunks[0], wall_s=10.0)
        # one SM chunk measured: the rest is estimated at its rate, RL weighted by its relative cost
        rate = 10.0 / cost.units(chunks[0])
        expected = rate * sum(cost.units(c) for c in chunks[1:])
        assert task.fields["eta"] == f"ETA {_hms(expected)}" and expected > 3 * 10.0  # RL costs more than SM
        prog.chunk_done(chunks[1], wall_s=10.0)
        prog.chunk_started(chunks[2])
        prog.chunk_done(chunks[2], wall_s=100.0)  # RL is slower than its prior: the last chunk uses RL's rate
        assert task.fields["extra"] == "cells 1/2  grid/rl" and task.fields["eta"] == "ETA 0:01:40"
        assert task.completed == pytest.approx(sum(cost.units(c) for c in chunks[:3]) / prog.unit)
