"""Every extra metric against a direct NumPy / SciPy / shapely computation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial.distance import cdist
from shapely.geometry import MultiPoint

from helpers import hand_state, noiseless_params
from swarmwall.kernel.columns import EXTRA_COL, metric_names
from swarmwall.kernel.measure import state_metrics
from swarmwall.kernel.rollout import step
from swarmwall.metrics.extra import EXTRA_METRICS, chebyshev_transform
from swarmwall.world.state import WorldState

HYP = settings(max_examples=40, deadline=None)


def reference(pos, swarm, p):
    """The extra metrics of one row (N, 2) computed directly."""
    d = cdist(pos, pos)
    same = swarm[:, None] == swarm[None]
    n = len(pos)
    ha = MultiPoint([tuple(x) for x in pos[swarm == 0]]).convex_hull
    hb = MultiPoint([tuple(x) for x in pos[swarm == 1]]).convex_hull
    overlap = ha.intersection(hb).area / p.arena**2
    d2 = ((pos[:, None] - pos[None]) ** 2).sum(-1)  # squared distances as the kernel forms them
    adj = same & (d2 < p.cluster_dist**2) & ~np.eye(n, dtype=bool)
    clusters = connected_components(csr_matrix(adj), directed=False)[0]
    np.fill_diagonal(d, np.inf)
    k = min(p.knn, n - 1)
    order = np.argsort(d2 + np.diag(np.full(n, np.inf)), axis=1, kind="stable")[:, :k]
    knn_same = np.mean(same[np.arange(n)[:, None], order].mean(axis=1))
    contact = (~same) & (d2 < (2 * p.radius + p.contact_tol) ** 2)
    gap = d[np.ix_(swarm == 0, swarm == 1)].min()
    return {"hull_overlap": overlap, "n_clusters": clusters, "knn_same": knn_same,
            "n_contacts": np.triu(contact, 1).sum(), "gap": gap}


def _state(pos, swarm):
    s = hand_state(pos[0], swarm)
    return WorldState(pos=pos.copy(), heading=np.zeros(pos.shape[:2]), vel=np.zeros(pos.shape),
                      ctrl=np.zeros(pos.shape[:2], np.int8), timer=np.zeros(pos.shape[:2], np.int32),
                      moving=np.ones(pos.shape[:2], np.uint8), still=np.zeros(pos.shape[:2], np.int32),
                      swarm=s.swarm, reps=np.arange(pos.shape[0]), step=0, seed=0)


def _check(pos, swarm, p):
    m = state_metrics(_state(pos, swarm), p)
    for b in range(pos.shape[0]):
        want = reference(pos[b], swarm, p)
        got = dict(zip(EXTRA_METRICS, m[b, EXTRA_COL:EXTRA_COL + len(EXTRA_METRICS)], strict=True))
        assert got["hull_overlap"] == pytest.approx(want["hull_overlap"], abs=1e-9)
        assert got["n_clusters"] == want["n_clusters"]
        assert got["knn_same"] == pytest.approx(want["knn_same"], abs=1e-12)
        assert got["n_contacts"] == want["n_contacts"]
        assert got["gap"] == pytest.approx(want["gap"], rel=1e-12)
        assert got["n_stationary"] == 0  # no previous step


# a lattice of 0.1 m makes touching bodies (contacts), exact ties and chains of clusters common
lattice = st.integers(0, 60).map(lambda v: 1.0 + v * 0.1)
free = st.floats(0.5, 9.5, allow_nan=False, allow_infinity=False)
coord = st.one_of(lattice, free)


@HYP
@given(st.lists(st.tuples(coord, coord), min_size=4, max_size=80, unique=True), st.integers(1, 3),
       st.sampled_from([0.25, 0.5, 1.3]))
def test_extra_metrics_match_direct_computation(pts, split, cluster_dist):
    pos = np.asarray(pts, float)[None]
    n = pos.shape[1]
    swarm = (np.arange(n) % (split + 1) == 0).astype(np.int8)
    if swarm.min() == swarm.max():
        swarm[0] = 1 - swarm[0]
    _check(pos, swarm, noiseless_params(metrics__cluster_dist=cluster_dist))


@pytest.mark.parametrize("layout", ["mixed", "apart", "touching"])
def test_extra_metrics_on_large_worlds_use_the_grid_and_stay_exact(layout):
    rng = np.random.default_rng(7)
    n = 500  # above grid_min: cell-list paths everywhere
    arena = 30.0
    p = noiseless_params(world__arena=arena)
    assert n >= p.grid_min
    swarm = (np.arange(n) >= n // 2).astype(np.int8)
    pos = rng.uniform(0.5, arena - 0.5, (2, n, 2))
    if layout == "apart":  # far apart: exercises the distance-transform pruning of the gap search
        pos[:, swarm == 0, 0] = rng.uniform(0.5, 5.0, (2, n // 2))
        pos[:, swarm == 1, 0] = rng.uniform(24.0, 29.5, (2, n // 2))
    elif layout == "touching":  # a lattice with spacing exactly 2 radius: many contacts and ties
        g = np.stack(np.meshgrid(np.arange(25), np.arange(20)), -1).reshape(-1, 2) * 0.2 + 1.0
        pos[:] = g[:n]
    _check(pos, swarm, p)


def test_stationary_counts_robots_that_did_not_move():
    p = noiseless_params()
    # robot 0 and 1 meet (both cross-swarm within encounter distance: SM would wall; CRW moves),
    # robot 2 sits against the wall heading into it, so it stays put
    s = hand_state([[5.0, 5.0], [5.8, 5.0], [p.radius, 2.0]], [0, 1, 1], headings=[np.pi / 2, np.pi / 2, np.pi])
    s1, m = step(s, p, "crw")
    moved = np.linalg.norm(s1.pos[0] - s.pos[0], axis=1)
    thresh = p.stationary_frac * p.speed * p.dt
    assert m[0, EXTRA_COL + EXTRA_METRICS.index("n_stationary")] == np.sum(moved <= thresh) == 1


def test_metric_names_list_the_extra_columns():
    names = metric_names("sm")
    assert names[-len(EXTRA_METRICS):] == list(EXTRA_METRICS)


def test_chebyshev_transform_matches_brute_force():
    rng = np.random.default_rng(3)
    nc = 13
    occ = rng.random(nc * nc) < 0.03
    occ[5] = True
    got = chebyshev_transform(occ, nc).reshape(nc, nc)
    ys, xs = np.divmod(np.flatnonzero(occ), nc)
    yy, xx = np.mgrid[:nc, :nc]
    want = np.min(np.maximum(np.abs(yy[..., None] - ys), np.abs(xx[..., None] - xs)), axis=-1)
    np.testing.assert_array_equal(got, want)


@HYP
@given(st.lists(st.tuples(coord, coord), min_size=2, max_size=80), st.integers(1, 12))
def test_every_robots_knn_fraction_is_exactly_the_stable_sorts(pts, knn):
    from swarmwall.metrics.extra import all_pairs_extras

    pos = np.asarray(pts, float)[None]  # repeated points too: ties at distance 0
    n = pos.shape[1]
    swarm = (np.arange(n) % 3 == 0).astype(np.int8)
    got = np.full(n, -1.0)
    all_pairs_extras(pos, 0, swarm, knn, 0.5**2, 0.21**2, got)
    d2 = ((pos[0, :, None] - pos[0, None]) ** 2).sum(-1) + np.diag(np.full(n, np.inf))
    k = min(knn, n - 1)
    order = np.argsort(d2, axis=1, kind="stable")[:, :k]  # (distance, index) order
    want = [np.count_nonzero(swarm[order[i]] == swarm[i]) / k for i in range(n)]
    assert got.tolist() == want


@pytest.mark.parametrize("knn", [1, 2, 5, 8, 9, 20])
def test_knn_same_matches_direct_computation_for_every_knn(knn):
    rng = np.random.default_rng(knn)
    lat = np.round(rng.uniform(1.0, 7.0, (3, 60, 2)) * 10) / 10  # ties at equal distance are common
    pos = np.concatenate([rng.uniform(0.5, 9.5, (3, 60, 2)), lat])
    swarm = (np.arange(60) % 2).astype(np.int8)
    _check(pos, swarm, noiseless_params(metrics__knn=knn))


@HYP
@given(st.lists(st.tuples(coord, coord), min_size=2, max_size=80), st.integers(0, 3), st.booleans(),
       st.sampled_from([0.25, 0.5, 1.3]))
def test_extras_from_sorted_candidate_lists_equal_all_pairs(pts, swarms, apart, cluster_dist):
    # what world.rollout.finish_extras computes after a step's sensing, against all_pairs_extras
    from swarmwall.metrics.extra import all_pairs_extras, listed_extras
    from swarmwall.spatial import neighbours

    pos = np.asarray(pts, float)[None]  # repeated points too: ties at distance 0
    n = pos.shape[1]
    swarm = (np.arange(n) % (swarms + 1) != 0).astype(np.int8) if swarms else np.zeros(n, np.int8)
    if apart:  # swarms farther apart than the UWB range: the gap comes from all pairs
        pos[0, swarm == 1, 0] += 20.0
    p = noiseless_params(metrics__cluster_dist=cluster_dist, world__arena=40.0)
    ref = np.empty((n, 2))
    lists = neighbours.build(pos, 0, p, neighbours.SKIN, ref)
    r2 = p.uwb_range**2
    best_d2, best_j = np.empty(p.k), np.empty(p.k, np.int64)
    for i in range(n):
        neighbours.sort_robot(pos, 0, i, *lists, r2, best_d2, best_j)
    c2, k2 = cluster_dist**2, (2 * p.radius + p.contact_tol) ** 2
    got = listed_extras(pos, 0, swarm, lists, r2, c2, k2, np.empty(n, np.int64))
    want = all_pairs_extras(pos, 0, swarm, p.knn, c2, k2, np.empty(n))
    assert got == want
