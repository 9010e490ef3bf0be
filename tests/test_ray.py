"""The Ray executor gives exactly the files of the local executor (a local Ray instance started here)."""

from __future__ import annotations

import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

import helpers
from helpers import same_run, standin_policy, tiny_config, tiny_rl
from swarmwall.experiments.executors import LocalExecutor, RayExecutor
from swarmwall.experiments.plan import build_plan
from swarmwall.experiments.runner import Runner
from swarmwall.experiments.seed_runs import train_seeds

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def ray_local():
    # Workers cannot import the test modules, so their functions travel by value.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    ray.cloudpickle.register_pickle_by_value(helpers)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_ray_matches_local(tmp_path, ray_local):
    base = tiny_config()
    plan = build_plan(base, controllers=("sm", "rl", "crw"), cases=(3,), timers=(3.0,), n_reps=5, steps=30,
                      sweep=(5, 10), chunk_reps=2)
    local, remote = tmp_path / "local", tmp_path / "ray"
    Runner(local, plan, policy=standin_policy).run(LocalExecutor())
    manifest = Runner(remote, plan, policy=standin_policy).run(RayExecutor())
    assert manifest["complete"] and manifest["runs"][-1]["executor"] == "ray"
    files = sorted(p.relative_to(local) for p in local.rglob("cells/*/*.parquet"))
    assert files == sorted(p.relative_to(remote) for p in remote.rglob("cells/*/*.parquet"))
    assert len(files) == 3 * 3 + 2 * 4  # grid chunks + sweep cells
    for f in files:
        assert pq.read_table(local / f).equals(pq.read_table(remote / f)), f
    for snap in local.rglob("snapshot.npz"):
        with np.load(snap) as a, np.load(remote / snap.relative_to(local)) as b:
            assert all(np.array_equal(a[k], b[k]) for k in a.files)
    # resuming a finished directory with the other executor runs nothing and changes nothing
    done, pending = Runner(remote, plan, policy=standin_policy).prepare()
    assert not pending and len(done) == len(files)


def test_ray_executor_trains_the_same_runs(tmp_path, ray_local):
    pytest.importorskip("torch")
    cfg = tiny_rl("rl.total_steps=120")
    remote = train_seeds(cfg, (0, 1), tmp_path / "ray", executor="ray")  # on the module's Ray instance
    assert [(r["seed"], r["finished"]) for r in remote] == [(0, True), (1, True)]
    train_seeds(cfg, (0, 1), tmp_path / "local", jobs=1)
    for s in (0, 1):
        same_run(tmp_path / "local" / f"seed-{s}", tmp_path / "ray" / f"seed-{s}")
