"""Convex-hull metrics (MODEL.md, "Metrics"): coverage of each swarm and the mixing ratio.

All kernels are ``@njit(cache=True)``, float64, serial, and allocate nothing, so a parallel step
kernel can call them once per replication inside its ``prange`` loop.

Scratch calling convention for :func:`swarm_hull_metrics`
---------------------------------------------------------
The workspace is ONE C-contiguous float64 array of shape ``(scratch_rows(N), 2)`` where ``N`` is the
total number of robots (both swarms). Get it from ``make_scratch(N)`` (jitted, so it works from Python
and from inside a numba kernel), or preallocate a whole batch in Python with
``np.empty((B, scratch_rows(N), 2))`` and pass ``scratch[b]``. Its contents are garbage between calls;
it only has to be private to one thread. Row layout (``N`` = ``pos.shape[0]``):

- ``[0, N+2)``        hull of swarm A (CCW vertices),
- ``[N+2, 2N+4)``     hull of swarm B,
- ``[2N+4, 3N+12)``   first the sort buffer of a swarm's points, then the clipping output,
- ``[3N+12, 4N+20)``  clipping ping-pong buffer.

Clipping capacity: the intersection of two convex polygons has at most ``mA + mB <= N`` vertices and
every Sutherland-Hodgman pass adds at most one vertex, so ``N + 8`` rows leave room for rounding.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Up to this many points insertion sort beats heapsort (whose branches are mispredicted about half
# the time); above it heapsort keeps the sort O(n log n) for large swarms (docs/benchmarks.md).
_INSERTION_MAX = 128


@njit(cache=True, inline="always")
def _cross(ox, oy, ax, ay, bx, by):
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


@njit(cache=True, inline="always")
def _less(ax, ay, bx, by):
    return ax < bx or (ax == bx and ay < by)


# ---------------------------------------------------------------------------------------------
# Sorting: exact lexicographic (x, then y) order. Equal keys are identical points, so stability
# does not matter and duplicates are harmless.


@njit(cache=True)
def _sift_rows(buf, start, end):
    root = start
    while True:
        child = 2 * root + 1
        if child >= end:
            return
        if child + 1 < end and _less(buf[child, 0], buf[child, 1], buf[child + 1, 0], buf[child + 1, 1]):
            child += 1
        if _less(buf[root, 0], buf[root, 1], buf[child, 0], buf[child, 1]):
            tx = buf[root, 0]
            ty = buf[root, 1]
            buf[root, 0] = buf[child, 0]
            buf[root, 1] = buf[child, 1]
            buf[child, 0] = tx
            buf[child, 1] = ty
            root = child
        else:
            return


@njit(cache=True)
def _sort_rows(buf, n):
    """Sort rows ``buf[:n]`` (points) in place, lexicographically ascending."""
    if n <= _INSERTION_MAX:
        for i in range(1, n):
            kx = buf[i, 0]
            ky = buf[i, 1]
            j = i - 1
            while j >= 0 and _less(kx, ky, buf[j, 0], buf[j, 1]):
                buf[j + 1, 0] = buf[j, 0]
                buf[j + 1, 1] = buf[j, 1]
                j -= 1
            buf[j + 1, 0] = kx
            buf[j + 1, 1] = ky
        return
    for start in range(n // 2 - 1, -1, -1):
        _sift_rows(buf, start, n)
    for end in range(n - 1, 0, -1):
        for c in range(2):
            t = buf[0, c]
            buf[0, c] = buf[end, c]
            buf[end, c] = t
        _sift_rows(buf, 0, end)


# ---------------------------------------------------------------------------------------------
# Andrew's monotone chain. Popping on cross <= 0 drops collinear points and duplicates, so a result
# with m >= 3 is a strictly convex CCW polygon. The chain never holds more than n + 1 points (the
# lower hull and the upper hull of any suffix share at most their two end points), so ``out`` needs
# n + 1 rows.


@njit(cache=True, inline="always")
def _finish(out, k):
    m = k - 1  # the last point pushed repeats the first
    if m == 2 and out[0, 0] == out[1, 0] and out[0, 1] == out[1, 1]:
        m = 1
    return m


@njit(cache=True)
def _chain_rows(buf, n, out):
    """Hull of the lexicographically sorted points ``buf[:n]`` into ``out``; returns m."""
    if n == 0:
        return 0
    if n == 1:
        out[0, 0] = buf[0, 0]
        out[0, 1] = buf[0, 1]
        return 1
    k = 0
    for i in range(n):
        px = buf[i, 0]
        py = buf[i, 1]
        while k >= 2 and _cross(out[k - 2, 0], out[k - 2, 1], out[k - 1, 0], out[k - 1, 1], px, py) <= 0.0:
            k -= 1
        out[k, 0] = px
        out[k, 1] = py
        k += 1
    lower = k + 1
    # The n + 1 bound holds for exact orientations; rounded ones (nearly collinear points) or nan
    # coordinates can keep a point in both chains, so the chain is also capped at ``out``'s rows.
    cap = out.shape[0]
    for i in range(n - 2, -1, -1):
        px = buf[i, 0]
        py = buf[i, 1]
        while (
            k >= lower and _cross(out[k - 2, 0], out[k - 2, 1], out[k - 1, 0], out[k - 1, 1], px, py) <= 0.0
        ):
            k -= 1
        if k >= cap:
            break
        out[k, 0] = px
        out[k, 1] = py
        k += 1
    return _finish(out, k)


@njit(cache=True)
def convex_hull(buf, n, out):
    """Convex hull of the points ``buf[:n]`` (Andrew's monotone chain).

    Parameters
    ----------
    buf : (>= n, 2) float64
        The points. **Side effect:** ``buf[:n]`` is sorted in place into lexicographic (x, then y)
        order; it is the only sort workspace. Rows past ``n`` are not read.
    n : int
        Number of points to use.
    out : (>= n + 1, 2) float64
        Receives the hull vertices, counter-clockwise, first vertex not repeated.

    Returns
    -------
    m : int
        Number of hull vertices: 0 (no points), 1 (all identical), 2 (all collinear: the two
        extreme points) or >= 3 (collinear points on edges are dropped).
    """
    _sort_rows(buf, n)
    return _chain_rows(buf, n, out)


@njit(cache=True)
def polygon_area(poly, m):
    """Absolute shoelace area of the polygon ``poly[:m]`` ((>= m, 2) float64); 0 if ``m < 3``."""
    if m < 3:
        return 0.0
    # Relative to the first vertex: the products stay small, so there is less cancellation.
    x0 = poly[0, 0]
    y0 = poly[0, 1]
    s = 0.0
    for i in range(1, m - 1):
        s += (poly[i, 0] - x0) * (poly[i + 1, 1] - y0) - (poly[i, 1] - y0) * (poly[i + 1, 0] - x0)
    return abs(0.5 * s)


@njit(cache=True)
def clip_convex(subject, ms, clip, mc, out, tmp):
    """Sutherland-Hodgman intersection of two convex CCW polygons.

    Parameters
    ----------
    subject : (>= ms, 2) float64
        Convex polygon, CCW, first vertex not repeated.
    clip : (>= mc, 2) float64
        Convex polygon, CCW, first vertex not repeated.
    out, tmp : (cap, 2) float64
        ``out`` receives the intersection (CCW); ``tmp`` is scratch. Both must have at least
        ``ms + mc + 2`` rows and must not alias the inputs or each other. Should rounding ever
        produce more vertices than the capacity (the smaller of the two), extra vertices are dropped
        rather than written out of bounds.

    Returns
    -------
    m : int
        Vertex count of the intersection in ``out``; 0 when it is empty (or has fewer than 3
        vertices) or when either input has fewer than 3 vertices. Touching polygons may give a
        zero-area result with m >= 3.
    """
    if ms < 3 or mc < 3:
        return 0
    cap = min(out.shape[0], tmp.shape[0])
    # Ping-pong so that the last pass writes into ``out``: the first pass's target depends on the
    # parity of mc.
    if mc % 2 == 1:
        src = tmp
        dst = out
    else:
        src = out
        dst = tmp
    n = min(ms, cap)
    for i in range(n):
        src[i, 0] = subject[i, 0]
        src[i, 1] = subject[i, 1]
    for e in range(mc):
        ax = clip[e, 0]
        ay = clip[e, 1]
        e1 = e + 1 if e + 1 < mc else 0
        ex = clip[e1, 0] - ax
        ey = clip[e1, 1] - ay
        k = 0
        px = src[n - 1, 0]
        py = src[n - 1, 1]
        sp = ex * (py - ay) - ey * (px - ax)
        for i in range(n):
            cx = src[i, 0]
            cy = src[i, 1]
            sc = ex * (cy - ay) - ey * (cx - ax)
            # A crossing strictly from one side to the other adds the intersection point; a vertex
            # exactly on the edge line is kept as itself, so no duplicate is made.
            if (sc > 0.0 and sp < 0.0) or (sc < 0.0 and sp > 0.0):
                if k < cap:
                    t = sp / (sp - sc)
                    dst[k, 0] = px + t * (cx - px)
                    dst[k, 1] = py + t * (cy - py)
                    k += 1
            if sc >= 0.0 and k < cap:
                dst[k, 0] = cx
                dst[k, 1] = cy
                k += 1
            px = cx
            py = cy
            sp = sc
        n = k
        if n < 3:
            return 0
        t_arr = src
        src = dst
        dst = t_arr
    return n


# ---------------------------------------------------------------------------------------------


@njit(cache=True)
def scratch_rows(n_robots):
    """Rows of the (rows, 2) float64 workspace that :func:`swarm_hull_metrics` needs for N robots."""
    return 4 * n_robots + 20


@njit(cache=True)
def make_scratch(n_robots):
    """Workspace for :func:`swarm_hull_metrics`: float64 array (scratch_rows(n_robots), 2).

    Jitted, so a numba kernel may call it too (once per replication, outside the step loop)."""
    return np.empty((scratch_rows(n_robots), 2), dtype=np.float64)


@njit(cache=True)
def _swarm_hull(pos, swarm, label, buf, out):
    n = 0
    for i in range(pos.shape[0]):
        if swarm[i] == label:
            buf[n, 0] = pos[i, 0]
            buf[n, 1] = pos[i, 1]
            n += 1
    _sort_rows(buf, n)
    return _chain_rows(buf, n, out)


@njit(cache=True)
def swarm_hull_metrics(pos, swarm, arena_area, scratch):
    """Coverage of both swarms and their mixing ratio, from true positions.

    Parameters
    ----------
    pos : (N, 2) float64
        Robot centres, both swarms.
    swarm : (N,) int8
        0 = swarm A, 1 = swarm B (other values belong to neither).
    arena_area : float
        Arena area, the denominator of coverage.
    scratch : (>= scratch_rows(N), 2) float64
        Workspace from ``make_scratch(N)`` (see the module docstring); private to the calling thread.

    Returns
    -------
    (cov_a, cov_b, mixing) : floats in [0, 1]
        ``cov_S = area(hull_S) / arena_area`` (0 if the hull is degenerate);
        ``mixing = area(hull_A & hull_B) / area(hull_A | hull_B)`` with the union area
        ``aA + aB - inter``; 0 if the union is empty.
    """
    n_all = pos.shape[0]
    if scratch.shape[0] < scratch_rows(n_all) or scratch.shape[1] < 2:
        raise ValueError("scratch too small: use make_scratch(n_robots)")
    h = n_all + 2
    hull_a = scratch[0:h]
    hull_b = scratch[h : 2 * h]
    c0 = 2 * h
    c1 = c0 + n_all + 8
    buf_out = scratch[c0:c1]
    buf_tmp = scratch[c1 : c1 + n_all + 8]
    ma = _swarm_hull(pos, swarm, 0, buf_out, hull_a)
    mb = _swarm_hull(pos, swarm, 1, buf_out, hull_b)
    aa = polygon_area(hull_a, ma)
    ab = polygon_area(hull_b, mb)
    inter = 0.0
    if aa > 0.0 and ab > 0.0:
        mi = clip_convex(hull_a, ma, hull_b, mb, buf_out, buf_tmp)
        inter = polygon_area(buf_out, mi)
        # Rounding must not make the intersection exceed either polygon (mixing > 1).
        inter = min(inter, aa, ab)
    union = aa + ab - inter
    mixing = inter / union if union > 0.0 else 0.0
    return aa / arena_area, ab / arena_area, mixing


# ---------------------------------------------------------------------------------------------
# More than two swarms (``world.swarm_sizes``): the hull of every swarm and the IoU of every pair.


@njit(cache=True)
def pair_scratch_rows(n_robots, n_swarms):
    """Rows of the (rows, 2) float64 workspace of :func:`swarm_pair_metrics`: one hull of
    ``n_robots + 2`` rows per swarm, then the clipping output and ping-pong buffers. For two swarms
    it equals :func:`scratch_rows`."""
    return n_swarms * (n_robots + 2) + 2 * (n_robots + 8)


@njit(cache=True)
def make_pair_scratch(n_robots, n_swarms):
    """Workspace for :func:`swarm_pair_metrics`: float64 array (pair_scratch_rows(...), 2)."""
    return np.empty((pair_scratch_rows(n_robots, n_swarms), 2), dtype=np.float64)


@njit(cache=True)
def swarm_pair_metrics(pos, swarm, n_swarms, arena_area, scratch, cov, mix):
    """Coverage of each of S swarms and the mixing ratio (hull IoU) of each pair, from true positions.

    Parameters
    ----------
    pos : (N, 2) float64
        Robot centres.
    swarm : (N,) int8
        Swarm id of each robot, 0..S-1.
    n_swarms : int
        S.
    arena_area : float
        The denominator of coverage.
    scratch : (>= pair_scratch_rows(N, S), 2) float64
        Workspace from ``make_pair_scratch(N, S)``; private to the calling thread.
    cov : (S,) float64
        Receives ``area(hull_s) / arena_area`` (0 if the hull is degenerate).
    mix : (S, S) float64
        Receives, for s != t, ``area(hull_s & hull_t) / area(hull_s | hull_t)`` (0 if the union is
        empty), each pair computed exactly as :func:`swarm_hull_metrics` computes A and B; -1 where
        s or t has no robot (an absent swarm) and on the diagonal.
    """
    n_all = pos.shape[0]
    if scratch.shape[0] < pair_scratch_rows(n_all, n_swarms) or scratch.shape[1] < 2:
        raise ValueError("scratch too small: use make_pair_scratch(n_robots, n_swarms)")
    h = n_all + 2
    c0 = n_swarms * h
    c1 = c0 + n_all + 8
    buf_out = scratch[c0:c1]
    buf_tmp = scratch[c1 : c1 + n_all + 8]
    # (S,) swarm sizes, hull vertex counts and hull areas: S <= 4 numbers each, on the stack
    present = np.zeros(n_swarms, np.int64)
    for i in range(n_all):
        present[swarm[i]] += 1
    m = np.zeros(n_swarms, np.int64)
    area = np.zeros(n_swarms)
    for s in range(n_swarms):
        m[s] = _swarm_hull(pos, swarm, s, buf_out, scratch[s * h : (s + 1) * h])
        area[s] = polygon_area(scratch[s * h : (s + 1) * h], m[s])
        cov[s] = area[s] / arena_area
    for s in range(n_swarms):
        mix[s, s] = -1.0
        for t in range(s + 1, n_swarms):
            if present[s] == 0 or present[t] == 0:
                mix[s, t] = -1.0
                mix[t, s] = -1.0
                continue
            inter = 0.0
            if area[s] > 0.0 and area[t] > 0.0:
                mi = clip_convex(scratch[s * h : (s + 1) * h], m[s], scratch[t * h : (t + 1) * h], m[t],
                                 buf_out, buf_tmp)
                inter = polygon_area(buf_out, mi)
                inter = min(inter, area[s], area[t])
            union = area[s] + area[t] - inter
            mix[s, t] = inter / union if union > 0.0 else 0.0
            mix[t, s] = mix[s, t]


@njit(cache=True)
def mixing_summary(mix, n_swarms):
    """(mean, max) of the mixing ratio over the pairs s < t of present swarms (``mix[s, t] >= 0``,
    from :func:`swarm_pair_metrics`); (0, 0) when fewer than two swarms are present. With two
    present swarms both equal their mixing ratio exactly."""
    total = 0.0
    top = 0.0
    pairs = 0
    for s in range(n_swarms):
        for t in range(s + 1, n_swarms):
            if mix[s, t] >= 0.0:
                total += mix[s, t]
                top = max(top, mix[s, t])
                pairs += 1
    return (total / pairs if pairs > 0 else 0.0), top
