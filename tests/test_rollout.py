"""The multi-step kernel equals step-by-step stepping bit for bit, and the Verlet candidate lists
choose exactly the robots the brute-force search chooses."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import noiseless_params
from swarmwall.config import load_config
from swarmwall.kernel import sense as step_module
from swarmwall.kernel.columns import N_METRICS, metric_columns
from swarmwall.kernel.measure import extras_later
from swarmwall.kernel.rollout import advance, run_block
from swarmwall.kernel.sense import sense
from swarmwall.simulation import make_state
from swarmwall.spatial import neighbours
from swarmwall.world.params import kernel_params
from swarmwall.world.state import Readings

FIELDS = ("pos", "heading", "vel", "ctrl", "timer", "moving", "still")


def _setting(controller, sets):
    cfg = load_config(None, [f'controller.name="{controller}"', "run.seed=5", *sets])
    return cfg, kernel_params(cfg), controller


def _stepwise(state, p, cid, steps, extra=True):
    metrics, frames = [], []
    for _ in range(steps):
        state, m = advance(state, sense(state, p), p, cid, extra=extra)
        metrics.append(m)
        frames.append(state.pos.astype(np.float32))
    return state, np.stack(metrics, axis=1), np.stack(frames, axis=1)


def _assert_same_state(a, b):
    assert a.step == b.step
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


@pytest.mark.parametrize("controller,case,sets,extra", [
    ("sm", 1, ["sensing.p_loss=0.1"], True),
    ("sm", 5, ["controller.timer_s=0"], False),
    ("crw", 3, [], True),
    ("potential", 2, ["sensing.p_loss=0.1"], True),
    ("minimal", 4, [], True),
    # extras from the next step's sensing: sparse (knn_same and the gap fall back to all pairs),
    # K = knn = 3, knn != K (the all-pairs pass), two robots, a cluster distance near the range
    ("sm", 1, ["world.arena=40.0"], True),
    ("sm", 3, ["sensing.k=3", "metrics.knn=3"], True),
    ("crw", 3, ["metrics.knn=4"], True),
    ("sm", 3, ["world.robots_a=1", "world.robots_b=1"], True),
    ("crw", 2, ["metrics.cluster_dist=2.9"], True),
    # cell lists (N >= grid_min): lists built from the grid, overlaps and metrics on grids
    ("sm", 3, ["world.robots_a=100", "world.robots_b=100", "world.arena=12.0"], True),
    # obstacles with line of sight: the doorway's walls, plus one more on a grid
    ("sm", 21, ["run.case=21", "sensing.line_of_sight=true"], True),
    ("potential", 21, ["run.case=21", "world.robots_a=100", "world.robots_b=100", "world.arena=12.0",
                       "sensing.line_of_sight=true", "world.obstacles=[[[2, 2], [3, 2], [2.5, 3]]]"], True),
])
def test_block_equals_step_by_step(controller, case, sets, extra):
    cfg, p, cid = _setting(controller, sets)
    start = make_state(cfg, np.array([0, 3, 17]), case)
    want, metrics, frames = _stepwise(start, p, cid, 36, extra)
    cols = np.array([j for _, j in metric_columns(controller)])
    out = np.full((3, 36, len(cols)), np.nan)
    saved = np.zeros((3, 36 // 5, start.n_robots, 2), np.float32)
    readings = Readings.empty(3, start.n_robots, p.k)
    got = run_block(start, p, cid, 36, out, cols, extra=extra, save_every=5, positions_out=saved,
                    readings_out=readings)
    _assert_same_state(got, want)
    final = sense(want, p)
    for f in ("nbr", "dist", "aoa", "same", "moving", "valid"):
        np.testing.assert_array_equal(getattr(readings, f), getattr(final, f), err_msg=f)
    np.testing.assert_array_equal(out, metrics[:, :, cols])
    np.testing.assert_array_equal(saved, frames[:, 4::5])
    assert start.step == 0 and not np.array_equal(start.pos, got.pos)  # the input is left unchanged


def test_extras_come_from_the_sensing_where_they_can():
    n = 60
    for sets, want in [([], True), (["sensing.k=3", "metrics.knn=3"], True), (["metrics.knn=4"], False),
                       (["run.case=21", "sensing.line_of_sight=true"], False), (["metrics.cluster_dist=3.0"], False)]:
        _, p, _ = _setting("sm", sets)
        assert extras_later(p, n, True, True) == want, sets
    _, p, _ = _setting("sm", [])
    assert not extras_later(p, n, False, True) and not extras_later(p, n, True, False)
    assert not extras_later(p, p.grid_min, True, True)


def test_blocks_compose_and_do_not_depend_on_threads_or_batch():
    cfg, p, cid = _setting("sm", ["sensing.p_loss=0.2"])
    start = make_state(cfg, np.array([4, 9]), 3)
    whole = np.empty((2, 50, N_METRICS))
    one = run_block(start, p, cid, 50, whole)
    parts = np.empty((2, 50, N_METRICS))
    mid = run_block(start, p, cid, 20, parts[:, :20])  # a non-contiguous view is filled too
    two = run_block(mid, p, cid, 30, parts[:, 20:])
    _assert_same_state(one, two)
    np.testing.assert_array_equal(whole, parts)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        serial = np.empty((2, 50, N_METRICS))
        run_block(start, p, cid, 50, serial)
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(whole, serial)
    alone = np.empty((1, 50, N_METRICS))
    run_block(make_state(cfg, np.array([9]), 3), p, cid, 50, alone)
    np.testing.assert_array_equal(whole[1], alone[0])
    plain = np.empty((2, 50, N_METRICS))
    run_block(start, p, cid, 50, plain, lists=False)
    np.testing.assert_array_equal(whole, plain)


def test_wide_block_equals_step_by_step(monkeypatch):
    # one replication with spare threads runs the robot-parallel kernels
    monkeypatch.setattr(step_module, "WIDE_MIN", 1)
    cfg, p, cid = _setting("sm", ["world.robots_a=150", "world.robots_b=150", "world.arena=22.0"])
    start = make_state(cfg, np.array([2]), 3)
    want, metrics, _ = _stepwise(start, p, cid, 15)
    out = np.empty((1, 15, N_METRICS))
    _assert_same_state(run_block(start, p, cid, 15, out), want)
    np.testing.assert_array_equal(out, metrics)


def test_block_rejects_rl_and_bad_buffers():
    cfg, p, _ = _setting("sm", [])
    state = make_state(cfg, 2, 3)
    with pytest.raises(ValueError, match="policy"):
        run_block(state, p, "rl", 3)
    with pytest.raises(ValueError, match="metrics_out"):
        run_block(state, p, "sm", 3, np.empty((2, 4, N_METRICS)))


def _brute(pos, i, k, r2):
    d2 = ((pos - pos[i]) ** 2).sum(axis=1)
    keep = sorted((j for j in range(len(pos)) if j != i and d2[j] < r2), key=lambda j: (d2[j], j))
    return keep[:k]


def _check_lists(frames, p):
    """Follow ``frames`` (F, N, 2) as the rollout does (rebuild when needed, re-sort every frame)
    and compare each robot's choice with brute force; returns how many rebuilds happened."""
    pos = frames[:1].copy()
    n = pos.shape[1]
    ref = np.empty((n, 2))
    lists = neighbours.build(pos, 0, p, neighbours.SKIN, ref)
    rebuilds = 0
    best_d2 = np.empty(p.k)
    best_j = np.empty(p.k, np.int64)
    r2 = p.uwb_range * p.uwb_range
    for f in range(len(frames)):
        pos[0] = frames[f]
        if neighbours.needs_rebuild(pos, 0, ref, neighbours.SKIN):
            lists = neighbours.build(pos, 0, p, neighbours.SKIN, ref)
            rebuilds += 1
        for i in range(n):
            cnt = neighbours.sort_robot(pos, 0, i, *lists, r2, best_d2, best_j)
            assert best_j[:cnt].tolist() == _brute(pos[0], i, p.k, r2), (f, i)
    return rebuilds


coarse = st.integers(0, 40).map(lambda v: v * 0.25)  # exact distance ties are frequent
points = st.lists(st.tuples(coarse, coarse), min_size=8, max_size=60)


@settings(max_examples=40, deadline=None)
@given(points, st.integers(0, 2**32 - 1), st.sampled_from([0.01, 0.05, 0.2, 1.0]), st.booleans())
def test_lists_equal_brute_force_while_robots_move(pts, seed, step_size, grid):
    p = noiseless_params(world__grid_min=1 if grid else 100_000)
    gen = np.random.default_rng(seed)
    frames = [np.asarray(pts, float)]
    for _ in range(12):
        move = gen.normal(0.0, step_size, frames[-1].shape)
        # some frames snap back to the quarter grid: ties again, and jumps across the skin
        frames.append(np.round((frames[-1] + move) * 4) / 4 if gen.random() < 0.3 else frames[-1] + move)
    _check_lists(np.array(frames), p)


def test_lists_at_the_range_boundary_and_across_the_skin():
    p = noiseless_params()
    r = p.uwb_range
    # robot 0 at the origin; 1 exactly at the range (out: the range is strict), 2 just inside,
    # 3 and 4 tied, 5 just outside the list's reach, then crossing the whole skin in one frame
    base = np.array([[0.0, 0.0], [r, 0.0], [0.0, np.nextafter(r, 0.0)], [1.0, 0.0], [0.0, 1.0],
                     [r + neighbours.SKIN + 1e-6, 0.0]])
    jump = base.copy()
    jump[5] = [r - 0.5, 0.0]
    creep = base.copy()
    creep[5, 0] -= 0.5 * neighbours.SKIN  # half the skin: no rebuild yet, and still out of range
    assert _check_lists(np.array([base, creep, jump, base]), p) == 2
    ref = np.empty((6, 2))
    lists = neighbours.build(base[None], 0, p, neighbours.SKIN, ref)
    best = np.empty(7, np.int64)
    cnt = neighbours.sort_robot(base[None], 0, 0, *lists, r * r, np.empty(7), best)
    assert best[:cnt].tolist() == [3, 4, 2]


def test_rebuild_rule_sums_the_two_largest_displacements():
    ref = np.zeros((3, 2))
    pos = np.zeros((1, 3, 2))
    pos[0, 0, 0] = 0.6 * neighbours.SKIN
    assert not neighbours.needs_rebuild(pos, 0, ref, neighbours.SKIN)
    pos[0, 2, 1] = -0.4 * neighbours.SKIN
    assert neighbours.needs_rebuild(pos, 0, ref, neighbours.SKIN)
