"""Uniform grid (cell list) over one replication row, for neighbour searches that cost O(N).

The arena [0, L]^2 is cut into ``nc x nc`` square cells of side ``cell`` (``nc = int(L / cell) + 1``,
so every point of the arena has a cell). Robots are bucketed by a counting sort, so within a cell
they appear in increasing index order. A point outside the arena (possible in the middle of an
overlap sweep) is put in the nearest border cell: cell coordinates are ``clamp(floor(x / cell))``,
which is monotone and moves two points at most one cell apart when they are less than ``cell``
apart, so a 3 x 3 block search still finds every pair closer than ``cell``.

Every search here returns exactly what the brute-force double loop returns, in the same order: the
K nearest are the K smallest by (squared distance, index), and pairs are visited in increasing
(i, j) order where the order matters (overlap resolution).

Arrays: ``start`` (nc * nc + 1,) int64 offsets into ``items`` (N,) int64 robot indices, cell c =
cy * nc + cx holding ``items[start[c]:start[c + 1]]`` (so a run of cells along x is one contiguous
run of ``items``); ``cellx``/``celly`` (N,) int64 each robot's cell coordinates.

Users: ``world.sensing`` (the K nearest within UWB range), ``world.physics`` (overlap resolution,
via ``physics.resolve_overlaps_grid``) and ``metrics.extra``, each from ``world.grid_min`` robots.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Bounds on distances to unsearched cells are shrunk by this relative amount before they are used
# to stop a search, so rounding in ``floor(x / cell)`` can never hide a closer robot.
_SAFE = 1e-9


# No grid has more cells per side than this: coordinates beyond go to the border cells, which
# keeps every search exact (see the module docstring) and bounds the (nc * nc + 1,) offsets.
MAX_SIDE = 4096


@njit(cache=True)
def grid_size(arena, cell):
    """Cells per side for cells of side ``cell`` covering [0, arena], in 1..``MAX_SIDE`` (also for
    an infinite, nan or negative extent, whose float-to-int conversion would be undefined)."""
    q = arena / cell
    if q < 0.0:
        return 1
    if not q < MAX_SIDE - 1:
        return MAX_SIDE
    return int(q) + 1


@njit(cache=True)
def min_cell_side(arena, n):
    """The smallest cell side worth using for N robots: at most ~16 N cells, whatever the radii."""
    return arena / (4.0 * np.sqrt(n) + 1.0)


@njit(inline="always", cache=True)
def cell_coord(x, cell, nc):
    # clamped as a float: converting a huge or nan quotient to int is undefined
    q = np.floor(x / cell)
    if not q >= 0.0:
        return 0
    if q >= nc:
        return nc - 1
    return int(q)


@njit(cache=True)
def build(pos, b, cell, nc, start, items, cellx, celly):
    """Bucket the robots of row ``b`` of ``pos`` (B, N, 2); fills ``start``, ``items``, ``cellx``, ``celly``."""
    n = pos.shape[1]
    ncell = nc * nc
    for c in range(ncell + 1):
        start[c] = 0
    for i in range(n):
        cx = cell_coord(pos[b, i, 0], cell, nc)
        cy = cell_coord(pos[b, i, 1], cell, nc)
        cellx[i] = cx
        celly[i] = cy
        start[cy * nc + cx + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    # fill in index order, using start[c] as the cursor of cell c; afterwards start[c] is the end of
    # cell c, so shift back by one cell
    for i in range(n):
        c = celly[i] * nc + cellx[i]
        items[start[c]] = i
        start[c] += 1
    for c in range(ncell, 0, -1):
        start[c] = start[c - 1]
    start[0] = 0


@njit(cache=True)
def make_grid(pos, b, cell, nc):
    """Allocate and build the grid of row ``b``: (start, items, cellx, celly)."""
    n = pos.shape[1]
    start = np.empty(nc * nc + 1, np.int64)
    items = np.empty(n, np.int64)
    cellx = np.empty(n, np.int64)
    celly = np.empty(n, np.int64)
    build(pos, b, cell, nc, start, items, cellx, celly)
    return start, items, cellx, celly


@njit(cache=True)
def make(pos, b, cell):
    """The search grid of row ``b``, cells of side ``cell`` from the origin up to the largest
    coordinate of the row (so it needs no arena size): the tuple
    (start, items, cellx, celly, px, py, cell, nc) that ``knn`` takes, ``px``/``py`` (N,) being the
    coordinates in ``items`` order, so that scans of consecutive cells read contiguous memory."""
    n = pos.shape[1]
    hi = 0.0
    for i in range(n):
        hi = max(hi, pos[b, i, 0], pos[b, i, 1])
    nc = grid_size(hi, cell)
    start, items, cellx, celly = make_grid(pos, b, cell, nc)
    px = np.empty(n)
    py = np.empty(n)
    for t in range(n):
        px[t] = pos[b, items[t], 0]
        py[t] = pos[b, items[t], 1]
    return start, items, cellx, celly, px, py, cell, nc


@njit(inline="always", cache=True)
def insert_topk(best_d2, best_j, cnt, k, d2, j):
    """Insert (d2, j) into the sorted top-k lists (lexicographic order); returns the new count."""
    if cnt == k:
        last = best_d2[k - 1]
        if d2 > last or (d2 == last and j > best_j[k - 1]):
            return cnt
        s = k - 1
    else:
        s = cnt
        cnt += 1
    while s > 0 and (best_d2[s - 1] > d2 or (best_d2[s - 1] == d2 and best_j[s - 1] > j)):
        best_d2[s] = best_d2[s - 1]
        best_j[s] = best_j[s - 1]
        s -= 1
    best_d2[s] = d2
    best_j[s] = j
    return cnt


@njit(inline="always", cache=True)
def _ring_bound(x, y, cx, cy, r, cell, nc):
    """Lower bound on the distance from (x, y) in cell (cx, cy) to any point of a cell outside the
    (2r + 1)^2 block around it; inf when the block covers the whole grid."""
    bound = np.inf
    if cx - r > 0:
        bound = min(bound, x - (cx - r) * cell)
    if cx + r < nc - 1:
        bound = min(bound, (cx + r + 1) * cell - x)
    if cy - r > 0:
        bound = min(bound, y - (cy - r) * cell)
    if cy + r < nc - 1:
        bound = min(bound, (cy + r + 1) * cell - y)
    if bound == np.inf:
        return bound
    return max(0.0, bound * (1.0 - _SAFE) - _SAFE * cell)


@njit(cache=True)
def knn(pos, b, i, g, r2max, swarm, which, best_d2, best_j):
    """The K = len(best_d2) nearest robots j != i of row ``b`` with squared distance < ``r2max``,
    sorted by (squared distance, index); only robots with ``swarm[j] != swarm[i]`` when ``which`` is 0,
    any robot when ``which`` is -1. ``g`` is ``make``'s grid of the row. Fills ``best_d2``/``best_j``
    and returns how many were found.

    Squared distances are computed exactly as the brute-force loops do, ``dx*dx + dy*dy`` with
    ``dx = x_j - x_i``, so equal inputs give bit-equal outputs."""
    return knn_from(pos, b, i, g, r2max, swarm, which, best_d2, best_j, 0)


@njit(cache=True)
def knn_from(pos, b, i, g, r2max, swarm, which, best_d2, best_j, r0):
    """``knn`` that skips the rings of cells closer than ``r0`` (the caller knows they hold no
    candidate, e.g. from a distance transform)."""
    start, items, cellx, celly, px, py, cell, nc = g
    k = best_d2.shape[0]
    xi = pos[b, i, 0]
    yi = pos[b, i, 1]
    cx = cellx[i]
    cy = celly[i]
    si = swarm[i]
    cnt = 0
    worst = r2max  # a candidate must beat this: r2max until K are found, then the K-th best
    r = r0
    while True:
        x0 = max(0, cx - r)
        x1 = min(nc - 1, cx + r)
        for gy in range(max(0, cy - r), min(nc - 1, cy + r) + 1):
            row = gy * nc
            # the ring's cells in this row as runs of consecutive cells, which are consecutive in
            # ``items``: the whole row span on the ring's top and bottom, its two ends in between
            if gy == cy - r or gy == cy + r:
                runs = ((start[row + x0], start[row + x1 + 1]), (0, 0))
            else:
                lo = (start[row + cx - r], start[row + cx - r + 1]) if cx - r >= 0 else (0, 0)
                hi = (start[row + cx + r], start[row + cx + r + 1]) if cx + r < nc else (0, 0)
                runs = (lo, hi)
            for run in runs:
                for t in range(run[0], run[1]):
                    dx = px[t] - xi
                    dy = py[t] - yi
                    d2 = dx * dx + dy * dy
                    if d2 > worst or (d2 == worst and cnt < k):
                        continue
                    j = items[t]
                    if j == i or (which == 0 and swarm[j] == si):
                        continue
                    cnt = insert_topk(best_d2, best_j, cnt, k, d2, j)
                    if cnt == k:
                        worst = best_d2[k - 1]
        bound = _ring_bound(xi, yi, cx, cy, r, cell, nc)
        if bound == np.inf:
            return cnt
        b2 = bound * bound
        if b2 >= r2max or (cnt == k and b2 > best_d2[k - 1]):
            return cnt
        r += 1
