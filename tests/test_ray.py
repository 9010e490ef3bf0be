"""The Ray executor gives exactly the files of the local executor (a local Ray instance started here)."""

from __future__ import annotations

import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from swarmwall.config import load_config
from swarmwall.experiments.executors import LocalExecutor, RayExecutor
from swarmwall.experiments.plan import build_plan
from swarmwall.experiments.runner import Runner

ray = pytest.importorskip("ray")


def standin_policy(tokens, mask):
    """Deterministic stand-in for the trained network (see tests/test_experiments.py)."""
    other = mask & (tokens[..., 2] < 0.5)
    act = np.where(other.any(axis=-1), 1, np.where(mask.any(axis=-1), 0, 3))
    return np.where((other & (tokens[..., 0] < 0.3)).any(axis=-1), 2, act).astype(np.int8)


@pytest.fixture(scope="module")
def ray_local():
    # Workers cannot import this test module, so its functions travel by value.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_ray_matches_local(tmp_path, ray_local):
    base = load_config(None, ["world.robots_a=6", "world.robots_b=6"])
    plan = build_plan(base, controllers=("sm", "rl", "crw"), cases=(3,), timers=(3.0,), reps=5, steps=30,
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
