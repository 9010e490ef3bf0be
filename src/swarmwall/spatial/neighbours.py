"""Verlet candidate lists for sensing: the robots near each robot, reused over many steps.

A list built from positions ``ref`` holds, for every robot i, every robot j != i closer than
``uwb_range + skin`` at build time. A pair's distance changes by at most the sum of the two robots'
displacements, so while the two largest displacements since the build (measured from the actual
positions, which include overlap pushes and wall clamps) sum to less than ``skin``, every robot now
within the UWB range is in the list: the K nearest in range chosen from the list are exactly the K
nearest in range among all robots. Otherwise the list is rebuilt first.

Each robot's candidates are kept sorted by (squared distance, index) of the current positions: the
order changes little from one step to the next, so re-sorting by insertion is cheap, and the K
nearest are then the first K candidates in range. Squared distances are computed exactly as the
brute-force search does (``dx*dx + dy*dy`` with ``dx = x_j - x_i``), so the choice is bit-equal.

Arrays (one row): ``start`` (N + 1,) int64 offsets into ``items`` (C,) int64 candidate indices and
``d2`` (C,) float64 their squared distances at the last sort; robot i's candidates are
``items[start[i]:start[i + 1]]``; ``ref`` (N, 2) the positions the list was built from.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from swarmwall.spatial import cell_list

# Extra reach of a list beyond the UWB range, m. Numerical only (the choice of neighbours is exact
# whatever it is): wider lists are rebuilt less often but hold more candidates to re-sort.
SKIN = 0.4
# The build radius is widened by this relative amount, so that rounding in distances and
# displacements can never leave out a robot the exact bound says must be in the list.
_SLACK = 1e-9


@njit(cache=True)
def build_radius2(p, skin):
    r = (p.uwb_range + skin) * (1.0 + _SLACK)
    return r * r


@njit(cache=True)
def needs_rebuild(pos, b, ref, skin):
    """True when the two largest displacements of row ``b`` since ``ref`` (N, 2) sum to ``skin``
    or more (then a pair may have crossed from outside the list's reach into the UWB range)."""
    m1 = 0.0
    m2 = 0.0
    for i in range(pos.shape[1]):
        dx = pos[b, i, 0] - ref[i, 0]
        dy = pos[b, i, 1] - ref[i, 1]
        e = dx * dx + dy * dy
        if e > m1:
            m2 = m1
            m1 = e
        elif e > m2:
            m2 = e
    return (np.sqrt(m1) + np.sqrt(m2)) * (1.0 + _SLACK) >= skin


@njit(cache=True)
def _pairs_brute(pos, b, rc2, counts, start, items):
    """Every pair closer than sqrt(rc2), from one pass over all pairs: counted into ``counts`` (N,)
    when ``items`` is empty, else written to ``items`` from the offsets ``start``."""
    n = pos.shape[1]
    fill = items.shape[0] > 0
    cur = start[:n].copy() if fill else counts
    if not fill:
        cur[:] = 0
    for i in range(n):
        xi = pos[b, i, 0]
        yi = pos[b, i, 1]
        for j in range(i + 1, n):
            dx = pos[b, j, 0] - xi
            dy = pos[b, j, 1] - yi
            if dx * dx + dy * dy < rc2:
                if fill:
                    items[cur[i]] = j
                    items[cur[j]] = i
                cur[i] += 1
                cur[j] += 1


@njit(inline="always", cache=True)
def _scan_block(pos, b, i, g, rc2, items, out):
    """Robots j != i in the 3 x 3 cells around i closer than sqrt(rc2); written from ``items[out]``
    when ``items`` has room (``out >= 0``); returns how many."""
    start, gitems, cellx, celly, px, py, cell, nc = g
    xi = pos[b, i, 0]
    yi = pos[b, i, 1]
    cx = cellx[i]
    cy = celly[i]
    m = 0
    for gy in range(max(0, cy - 1), min(nc - 1, cy + 1) + 1):
        row = gy * nc
        for t in range(start[row + max(0, cx - 1)], start[row + min(nc - 1, cx + 1) + 1]):
            dx = px[t] - xi
            dy = py[t] - yi
            j = gitems[t]
            if j != i and dx * dx + dy * dy < rc2:
                if out >= 0:
                    items[out + m] = j
                m += 1
    return m


@njit(cache=True)
def _list_grid(pos, b, rc2):
    # cells at least as wide as the list's reach, so the 3 x 3 block around a robot holds its list
    return cell_list.make(pos, b, np.sqrt(rc2) * (1.0 + _SLACK))


@njit(cache=True)
def _offsets(counts):
    """(n + 1,) int64 start of each robot's candidates in the flat list: the running sum of ``counts``."""
    n = counts.shape[0]
    start = np.empty(n + 1, np.int64)
    start[0] = 0
    for i in range(n):
        start[i + 1] = start[i] + counts[i]
    return start


@njit(cache=True)
def build(pos, b, p, skin, ref):
    """The candidate lists of row ``b``: (start, items, d2), unsorted (``d2`` is scratch until the
    first ``sort_robot``). Copies the row's positions into ``ref``."""
    n = pos.shape[1]
    rc2 = build_radius2(p, skin)
    counts = np.empty(n, np.int64)
    empty = np.empty(0, np.int64)
    if n < p.grid_min:
        _pairs_brute(pos, b, rc2, counts, counts, empty)
    else:
        g = _list_grid(pos, b, rc2)
        for i in range(n):
            counts[i] = _scan_block(pos, b, i, g, rc2, empty, -1)
    start = _offsets(counts)
    items = np.empty(start[n], np.int64)
    if n < p.grid_min:
        if start[n] > 0:
            _pairs_brute(pos, b, rc2, counts, start, items)
    else:
        for i in range(n):
            _scan_block(pos, b, i, g, rc2, items, start[i])
    for i in range(n):
        ref[i, 0] = pos[b, i, 0]
        ref[i, 1] = pos[b, i, 1]
    return start, items, np.empty(start[n])


@njit(parallel=True, cache=True)
def build_wide(pos, b, p, skin, ref):
    """``build`` for many robots, parallel over robots (the same lists, candidates possibly in
    another order, which the sort makes irrelevant)."""
    n = pos.shape[1]
    rc2 = build_radius2(p, skin)
    g = _list_grid(pos, b, rc2)
    counts = np.empty(n, np.int64)
    empty = np.empty(0, np.int64)
    for i_ in prange(n):
        i = np.int64(i_)  # prange's index is uint64: as int64, one compiled signature serves both loop kinds
        counts[i] = _scan_block(pos, b, i, g, rc2, empty, -1)
    start = _offsets(counts)
    items = np.empty(start[n], np.int64)
    for i_ in prange(n):
        i = np.int64(i_)  # prange's index is uint64: as int64, one compiled signature serves both loop kinds
        _scan_block(pos, b, i, g, rc2, items, start[i])
        ref[i, 0] = pos[b, i, 0]
        ref[i, 1] = pos[b, i, 1]
    return start, items, np.empty(start[n])


@njit(inline="always", cache=True, error_model="numpy")
def sort_robot(pos, b, i, start, items, d2, r2, best_d2, best_j):
    """Re-sort robot ``i``'s candidates by (squared distance, index) at the current positions and
    copy the first K = len(best_d2) of them closer than sqrt(r2) into ``best_d2``/``best_j``;
    returns how many (what ``cell_list.knn`` returns for the same positions)."""
    # every index here is >= 0: as unsigned ones, numba leaves out its negative-index fix-up, which
    # was most of this loop's instructions (docs/benchmarks.md)
    bu = np.uint64(b)
    xi = pos[bu, np.uint64(i), 0]
    yi = pos[bu, np.uint64(i), 1]
    lo = start[np.uint64(i)]
    hi = start[np.uint64(i + 1)]
    for t in range(lo, hi):
        j = items[np.uint64(t)]
        ju = np.uint64(j)
        dx = pos[bu, ju, 0] - xi
        dy = pos[bu, ju, 1] - yi
        e = dx * dx + dy * dy
        s = t
        while s > lo:
            sm = np.uint64(s - 1)
            if not (d2[sm] > e or (d2[sm] == e and items[sm] > j)):
                break
            d2[np.uint64(s)] = d2[sm]
            items[np.uint64(s)] = items[sm]
            s -= 1
        d2[np.uint64(s)] = e
        items[np.uint64(s)] = j
    k = best_d2.shape[0]
    cnt = 0
    for t in range(lo, min(hi, lo + k)):
        if d2[np.uint64(t)] >= r2:
            break
        best_d2[cnt] = d2[np.uint64(t)]
        best_j[cnt] = items[np.uint64(t)]
        cnt += 1
    return cnt
