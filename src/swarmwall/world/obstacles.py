"""Static convex obstacles: the geometry of collisions, line of sight and placement.

Arrays: ``verts`` (M, V, 2) float64, the vertices of M convex polygons, counter-clockwise, polygon m
using its first ``sides[m]`` rows (V = the most vertices of any, padded); ``sides`` (M,) int64,
3 <= sides[m] <= V. With no obstacles M = 0 and nothing here runs, so worlds without obstacles do
exactly the arithmetic they did before obstacles existed.

A robot body (a disc of radius r) touches polygon m when its centre is closer than r to it. The
push-out (``push_out``) moves a centre to clearance r along the shortest of the candidate moves
(away from the nearest point when the centre is outside, or along any edge's outward normal to
distance r from that edge's line: every such move gives clearance >= r, because a convex polygon
lies behind each of its edges' lines), preferring a move that stays in the arena box
[r, L - r]^2. Line of sight (``blocked``) is blocked when the segment between two centres runs
through a polygon's interior (a touch at a vertex or along an edge does not block).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# A clearance within this relative amount of r counts as r, so that a centre just pushed to
# clearance r (up to rounding) is not pushed again.
_TOL = 1e-9


def pack(polygons: list) -> tuple[np.ndarray, np.ndarray]:
    """(verts (M, V, 2) float64, sides (M,) int64) of counter-clockwise ``polygons`` (lists of
    [x, y] in metres); M = 0 gives (0, 3, 2) and (0,) arrays."""
    v = max([3] + [len(poly) for poly in polygons])
    verts = np.zeros((len(polygons), v, 2))
    sides = np.zeros(len(polygons), np.int64)
    for m, poly in enumerate(polygons):
        verts[m, : len(poly)] = np.asarray(poly, np.float64)
        sides[m] = len(poly)
    return verts, sides


@njit(inline="always", cache=True, error_model="numpy")
def _edge(verts, m, e, n):
    """Start (ax, ay) and vector (dx, dy) of edge e of polygon m (n sides)."""
    f = e + 1 if e + 1 < n else 0
    ax = verts[m, e, 0]
    ay = verts[m, e, 1]
    return ax, ay, verts[m, f, 0] - ax, verts[m, f, 1] - ay


@njit(cache=True, error_model="numpy")
def distance(x, y, verts, m, n):
    """Signed distance from (x, y) to polygon m (n sides) and the nearest point of its boundary:
    (d, qx, qy), d < 0 inside (minus the distance to the nearest edge line; q is then (x, y))."""
    smax = -np.inf
    for e in range(n):
        ax, ay, dx, dy = _edge(verts, m, e, n)
        # the outward normal of a counter-clockwise edge is (dy, -dx) / |edge|
        smax = max(smax, (dy * (x - ax) - dx * (y - ay)) / np.sqrt(dx * dx + dy * dy))
    if smax <= 0.0:
        return smax, x, y
    best = np.inf
    qx = x
    qy = y
    for e in range(n):
        ax, ay, dx, dy = _edge(verts, m, e, n)
        t = ((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy)
        t = min(max(t, 0.0), 1.0)
        px = ax + t * dx
        py = ay + t * dy
        d2 = (x - px) ** 2 + (y - py) ** 2
        if d2 < best:
            best = d2
            qx = px
            qy = py
    return np.sqrt(best), qx, qy


@njit(cache=True, error_model="numpy")
def clearance(x, y, verts, sides):
    """Signed distance from (x, y) to the nearest of all obstacles (inf when there are none)."""
    best = np.inf
    for m in range(sides.shape[0]):
        best = min(best, distance(x, y, verts, m, sides[m])[0])
    return best


@njit(cache=True, error_model="numpy")
def push_out(x, y, r, verts, m, n, lo, hi):
    """(x', y', ux, uy): (x, y) moved to clearance r from polygon m along the shortest candidate
    move that ends in the box [lo, hi]^2 (the shortest of all when none does), and the unit
    direction (ux, uy) of the move; (x, y, 0, 0) when the clearance is already r."""
    d, qx, qy = distance(x, y, verts, m, n)
    if d >= r * (1.0 - _TOL):
        return x, y, 0.0, 0.0
    best_in = np.inf
    best_any = np.inf
    res = (x, y, 0.0, 0.0)
    res_any = res
    for e in range(-1, n):
        if e < 0:
            if d <= 0.0:
                continue  # inside: the edge moves below are the candidates
            ux = (x - qx) / d
            uy = (y - qy) / d
            cost = r - d
        else:
            ax, ay, dx, dy = _edge(verts, m, e, n)
            ln = np.sqrt(dx * dx + dy * dy)
            ux = dy / ln
            uy = -dx / ln
            cost = r - (ux * (x - ax) + uy * (y - ay))
            if cost <= 0.0:
                continue
        cx = x + cost * ux
        cy = y + cost * uy
        if cost < best_any:
            best_any = cost
            res_any = (cx, cy, ux, uy)
        if cost < best_in and lo <= cx <= hi and lo <= cy <= hi:
            best_in = cost
            res = (cx, cy, ux, uy)
    return res if best_in < np.inf else res_any


@njit(cache=True, error_model="numpy")
def blocked(x0, y0, x1, y1, verts, sides):
    """True when the segment (x0, y0)-(x1, y1) runs through the interior of an obstacle
    (Cyrus-Beck clipping of the segment against each polygon's edge half-planes)."""
    sx = x1 - x0
    sy = y1 - y0
    for m in range(sides.shape[0]):
        n = sides[m]
        t0 = 0.0
        t1 = 1.0
        inside = True
        for e in range(n):
            ax, ay, dx, dy = _edge(verts, m, e, n)
            # the segment's point at t is behind edge e when num + t * den <= 0
            num = dy * (x0 - ax) - dx * (y0 - ay)
            den = dy * sx - dx * sy
            if den == 0.0:
                if num > 0.0:
                    inside = False
                    break
                continue
            t = -num / den
            if den < 0.0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
            if t0 >= t1:
                inside = False
                break
        if inside:
            return True
    return False
