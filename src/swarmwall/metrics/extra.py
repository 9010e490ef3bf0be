"""Segregation and wall metrics beyond the paper's, from true positions, per replication row.

All run on one cell list per row (``spatial.cell_list``), so each costs O(N) per step, and all are exact:
the tests compare them with direct NumPy/SciPy computations.

- ``hull_overlap``: the Santos et al. hull-intersection sum, sum over pairs of swarms of
  area(hull_S intersect hull_T); with two swarms it is area(hull_A intersect hull_B), reported as a
  fraction of the arena area (like coverage). Computed from the hull metrics:
  with I the intersection and U the union, mixing = I / U and U = |A| + |B| - I give
  I = mixing (cov_A + cov_B) / (1 + mixing); with more swarms, the same per pair of present swarms,
  summed (``hull_overlap_pairs``).
- ``n_clusters``: connected components of the graph linking same-swarm robots whose centres are
  closer than ``cluster_dist`` (single linkage), all swarms together; S when each of the S swarms is
  one compact group.
- ``knn_same``: the mean, over robots, of the fraction of nestmates among the robot's ``knn`` nearest
  robots (ties by lower index, as the sensing does); 0.5 for well-mixed equal swarms, 1 when segregated.
- ``n_contacts``: cross-swarm pairs whose centres are closer than 2 radius + ``contact_tol`` (bodies
  touching: after overlap resolution touching bodies sit at 2 radius, up to rounding and unresolved
  jams, hence the tolerance).
- ``gap``: the smallest centre-to-centre distance between two robots of different swarms, m (with
  two swarms: between A and B).
- ``n_stationary``: robots that moved at most ``stationary_frac * speed * dt`` this step, whatever
  their controller state (0 for the initial layout, which has no previous step).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmwall.spatial import cell_list

EXTRA_METRICS = ("hull_overlap", "n_clusters", "knn_same", "n_contacts", "gap", "n_stationary")
HULL_OVERLAP, N_CLUSTERS, KNN_SAME, N_CONTACTS, GAP, N_STATIONARY = range(6)


@njit(cache=True)
def metric_grid(pos, b, p):
    """The cell list of row ``b`` for the metrics (``cell_list.make``'s tuple).

    Cells are at least as wide as the cluster and contact distances (so pair searches need only the
    3 x 3 block) and about half the spacing that holds ``knn`` robots at the mean density."""
    n = pos.shape[1]
    cell = max(p.cluster_dist, 2.0 * p.radius + p.contact_tol)
    cell = max(cell, 0.5 * np.sqrt(p.knn * p.arena * p.arena / n), cell_list.min_cell_side(p.arena, n))
    return cell_list.make(pos, b, cell)


@njit(cache=True)
def hull_overlap(cov_a, cov_b, mixing):
    """area(hull_A intersect hull_B) / arena area from the coverage and mixing fractions."""
    if mixing <= 0.0:
        return 0.0
    return mixing * (cov_a + cov_b) / (1.0 + mixing)


@njit(cache=True)
def hull_overlap_pairs(cov, mix, n_swarms):
    """``hull_overlap`` summed over the pairs s < t of present swarms; ``cov`` (S,) and ``mix``
    (S, S) from ``metrics.hull.swarm_pair_metrics`` (-1 marks a pair with an absent swarm)."""
    total = 0.0
    for s in range(n_swarms):
        for t in range(s + 1, n_swarms):
            if mix[s, t] >= 0.0:
                total += hull_overlap(cov[s], cov[t], mix[s, t])
    return total


@njit(cache=True)
def knn_same_robot(pos, b, i, swarm, g, best_d2, best_j):
    """Fraction of nestmates among robot ``i``'s K = len(best_d2) nearest robots (0 if alone), by
    the cell list ``g`` (``all_pairs_extras`` does it for small N)."""
    cnt = cell_list.knn(pos, b, i, g, np.inf, swarm, -1, best_d2, best_j)
    if cnt == 0:
        return 0.0
    same = 0
    for s in range(cnt):
        if swarm[best_j[s]] == swarm[i]:
            same += 1
    return same / cnt


@njit(inline="always", cache=True)
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


# same-swarm links kept per robot by the parallel scan; a robot with more is re-scanned serially
MAX_LINKS = 12


@njit(cache=True)
def pair_buffers(n):
    """Scratch of the pair scan: links (N, MAX_LINKS), link counts, overflow flags, contact counts."""
    return (np.empty((n, MAX_LINKS), np.int64), np.zeros(n, np.int64), np.zeros(n, np.bool_),
            np.zeros(n, np.int64))


@njit(cache=True)
def pair_scan_robot(pos, b, i, swarm, g, c2, k2, links, nlinks, over, contacts):
    """Robot ``i``'s pairs (i, j > i) in the 3 x 3 block: same-swarm links closer than sqrt(c2) into
    ``links[i]`` (or ``over[i]`` when they do not fit) and cross-swarm pairs closer than sqrt(k2)
    counted in ``contacts[i]``. Writes only row ``i``, so robots can be scanned in parallel."""
    start, items, cellx, celly, px, py, _, nc = g
    xi = pos[b, i, 0]
    yi = pos[b, i, 1]
    cx = cellx[i]
    cy = celly[i]
    x0 = max(0, cx - 1)
    x1 = min(nc - 1, cx + 1)
    m = 0
    cnt = 0
    for gy in range(max(0, cy - 1), min(nc - 1, cy + 1) + 1):
        for t in range(start[gy * nc + x0], start[gy * nc + x1 + 1]):
            j = items[t]
            if j <= i:
                continue
            dx = px[t] - xi
            dy = py[t] - yi
            d2 = dx * dx + dy * dy
            if swarm[j] == swarm[i]:
                if d2 < c2:
                    if m < MAX_LINKS:
                        links[i, m] = j
                        m += 1
                    else:
                        over[i] = True
            elif d2 < k2:
                cnt += 1
    nlinks[i] = m
    contacts[i] = cnt


@njit(cache=True)
def _union(parent, i, j):
    ri = _find(parent, i)
    rj = _find(parent, j)
    if ri != rj:
        parent[max(ri, rj)] = min(ri, rj)


@njit(cache=True)
def pair_finish(pos, b, swarm, g, c2, links, nlinks, over, contacts):
    """(clusters, contacts) from the scan of every robot: unions over the links (re-scanning the
    overflowing robots' blocks), then counts of components and of contacts."""
    start, items, cellx, celly, px, py, _, nc = g
    n = pos.shape[1]
    parent = np.arange(n)
    total = 0
    for i in range(n):
        total += contacts[i]
        if not over[i]:
            for u in range(nlinks[i]):
                _union(parent, i, links[i, u])
            continue
        cx = cellx[i]
        cy = celly[i]
        x0 = max(0, cx - 1)
        x1 = min(nc - 1, cx + 1)
        for gy in range(max(0, cy - 1), min(nc - 1, cy + 1) + 1):
            for t in range(start[gy * nc + x0], start[gy * nc + x1 + 1]):
                j = items[t]
                if j > i and swarm[j] == swarm[i]:
                    dx = px[t] - pos[b, i, 0]
                    dy = py[t] - pos[b, i, 1]
                    if dx * dx + dy * dy < c2:
                        _union(parent, i, j)
    clusters = 0
    for i in range(n):
        if _find(parent, i) == i:
            clusters += 1
    return clusters, total


@njit(cache=True)
def pair_counts(pos, b, swarm, g, cluster_dist, contact_dist):
    """(same-swarm clusters at single linkage ``cluster_dist``, cross-swarm pairs closer than
    ``contact_dist``) of row ``b``, serially. Needs cells at least as wide as both distances."""
    n = pos.shape[1]
    links, nlinks, over, contacts = pair_buffers(n)
    c2 = cluster_dist * cluster_dist
    k2 = contact_dist * contact_dist
    for i in range(n):
        pair_scan_robot(pos, b, i, swarm, g, c2, k2, links, nlinks, over, contacts)
    return pair_finish(pos, b, swarm, g, c2, links, nlinks, over, contacts)


@njit(cache=True)
def chebyshev_transform(occupied, nc):
    """Chessboard distance (in cells) from every cell to the nearest occupied one; ``occupied``
    (nc * nc,) bool, row-major. Two raster passes with the 8-neighbourhood are exact for it."""
    big = 4 * nc + 4
    dist = np.empty(nc * nc, np.int64)
    for c in range(nc * nc):
        dist[c] = 0 if occupied[c] else big
    for y in range(nc):
        for x in range(nc):
            c = y * nc + x
            v = dist[c]
            if x > 0:
                v = min(v, dist[c - 1] + 1)
            if y > 0:
                v = min(v, dist[c - nc] + 1)
                if x > 0:
                    v = min(v, dist[c - nc - 1] + 1)
                if x < nc - 1:
                    v = min(v, dist[c - nc + 1] + 1)
            dist[c] = v
    for y in range(nc - 1, -1, -1):
        for x in range(nc - 1, -1, -1):
            c = y * nc + x
            v = dist[c]
            if x < nc - 1:
                v = min(v, dist[c + 1] + 1)
            if y < nc - 1:
                v = min(v, dist[c + nc] + 1)
                if x < nc - 1:
                    v = min(v, dist[c + nc + 1] + 1)
                if x > 0:
                    v = min(v, dist[c + nc - 1] + 1)
            dist[c] = v
    return dist


# the gap search from one swarm (A, then B, ... with more swarms) splits it into this many interleaved
# chunks (scanned in parallel by the wide
# kernel); the minimum over chunks does not depend on how they were scheduled
GAP_CHUNKS = 16


@njit(cache=True)
def gap_setup(pos, b, swarm, g, label=0):
    """(chessboard distance transform to the cells of the swarms other than ``label``, its minimum
    over swarm ``label``'s cells); the minimum is -1 when one side is empty."""
    cellx, celly, nc = g[2], g[3], g[7]
    n = pos.shape[1]
    occupied = np.zeros(nc * nc, np.bool_)
    any_a = False
    for i in range(n):
        if swarm[i] != label:
            occupied[celly[i] * nc + cellx[i]] = True
        else:
            any_a = True
    dt = chebyshev_transform(occupied, nc)
    if not any_a or dt.min() > 0:
        return dt, -1
    dmin = 4 * nc + 4
    for i in range(n):
        if swarm[i] == label:
            dmin = min(dmin, dt[celly[i] * nc + cellx[i]])
    return dt, dmin


@njit(cache=True)
def gap_chunk(pos, b, swarm, g, dt, dmin, chunk, label=0):
    """Smallest squared distance from the robots i = chunk (mod GAP_CHUNKS) of swarm ``label`` to
    another swarm.

    They search outwards from the ring of cells where the other swarm's nearest cell lies, those
    in the closest cells first; robots whose cells cannot beat the best so far are skipped."""
    cellx, celly, cell, nc = g[2], g[3], g[6], g[7]
    n = pos.shape[1]
    best_d2 = np.empty(1)
    best_j = np.empty(1, np.int64)
    best = np.inf
    for sweep in range(2):
        for i in range(chunk, n, GAP_CHUNKS):
            if swarm[i] != label:
                continue
            d = dt[celly[i] * nc + cellx[i]]
            if (sweep == 0) != (d == dmin):
                continue
            # every robot of the other swarm lies beyond d - 1 whole cells
            lb = (d - 1) * cell * (1.0 - 1e-9)
            if d > 1 and lb * lb >= best:
                continue
            cnt = cell_list.knn_from(pos, b, i, g, best, swarm, 0, best_d2, best_j, d)
            if cnt > 0:
                best = best_d2[0]
    return best


@njit(cache=True)
def swarm_gap(pos, b, swarm, g, label=0):
    """Smallest distance between a robot of swarm ``label`` and a robot of another swarm (inf if
    none), serially; the cost stays near O(N) even when the swarms are far apart."""
    dt, dmin = gap_setup(pos, b, swarm, g, label)
    if dmin < 0:
        return np.inf
    best = np.inf
    for c in range(GAP_CHUNKS):
        best = min(best, gap_chunk(pos, b, swarm, g, dt, dmin, c, label))
    return np.sqrt(best)


# the most neighbours that all_pairs_extras selects with its register network (more: np.partition)
KNN_NETWORK = 8


@njit(inline="always", cache=True)
def _ordered(a, c):
    """(min, max) of a and c: one compare-exchange of the selection network."""
    return min(a, c), max(a, c)


@njit(inline="always", cache=True)
def _row_d2(pos, b, i, d2):
    """Squared distances (N,) from robot ``i`` of row ``b`` to every robot, into ``d2``."""
    xi = pos[b, i, 0]
    yi = pos[b, i, 1]
    for j in range(pos.shape[1]):
        dx = pos[b, j, 0] - xi
        dy = pos[b, j, 1] - yi
        d2[j] = dx * dx + dy * dy


@njit(inline="always", cache=True)
def _knn_frac_row(d2, i, swarm, k):
    """The nestmate fraction among robot ``i``'s ``k`` >= 1 nearest, from its squared distances
    ``d2`` (N,) to every robot (``d2[i]`` is overwritten): see ``all_pairs_extras``."""
    n = d2.shape[0]
    si = swarm[i]
    d2[i] = np.inf
    if k <= KNN_NETWORK:
        b0 = b1 = b2 = b3 = b4 = b5 = b6 = b7 = np.inf  # the KNN_NETWORK smallest so far, in order
        for j in range(n):
            b0, c = _ordered(b0, d2[j])
            b1, c = _ordered(b1, c)
            b2, c = _ordered(b2, c)
            b3, c = _ordered(b3, c)
            b4, c = _ordered(b4, c)
            b5, c = _ordered(b5, c)
            b6, c = _ordered(b6, c)
            b7 = min(b7, c)
        tau = (b0, b1, b2, b3, b4, b5, b6, b7)[k - 1]
    else:  # a larger knn than the network holds (never the default): a selection of the row
        tau = np.partition(d2, k - 1)[k - 1]
    below = 0
    mates = 0
    at = 0
    mates_at = 0
    for j in range(n):  # no branches: counts of the robots below and at tau, and their nestmates
        c = d2[j]
        mate = 1 if swarm[j] == si else 0
        lt = 1 if c < tau else 0
        eq = 1 if c == tau else 0
        below += lt
        mates += lt * mate
        at += eq
        mates_at += eq * mate
    need = k - below
    if need == at:
        mates += mates_at
    else:  # a tie at tau: the first of them by index
        for j in range(n):
            if need == 0:
                break
            if d2[j] == tau:
                need -= 1
                if swarm[j] == si:
                    mates += 1
    return mates / k


@njit(cache=True)
def knn_frac_all_pairs(pos, b, i, swarm, k, d2):
    """``_knn_frac_row`` of robot ``i`` of row ``b`` with its distances computed here into ``d2``
    (N,) scratch: one robot's share of ``all_pairs_extras``'s knn_same, the same value."""
    _row_d2(pos, b, i, d2)
    return _knn_frac_row(d2, i, swarm, k)


@njit(cache=True)
def cross_gap2_all_pairs(pos, b, swarm):
    """The smallest squared distance between robots of different swarms of row ``b`` (inf if none)."""
    n = pos.shape[1]
    gap2 = np.inf
    for i in range(n):
        for j in range(i + 1, n):
            if swarm[j] != swarm[i]:
                dx = pos[b, j, 0] - pos[b, i, 0]
                dy = pos[b, j, 1] - pos[b, i, 1]
                gap2 = min(gap2, dx * dx + dy * dy)
    return gap2


@njit(cache=True)
def listed_extras(pos, b, swarm, lists, r2, c2, k2, parent):
    """(clusters, contacts, gap) of row ``b``, as ``all_pairs_extras`` gives them, from candidate
    lists (``spatial.neighbours``) sorted at these positions that hold every pair closer than
    sqrt(``r2``), with c2, k2 < r2: every pair a cluster link or a contact needs is in them, and
    so is the closest pair of different swarms when it is closer than sqrt(r2) (else the gap comes
    from all pairs). Components and counts do not depend on the order pairs are met in.
    ``parent`` (N,) int64 scratch."""
    start, items, d2 = lists
    n = pos.shape[1]
    reach = max(c2, k2)
    for i in range(n):
        parent[i] = i
    contacts = 0
    gap2 = np.inf
    for i in range(n):
        si = swarm[i]
        cross = False
        for t in range(start[i], start[i + 1]):  # nearest first: stop past the links, contacts and gap
            e = d2[t]
            if e >= reach and cross:
                break
            j = items[t]
            if swarm[j] == si:
                if e < c2 and j > i:
                    _union(parent, i, j)
            else:
                if not cross:
                    gap2 = min(gap2, e)
                    cross = True
                if e < k2 and j > i:
                    contacts += 1
    if gap2 >= r2:
        gap2 = cross_gap2_all_pairs(pos, b, swarm)
    clusters = 0
    for i in range(n):
        if _find(parent, i) == i:
            clusters += 1
    return clusters, contacts, np.sqrt(gap2)


@njit(cache=True)
def all_pairs_extras(pos, b, swarm, knn, c2, k2, knn_frac):
    """(clusters, contacts, gap) of row ``b`` and every robot's nestmate fraction among its ``knn``
    nearest (into ``knn_frac`` (N,); 0 with ``knn`` 0), from all pairs: the small-N path, where
    O(N^2) work is cheaper than building cell lists.

    The nearest are not kept one by one (an insertion per candidate, whose branches the CPU
    mispredicts, took 90% of this function's time at N = 60): a min/max network of KNN_NETWORK
    registers gives the k-th smallest squared distance tau (for a larger knn, ``np.partition`` of
    the row), then the nestmates closer than tau are counted, and those at exactly tau in index
    order, which is the set the (distance, index) order selects (tests/test_extra_metrics.py
    checks every robot's fraction exactly against a stable sort)."""
    n = pos.shape[1]
    k = min(knn, n - 1)
    d2 = np.empty(n)
    parent = np.arange(n)
    contacts = 0
    gap2 = np.inf
    for i in range(n):
        si = swarm[i]
        _row_d2(pos, b, i, d2)
        for j in range(i + 1, n):
            d = d2[j]
            if swarm[j] == si:
                if d < c2:
                    _union(parent, i, j)
            else:
                if d < k2:
                    contacts += 1
                if d < gap2:
                    gap2 = d
        knn_frac[i] = _knn_frac_row(d2, i, swarm, k) if k > 0 else 0.0
    clusters = 0
    for i in range(n):
        if _find(parent, i) == i:
            clusters += 1
    return clusters, contacts, np.sqrt(gap2)


@njit(cache=True)
def count_stationary(pos, prev, b, thresh):
    """Robots of row ``b`` that moved at most ``thresh`` metres since ``prev`` (N, 2)."""
    t2 = thresh * thresh
    cnt = 0
    for i in range(pos.shape[1]):
        dx = pos[b, i, 0] - prev[i, 0]
        dy = pos[b, i, 1] - prev[i, 1]
        if dx * dx + dy * dy <= t2:
            cnt += 1
    return cnt


@njit(cache=True)
def extra_row(b, pos, swarm, knn_frac, clusters, contacts, gap, p, overlap, n_stationary, out, col):
    """Write the extra metrics of row ``b`` into ``out[b, col:col + 6]``; ``overlap`` is
    ``hull_overlap`` (or ``hull_overlap_pairs``) of the row. ``knn_frac`` (N,) holds
    ``knn_same_robot`` of every robot (computed by the caller, possibly in parallel); it is summed
    here in index order, so the value does not depend on how it was computed."""
    n = pos.shape[1]
    tot = 0.0
    for i in range(n):
        tot += knn_frac[i]
    out[b, col + HULL_OVERLAP] = overlap
    out[b, col + N_CLUSTERS] = clusters
    out[b, col + KNN_SAME] = tot / n
    out[b, col + N_CONTACTS] = contacts
    out[b, col + GAP] = gap
    out[b, col + N_STATIONARY] = n_stationary
