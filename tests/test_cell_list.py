"""The cell-list searches return exactly what the brute-force loops return, in the same order."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import noiseless_params
from swarmwall.config import load_config
from swarmwall.kernel import sense as step_module
from swarmwall.kernel.rollout import step
from swarmwall.simulation import make_state
from swarmwall.spatial import cell_list
from swarmwall.world.params import kernel_params
from swarmwall.world.physics import resolve_overlaps, resolve_overlaps_row
from swarmwall.world.sensing import sense_kernel, sense_kernel_wide
from swarmwall.world.state import Readings

HYP = settings(max_examples=60, deadline=None)


def brute_knn(pts, i, k, r2max, swarm=None):
    d2 = ((pts - pts[i]) ** 2).sum(axis=1)
    keep = [j for j in range(len(pts)) if j != i and d2[j] < r2max and (swarm is None or swarm[j] != swarm[i])]
    keep.sort(key=lambda j: (d2[j], j))
    return keep[:k]


# coarse coordinates make exact distance ties (and coincident robots) frequent
coarse = st.integers(0, 40).map(lambda v: v * 0.25)
fine = st.floats(0.0, 10.0, allow_nan=False, allow_infinity=False)
points = st.lists(st.tuples(st.one_of(coarse, fine), st.one_of(coarse, fine)), min_size=2, max_size=120)


@HYP
@given(points, st.sampled_from([0.3, 0.77, 1.5, 4.0, 11.0]), st.integers(1, 9),
       st.sampled_from([0.5, 2.0, 3.0, np.inf]), st.booleans())
def test_knn_matches_brute_force(pts, cell, k, rmax, other):
    pos = np.asarray(pts, float)[None]
    n = pos.shape[1]
    swarm = (np.arange(n) % 3 == 0).astype(np.int8)
    g = cell_list.make(pos, 0, cell)
    assert sorted(g[1].tolist()) == list(range(n))
    best_d2 = np.empty(k)
    best_j = np.empty(k, np.int64)
    for i in range(n):
        cnt = cell_list.knn(pos, 0, i, g, rmax * rmax, swarm, 0 if other else -1, best_d2, best_j)
        want = brute_knn(pos[0], i, k, rmax * rmax, swarm if other else None)
        assert best_j[:cnt].tolist() == want


def _readings(pos, swarm, p, wide):
    b, n = pos.shape[:2]
    r = Readings.empty(b, n, p.k)
    heading = np.linspace(-3, 3, b * n).reshape(b, n)
    moving = np.ones((b, n), np.uint8)
    kern = sense_kernel_wide if wide else sense_kernel
    kern(np.arange(b, dtype=np.int64), np.int64(3), np.int64(5), pos, heading, swarm, moving, p,
         r.nbr, r.dist, r.aoa, r.same, r.moving, r.valid)
    return r


@HYP
@given(points, st.sampled_from([0.5, 1.0, 3.0, 20.0]), st.booleans())
def test_sensing_with_grid_is_identical(pts, uwb, wide):
    pos = np.asarray(pts, float)[None].repeat(2, axis=0)
    pos[1] = pos[1, ::-1]
    n = pos.shape[1]
    swarm = (np.arange(n) >= n // 2).astype(np.int8)
    sets = dict(sensing__uwb_range=uwb, sensing__sigma_d=0.05, sensing__p_loss=0.2)
    brute = _readings(pos, swarm, noiseless_params(world__grid_min=100_000, **sets), False)
    fast = _readings(pos, swarm, noiseless_params(world__grid_min=1, **sets), wide)
    for name in ("nbr", "dist", "aoa", "same", "moving", "valid"):
        np.testing.assert_array_equal(getattr(brute, name), getattr(fast, name), err_msg=name)


@HYP
@given(st.lists(st.tuples(st.one_of(coarse.map(lambda v: v * 0.2), fine.map(lambda v: v * 0.2)),
                          st.one_of(coarse.map(lambda v: v * 0.2), fine.map(lambda v: v * 0.2))),
                min_size=2, max_size=150), st.integers(1, 8))
def test_overlap_resolution_with_grid_is_identical(pts, iters):
    # a 2 m arena crowded with 0.1 m robots: many overlaps, chains of pushes and grid rebuilds
    pos = np.clip(np.asarray(pts, float)[None], 0.1, 1.9)
    p_brute = noiseless_params(world__arena=2.0, world__overlap_iters=iters, world__grid_min=100_000)
    p_grid = noiseless_params(world__arena=2.0, world__overlap_iters=iters, world__grid_min=1)
    a = pos.copy()
    b = pos.copy()
    wa = resolve_overlaps_row(0, a, 0.1, 2.0, iters)
    wb = resolve_overlaps(0, b, p_grid)
    wc = resolve_overlaps(0, pos.copy(), p_brute)
    np.testing.assert_array_equal(a, b)
    assert wa == wb == wc


def test_dense_random_overlaps_identical():
    rng = np.random.default_rng(1)
    pos = rng.uniform(0.1, 6.9, (1, 900, 2))
    a = pos.copy()
    b = pos.copy()
    resolve_overlaps_row(0, a, 0.1, 7.0, 8)
    resolve_overlaps(0, b, noiseless_params(world__arena=7.0, world__grid_min=1))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, pos)  # there was work to do


# The wide kernels differ between controllers only in the decide stage they bind: the SM (headings,
# walling), the potential field (velocities) and continuous control (the actions of its record)
# stand for the others; each controller more would add its compile to the suite, not a new path.
@pytest.mark.parametrize("controller", ["continuous", "potential", "sm"])
def test_robot_parallel_kernels_match_the_row_kernels(controller, monkeypatch):
    # one replication of many robots runs the robot-parallel (wide) kernels when there are spare
    # threads; the same replication inside a larger batch runs one thread per row
    monkeypatch.setattr(step_module, "WIDE_MIN", 1)
    cfg = load_config(None, ["world.robots_a=150", "world.robots_b=150", "world.arena=22.0",
                             f'controller.name="{controller}"'])
    p = kernel_params(cfg)
    cid = controller
    threads = numba.get_num_threads()
    single = make_state(cfg, np.array([2]), 3)
    batch = make_state(cfg, np.arange(max(threads, 2) + 1), 3)
    assert step_module.wide_rows(single, p) == (threads > 1) and not step_module.wide_rows(batch, p)
    for _ in range(15):
        single, m1 = step(single, p, cid)
        batch, mb = step(batch, p, cid)
    np.testing.assert_array_equal(single.pos[0], batch.pos[2])
    np.testing.assert_array_equal(single.vel[0], batch.vel[2])
    np.testing.assert_array_equal(m1[0], mb[2])
