"""The Ray executor gives exactly the files of the local executor (a local Ray instance started here)."""

from __future__ import annotations

import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

import helpers
from helpers import standin_policy, tiny_config
from swarmwall.experiments.executors import LocalExecutor, RayExecutor
from swarmwall.experiments.plan import build_plan
from swarmwall.experiments.runner import Runner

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
