"""Hull metrics against scipy/shapely, degenerate point sets, settling time and bootstrap CIs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull, QhullError
from shapely.geometry import MultiPoint, Polygon

from swarmwall.metrics.hull import (
    clip_convex,
    convex_hull,
    make_scratch,
    polygon_area,
    scratch_rows,
    swarm_hull_metrics,
)
from swarmwall.metrics.settling import bootstrap_mean_ci, settled_level, settling_time, settling_time_ci

ARENA = 100.0
HYP = settings(max_examples=80, deadline=None)

# A coarse grid makes duplicates and collinear triples common; free floats cover general position.
# No subnormals: no robot stands 1e-308 m from a wall, and GEOS, the reference, is wrong there (the
# triangles (0,0) (0,.05) (.05,0) and (0,.1) (.05,0) (2.2e-308,.05) share only an edge, yet shapely
# gives their intersection the second one's area).
grid = st.integers(0, 200).map(lambda v: v / 20.0)
free = st.floats(0.0, 10.0, allow_nan=False, allow_infinity=False, allow_subnormal=False)
coord = st.one_of(grid, free)
point = st.tuples(coord, coord)
point_sets = st.lists(point, min_size=0, max_size=40)


def as_pts(points):
    return np.array(points, dtype=np.float64).reshape(-1, 2)


def hull_np(pts):
    n = pts.shape[0]
    buf = pts.copy()
    out = np.empty((n + 1, 2))
    m = convex_hull(buf, n, out)
    return m, out[:m].copy(), buf


def ref_hull(pts):
    """Shapely hull as a polygon (or an empty polygon when degenerate)."""
    if pts.shape[0] == 0:
        return Polygon()
    g = MultiPoint([tuple(p) for p in pts]).convex_hull
    return g if g.geom_type == "Polygon" else Polygon()


def close(a, b, rel=1e-9, abs_=1e-10):
    return abs(a - b) <= rel * max(abs(a), abs(b)) + abs_


def signed_area(poly):
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def metrics(pos, swarm):
    return swarm_hull_metrics(pos, swarm.astype(np.int8), ARENA, make_scratch(pos.shape[0]))


# ------------------------------------------------------------------------------------- hull


@HYP
@given(point_sets)
def test_hull_matches_references(points):
    pts = as_pts(points)
    n = pts.shape[0]
    m, hull, buf = hull_np(pts)
    # the points are sorted in place, never changed as a multiset.
    assert sorted(map(tuple, buf.tolist())) == sorted(map(tuple, pts.tolist())) and buf.shape[0] == n
    area = polygon_area(hull, m)
    ref = ref_hull(pts)
    assert close(area, ref.area), (area, ref.area)
    n_distinct = len({tuple(p) for p in pts.tolist()})
    if n_distinct == 0:
        assert m == 0
    elif n_distinct == 1:
        assert m == 1
    else:
        assert m >= 2
    if m >= 3:
        # Counter-clockwise (a sliver's signed area may round to 0 in this naive formula).
        assert signed_area(hull) > 0.0 or area < 1e-12
        # Convex, up to the rounding of a cross product evaluated from another vertex than the kernel's
        # (exact collinear dropping is checked on integer points in test_hull_degenerate).
        for i in range(m):
            o, a, b = hull[i - 1], hull[i], hull[(i + 1) % m]
            assert (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]) > -1e-12
        # Every vertex is an input point, and every input point is inside the hull.
        input_set = {tuple(p) for p in pts.tolist()}
        assert all(tuple(v) in input_set for v in hull.tolist())
        e0, e1 = hull[:, None, :], np.roll(hull, -1, axis=0)[:, None, :]  # edges x points
        d, q = e1 - e0, pts[None, :, :] - e0
        side = d[..., 0] * q[..., 1] - d[..., 1] * q[..., 0]
        assert side.min() >= -1e-12
        try:
            ch = ConvexHull(pts)
        except QhullError:
            return
        assert close(area, ch.volume), (area, ch.volume)


# Multiples of 2**-10: cross products are exact in float64, so "is a vertex" has one right answer
# and qhull cannot merge near-collinear points differently from the exact predicate.
exact = st.integers(0, 10 * 1024).map(lambda v: v / 1024.0)


@HYP
@given(st.lists(st.tuples(exact, exact), min_size=3, max_size=40))
def test_hull_vertices_match_scipy_exact_coordinates(points):
    pts = as_pts(points)
    m, hull, _ = hull_np(pts)
    try:
        ch = ConvexHull(pts)
    except QhullError:  # flat set
        assert m <= 2
        return
    assert close(polygon_area(hull, m), ch.volume)
    assert m == len(ch.vertices)
    assert {tuple(p) for p in hull.tolist()} == {tuple(p) for p in pts[ch.vertices].tolist()}
    for i in range(m):  # exact arithmetic: strictly convex, collinear points dropped
        o, a, b = hull[i - 1], hull[i], hull[(i + 1) % m]
        assert (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]) > 0.0


def test_hull_uses_only_the_first_n_points():
    # rows past n are ignored
    pts = np.array([[5, 5], [6, 5], [5, 6], [0, 0], [10, 0], [10, 10], [0, 10]], dtype=np.float64)
    out = np.empty((8, 2))
    m = convex_hull(pts, 3, out)
    assert m == 3
    assert polygon_area(out, m) == pytest.approx(0.5)


@pytest.mark.parametrize(
    "points, m_expected",
    [
        ([], 0),
        ([(3.0, 4.0)], 1),
        ([(3.0, 4.0)] * 5, 1),
        ([(1.0, 1.0), (2.0, 3.0)], 2),
        ([(1.0, 1.0), (2.0, 3.0), (1.0, 1.0), (2.0, 3.0)], 2),
        ([(0.0, 0.0), (1.0, 1.0), (2.0, 2.0), (3.0, 3.0), (1.5, 1.5)], 2),
        ([(2.0, 0.0), (2.0, 5.0), (2.0, 1.0)], 2),  # vertical: ties in x broken by y
        ([(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (1.0, 0.0), (1.0, 1.0), (0.0, 0.0)], 4),
    ],
)
def test_hull_degenerate(points, m_expected):
    pts = as_pts(points)
    m, hull, _ = hull_np(pts)
    assert m == m_expected
    if m_expected == 4:
        assert polygon_area(hull, m) == pytest.approx(4.0, rel=1e-15)
        assert {tuple(p) for p in hull.tolist()} == {(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)}
    else:
        assert polygon_area(hull, m) == 0.0
    if m == 2:
        ends = {tuple(p) for p in hull.tolist()}
        assert ends == {min(map(tuple, points)), max(map(tuple, points))}


def test_polygon_area_square_and_degenerate():
    sq = np.array([[0, 0], [3, 0], [3, 2], [0, 2]], dtype=np.float64)
    assert polygon_area(sq, 4) == 6.0
    assert polygon_area(sq[::-1].copy(), 4) == 6.0  # orientation-free
    assert polygon_area(sq, 2) == 0.0
    assert polygon_area(sq, 0) == 0.0


# ------------------------------------------------------------------------------------- clipping


@HYP
@given(st.lists(point, min_size=3, max_size=25), st.lists(point, min_size=3, max_size=25))
def test_clip_matches_shapely(pa, pb):
    a, b = as_pts(pa), as_pts(pb)
    ma, ha, _ = hull_np(a)
    mb, hb, _ = hull_np(b)
    cap = ma + mb + 2
    out, tmp = np.empty((cap, 2)), np.empty((cap, 2))
    mi = clip_convex(ha, ma, hb, mb, out, tmp)
    inter = polygon_area(out, mi)
    ref = ref_hull(a).intersection(ref_hull(b)).area
    assert close(inter, ref), (inter, ref)
    if ma < 3 or mb < 3:
        assert mi == 0


def test_clip_simple_squares():
    a = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], dtype=np.float64)
    b = a + 1.0
    out, tmp = np.empty((10, 2)), np.empty((10, 2))
    m = clip_convex(a, 4, b, 4, out, tmp)
    assert polygon_area(out, m) == pytest.approx(1.0, rel=1e-15)
    m = clip_convex(a, 4, a + 5.0, 4, out, tmp)  # disjoint
    assert m == 0
    tri = np.array([[0, 0], [1, 0], [0, 1]], dtype=np.float64)  # odd clip vertex count
    m = clip_convex(a, 4, tri, 3, out, tmp)
    assert polygon_area(out, m) == pytest.approx(0.5, rel=1e-15)
    m = clip_convex(tri, 3, a, 4, out, tmp)
    assert polygon_area(out, m) == pytest.approx(0.5, rel=1e-15)
    assert clip_convex(a, 2, b, 4, out, tmp) == 0


# ------------------------------------------------------------------------------------- swarm metrics


@HYP
@given(st.lists(st.tuples(point, st.integers(0, 1)), min_size=0, max_size=60))
def test_swarm_metrics_match_shapely(labelled):
    pos = as_pts([p for p, _ in labelled])
    swarm = np.array([s for _, s in labelled], dtype=np.int8)
    cov_a, cov_b, mix = metrics(pos, swarm)
    ha, hb = ref_hull(pos[swarm == 0]), ref_hull(pos[swarm == 1])
    assert close(cov_a, ha.area / ARENA)
    assert close(cov_b, hb.area / ARENA)
    inter = ha.intersection(hb).area if (ha.area > 0 and hb.area > 0) else 0.0
    union = ha.area + hb.area - inter
    ref_mix = inter / union if union > 0 else 0.0
    assert close(mix, ref_mix, abs_=1e-9), (mix, ref_mix)
    assert 0.0 <= mix <= 1.0


def test_swarm_metrics_cases():
    rng = np.random.default_rng(3)
    a = rng.uniform(1, 4, (30, 2))
    b_far = rng.uniform(6, 9, (30, 2))
    sw = np.r_[np.zeros(30), np.ones(30)].astype(np.int8)

    # Disjoint swarms.
    ca, cb, mix = metrics(np.r_[a, b_far], sw)
    assert mix == 0.0
    assert ca == pytest.approx(ConvexHull(a).volume / ARENA, rel=1e-12)
    assert cb == pytest.approx(ConvexHull(b_far).volume / ARENA, rel=1e-12)

    # Identical swarms (same positions, different order).
    ca, cb, mix = metrics(np.r_[a, a[::-1]], sw)
    assert ca == cb
    assert mix == pytest.approx(1.0, abs=1e-12)

    # Nested hulls: B strictly inside A.
    inner = 2.5 + 0.3 * (a - 2.5)
    ca, cb, mix = metrics(np.r_[a, inner], sw)
    assert mix == pytest.approx(cb / ca, rel=1e-12)
    assert cb == pytest.approx(0.09 * ca, rel=1e-12)

    # One swarm empty: coverage 0 and mixing 0.
    ca, cb, mix = metrics(a, np.zeros(30, dtype=np.int8))
    assert cb == 0.0 and mix == 0.0 and ca > 0.0
    # No robots at all.
    assert metrics(np.empty((0, 2)), np.empty(0, dtype=np.int8)) == (0.0, 0.0, 0.0)
    # Degenerate B (collinear, two, identical points).
    for b in (np.c_[np.linspace(1, 3, 30), np.linspace(1, 3, 30)], np.tile([[2.0, 2.0]], (30, 1))):
        ca, cb, mix = metrics(np.r_[a, b], sw)
        assert cb == 0.0 and mix == 0.0

    # Half-overlapping squares: inter 1, union 7 (area of each 4).
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, 1]], dtype=np.float64)
    ca, cb, mix = metrics(np.r_[sq, sq + 1.0], np.r_[np.zeros(5), np.ones(5)].astype(np.int8))
    assert (ca, cb) == (0.04, 0.04)
    assert mix == pytest.approx(1.0 / 7.0, rel=1e-14)


def test_scratch_too_small_raises():
    pos = np.zeros((5, 2))
    with pytest.raises(ValueError):
        swarm_hull_metrics(pos, np.zeros(5, dtype=np.int8), ARENA, np.empty((scratch_rows(5) - 1, 2)))


def test_scratch_is_reusable():
    rng = np.random.default_rng(7)
    n = 300  # 150 a swarm, above the insertion-sort threshold: exercises heapsort
    pos = rng.uniform(0, 10, (6, n, 2))
    pos[2] = np.round(pos[2])  # duplicates and collinear points
    swarm = (np.arange(n) % 2).astype(np.int8)
    fresh = [swarm_hull_metrics(pos[b], swarm, ARENA, make_scratch(n)) for b in range(6)]
    sc = make_scratch(n)
    sc[:] = np.nan  # garbage in the workspace must not matter
    for b in range(6):
        single = swarm_hull_metrics(pos[b], swarm, ARENA, sc)
        assert fresh[b] == single
        ha, hb = ref_hull(pos[b][swarm == 0]), ref_hull(pos[b][swarm == 1])
        assert close(single[0], ha.area / ARENA) and close(single[1], hb.area / ARENA)
        inter = ha.intersection(hb).area
        assert close(single[2], inter / ha.union(hb).area, abs_=1e-9)


@pytest.mark.parametrize("n", [0, 1, 2, 30, 127, 128, 129, 300])
def test_both_sorts_give_the_lexicographic_order(n):
    from swarmwall.metrics.hull import _INSERTION_MAX, _sort_rows

    assert 30 <= _INSERTION_MAX < 300  # both paths are met below
    rng = np.random.default_rng(n)
    pts = np.round(rng.uniform(0, 5, (n, 2)), 1)  # duplicates and equal x
    buf = pts.copy()
    _sort_rows(buf, n)
    assert np.array_equal(buf, pts[np.lexsort((pts[:, 1], pts[:, 0]))])


# ------------------------------------------------------------------------------------- settling


def test_settling_step_function():
    curve = np.r_[np.zeros(100), np.full(900, 0.5)]
    assert settling_time(curve) == 100
    # Band edges: values within tol of the level count as settled.
    curve2 = curve.copy()
    curve2[50:100] = 0.49
    assert settling_time(curve2) == 50
    curve2[50:100] = 0.47
    assert settling_time(curve2) == 100


def test_settling_constant_is_zero():
    assert settling_time(np.full(500, 0.3)) == 0
    assert settling_time(np.full(1, 0.3)) == 0


def test_settling_only_in_last_tail():
    # A ramp that only reaches its level inside the last 10%: L = mean of the last 100 values.
    t = np.arange(1000)
    curve = np.where(t < 900, t / 900 * 0.8, 0.8)
    # Ramp slope 0.8/900 per step; within 0.02 of 0.8 from step 900 - 0.02/(0.8/900) = 877.5.
    assert settling_time(curve) == 878
    # Oscillation that never settles: last value is outside the band -> T.
    osc = 0.5 + 0.1 * (-1.0) ** t
    assert settling_time(osc) == 1000


def test_settling_tail_rounding_and_errors():
    # ceil(0.1 * 15) = 2 tail values.
    curve = np.r_[np.zeros(13), [1.0, 0.0]]
    # L = 0.5, every value is 0.5 away: never settles.
    assert settling_time(curve) == 15
    with pytest.raises(ValueError):
        settling_time([])
    with pytest.raises(ValueError):
        settling_time([0.1, np.nan])


def test_settling_ci_noisy():
    rng = np.random.default_rng(11)
    t = np.arange(2000)
    base = 0.6 * (1.0 - np.exp(-t / 150.0))
    # Per-run noise 0.03: the mean curve's noise (0.003) and the bootstrap curves' (~0.003 * sqrt(2))
    # stay well inside the 0.02 band, so the last exit is decided by the trend, not by the noise.
    curves = base + rng.normal(0.0, 0.03, (100, 2000))
    point, lo, hi = settling_time_ci(curves, n_boot=300, seed=1)
    assert point == settling_time(curves.mean(axis=0))
    # It settles near where base enters the band,
    # 150 * ln(0.6 / 0.02) = 510 steps.
    assert 400 <= point <= 650
    assert lo <= point <= hi
    assert hi - lo < 300
    # Deterministic in the seed.
    assert settling_time_ci(curves, n_boot=300, seed=1) == (point, lo, hi)


def test_settling_ci_identical_rows():
    curves = np.tile(np.r_[np.zeros(40), np.full(160, 0.5)], (10, 1))
    assert settling_time_ci(curves, n_boot=50) == (40, 40.0, 40.0)


def test_bootstrap_mean_ci():
    rng = np.random.default_rng(5)
    v = rng.normal(2.0, 1.0, 400)
    mean, lo, hi = bootstrap_mean_ci(v, n_boot=2000, seed=0)
    assert mean == pytest.approx(v.mean())
    se = v.std(ddof=1) / np.sqrt(v.size)
    assert lo < mean < hi
    # Percentile interval ~ mean +- 1.96 se.
    assert hi - lo == pytest.approx(2 * 1.96 * se, rel=0.15)
    assert bootstrap_mean_ci(np.full(10, 3.0)) == (3.0, 3.0, 3.0)
    with pytest.raises(ValueError):
        bootstrap_mean_ci([])
    with pytest.raises(ValueError):
        bootstrap_mean_ci([1.0, 2.0], level=1.5)


def test_settled_level_is_the_tail_of_steps_1_to_T():
    # steps 0..T with T = 20: step 0 is the layout and never counts
    x = np.arange(21.0)[None, :].repeat(2, axis=0)
    assert settled_level(x, 0.1).tolist() == [19.5, 19.5]  # ceil(0.1 * 20) = 2 steps: 19, 20
    assert settled_level(x, 1.0)[0] == np.arange(1.0, 21.0).mean()  # the whole run, without step 0
    assert settled_level(np.arange(16.0)[None], 0.1)[0] == 14.5  # T = 15: ceil(1.5) = 2 steps
    assert settled_level(np.array([[0.3]]), 0.5)[0] == 0.3  # T = 0: the one stored value
    v = np.stack([x, 2 * x], axis=-1)  # (R, T + 1, M): the step axis is axis 1
    assert settled_level(v, 0.1).tolist() == [[19.5, 39.0], [19.5, 39.0]]


def test_settling_time_measures_against_the_settled_level():
    # T = 10, tail 0.1: the level is step 10's value alone (0.51); counting step 0 as well
    # (ceil(0.1 * 11) = 2 values) it would be 0.49, and step 9 would be inside the band
    curve = np.array([0.0] * 9 + [0.47, 0.51])
    assert settling_time(curve, tol=0.02, tail=0.1) == 10

