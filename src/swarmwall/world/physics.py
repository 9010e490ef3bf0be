"""Unicycle motion, arena walls, obstacles and body-overlap resolution, for one replication row.

Order within a step (``kernel.step._physics_row``): move every robot along its heading; reflect at the
walls; push robots that moved into an obstacle out of it, reflecting their heading about the
contact normal (``obstacles_row``); then push overlapping bodies apart (Gauss-Seidel sweeps over
pairs, in index order so the result is deterministic), clamping to the arena after each sweep and,
with obstacles, pushing robots out of the obstacles after each sweep too, so the last thing a step
does to a position is an obstacle push-out. A robot whose centre still ends inside an obstacle
(possible only in gaps narrower than a body) is put back where it started the step, turned around
(``restore_inside``): no centre is ever inside an obstacle after a step. With no obstacles the
obstacle parts do nothing and the arithmetic is the one before obstacles existed.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmwall.spatial import cell_list
from swarmwall.world import obstacles
from swarmwall.world.sensing import wrap_angle

# Push-out passes over all obstacles per robot and call: a robot pushed out of one polygon into
# another (in a gap narrower than a body) is pushed again; after this many it is left as it is.
OBSTACLE_PASSES = 4


@njit(cache=True, error_model="numpy")
def move_row(b, pos, vel, dt):
    """Advance row ``b`` by its velocities ``vel[b]`` (N, 2) m/s."""
    for i in range(pos.shape[1]):
        pos[b, i, 0] += vel[b, i, 0] * dt
        pos[b, i, 1] += vel[b, i, 1] * dt


@njit(cache=True, error_model="numpy")
def walls_row(b, pos, heading, vel, radius, arena):
    """Keep centres in [radius, arena - radius]^2. A robot that moved into a wall is put back at
    it with its heading (and velocity) reflected; a stationary one is only clamped."""
    lo = radius
    hi = arena - radius
    for i in range(pos.shape[1]):
        x = pos[b, i, 0]
        y = pos[b, i, 1]
        if lo <= x <= hi and lo <= y <= hi:
            continue
        h = heading[b, i]
        if (x < lo and vel[b, i, 0] < 0.0) or (x > hi and vel[b, i, 0] > 0.0):
            h = np.pi - h
            vel[b, i, 0] = -vel[b, i, 0]
        if (y < lo and vel[b, i, 1] < 0.0) or (y > hi and vel[b, i, 1] > 0.0):
            h = -h
            vel[b, i, 1] = -vel[b, i, 1]
        pos[b, i, 0] = min(max(x, lo), hi)
        pos[b, i, 1] = min(max(y, lo), hi)
        heading[b, i] = wrap_angle(h)


@njit(cache=True, error_model="numpy")
def obstacles_row(b, pos, heading, vel, verts, sides, radius, arena, reflect):
    """Push every robot of row ``b`` out of the obstacles (``verts`` (M, V, 2), ``sides`` (M,), see
    ``world.obstacles``), in at most ``OBSTACLE_PASSES`` passes over all of them, clamped to the
    arena after each. With ``reflect``, a robot moving into an obstacle has its heading and velocity
    ``vel[b, i]`` (2,) reflected about the contact normal, as ``walls_row`` does at the arena walls
    (without, ``heading`` and ``vel`` are not read and may be empty). Returns whether any robot
    moved."""
    lo = radius
    hi = arena - radius
    moved_any = False
    for i in range(pos.shape[1]):
        x = pos[b, i, 0]
        y = pos[b, i, 1]
        for _ in range(OBSTACLE_PASSES):
            moved = False
            for m in range(sides.shape[0]):
                x, y, ux, uy = obstacles.push_out(x, y, radius, verts, m, sides[m], lo, hi)
                if ux == 0.0 and uy == 0.0:
                    continue
                moved = True
                if reflect:
                    vn = vel[b, i, 0] * ux + vel[b, i, 1] * uy
                    if vn < 0.0:
                        vel[b, i, 0] -= 2.0 * vn * ux
                        vel[b, i, 1] -= 2.0 * vn * uy
                        heading[b, i] = wrap_angle(2.0 * np.arctan2(uy, ux) + np.pi - heading[b, i])
            if not moved:
                break
            moved_any = True
            x = min(max(x, lo), hi)
            y = min(max(y, lo), hi)
        pos[b, i, 0] = x
        pos[b, i, 1] = y
    return moved_any


@njit(cache=True, error_model="numpy")
def restore_inside(b, pos, heading, vel, start, verts, sides):
    """Put every robot of row ``b`` whose centre ended inside an obstacle back at its position
    ``start[i]`` of the step's start (``start`` (N, 2)), turned around (heading and velocity
    reversed); only possible where obstacles leave gaps narrower than a body, after
    ``OBSTACLE_PASSES`` pushes. Returns how many."""
    count = 0
    for i in range(pos.shape[1]):
        if obstacles.clearance(pos[b, i, 0], pos[b, i, 1], verts, sides) <= 0.0:
            pos[b, i, 0] = start[i, 0]
            pos[b, i, 1] = start[i, 1]
            heading[b, i] = wrap_angle(heading[b, i] + np.pi)
            vel[b, i, 0] = -vel[b, i, 0]
            vel[b, i, 1] = -vel[b, i, 1]
            count += 1
    return count


@njit(cache=True, error_model="numpy")
def clamp_row(b, pos, radius, arena):
    lo = radius
    hi = arena - radius
    for i in range(pos.shape[1]):
        pos[b, i, 0] = min(max(pos[b, i, 0], lo), hi)
        pos[b, i, 1] = min(max(pos[b, i, 1], lo), hi)


@njit(inline="always", cache=True, error_model="numpy")
def push_apart(b, pos, i, j, dx, dy, d2, dmin):
    """Push overlapping robots ``i`` and ``j`` (offset ``(dx, dy)`` from i to j, squared distance
    ``d2 < dmin**2``) apart along their centre line, each by half the overlap; returns the overlap."""
    d = np.sqrt(d2)
    if d > 1e-12:
        ux = dx / d
        uy = dy / d
    else:
        # coincident centres: separate along x (j to the right), deterministically
        ux = 1.0
        uy = 0.0
    push = 0.5 * (dmin - d)
    pos[b, i, 0] -= push * ux
    pos[b, i, 1] -= push * uy
    pos[b, j, 0] += push * ux
    pos[b, j, 1] += push * uy
    return dmin - d


# without reference counting (see kernel.decide.decide_row): ``pos`` passes through ``push_apart``
# for every overlapping pair
@njit(cache=True, error_model="numpy", _nrt=False)
def resolve_overlaps_row(b, pos, radius, arena, iters):
    """Push overlapping pairs apart, each by half the overlap, up to ``iters`` sweeps.

    Returns the largest overlap (m) seen in the last sweep (0 when none remained)."""
    n = pos.shape[1]
    dmin = 2.0 * radius
    d2min = dmin * dmin
    worst = 0.0
    for _ in range(iters):
        worst = 0.0
        for i in range(n):
            for j in range(i + 1, n):
                dx = pos[b, j, 0] - pos[b, i, 0]
                dy = pos[b, j, 1] - pos[b, i, 1]
                d2 = dx * dx + dy * dy
                if d2 >= d2min:
                    continue
                worst = max(worst, push_apart(b, pos, i, j, dx, dy, d2, dmin))
        clamp_row(b, pos, radius, arena)
        if worst == 0.0:
            break
    return worst


@njit(cache=True)
def resolve_overlaps_grid(b, pos, radius, arena, iters, margin):
    """Cell-list version of ``resolve_overlaps_row``: the same Gauss-Seidel sweeps, the same
    pairs pushed in the same (i, j) order, so the result is bit-identical; cost O(N) per sweep.

    Cells have side ``2 radius + 2 margin``. A robot's displacement since the grid was built is
    tracked; while every robot is within ``margin`` of where it was bucketed, the 3 x 3 block of a
    robot's cell contains every robot now closer than ``2 radius``. When a push takes a robot past
    ``margin``, the grid is rebuilt from the current positions before the next pair is examined, and
    the current robot's candidate list is recomputed (pairs already visited are not revisited).
    Returns the largest overlap (m) seen in the last sweep."""
    n = pos.shape[1]
    dmin = 2.0 * radius
    d2min = dmin * dmin
    # wider cells are fine (more candidates per cell); they keep the cell count below ~16 N
    cell = max(dmin + 2.0 * margin, cell_list.min_cell_side(arena, n))
    nc = cell_list.grid_size(arena, cell)
    start = np.empty(nc * nc + 1, np.int64)
    items = np.empty(n, np.int64)
    cellx = np.empty(n, np.int64)
    celly = np.empty(n, np.int64)
    ref = np.empty((n, 2))
    cand = np.empty(64, np.int64)
    m2 = margin * margin
    worst = 0.0
    for _ in range(iters):
        worst = 0.0
        cell_list.build(pos, b, cell, nc, start, items, cellx, celly)
        for i in range(n):
            ref[i, 0] = pos[b, i, 0]
            ref[i, 1] = pos[b, i, 1]
        stale = False
        for i in range(n):
            last = i  # pairs (i, j <= last) are done
            fresh = True
            while fresh:
                fresh = False
                if stale:
                    cell_list.build(pos, b, cell, nc, start, items, cellx, celly)
                    for q in range(n):
                        ref[q, 0] = pos[b, q, 0]
                        ref[q, 1] = pos[b, q, 1]
                    stale = False
                # candidates j > last in the 3 x 3 block, in increasing index order
                m = 0
                cx = cellx[i]
                cy = celly[i]
                for gy in range(max(0, cy - 1), min(nc - 1, cy + 1) + 1):
                    for gx in range(max(0, cx - 1), min(nc - 1, cx + 1) + 1):
                        c = gy * nc + gx
                        for t in range(start[c], start[c + 1]):
                            j = items[t]
                            if j <= last:
                                continue
                            if m == cand.shape[0]:
                                bigger = np.empty(2 * m, np.int64)
                                bigger[:m] = cand
                                cand = bigger
                            s = m
                            while s > 0 and cand[s - 1] > j:
                                cand[s] = cand[s - 1]
                                s -= 1
                            cand[s] = j
                            m += 1
                for u in range(m):
                    j = cand[u]
                    dx = pos[b, j, 0] - pos[b, i, 0]
                    dy = pos[b, j, 1] - pos[b, i, 1]
                    d2 = dx * dx + dy * dy
                    last = j
                    if d2 >= d2min:
                        continue
                    worst = max(worst, push_apart(b, pos, i, j, dx, dy, d2, dmin))
                    for q in (i, j):
                        ex = pos[b, q, 0] - ref[q, 0]
                        ey = pos[b, q, 1] - ref[q, 1]
                        if ex * ex + ey * ey > m2:
                            stale = True
                    if stale:
                        fresh = True
                        break
        clamp_row(b, pos, radius, arena)
        if worst == 0.0:
            break
    return worst


@njit(cache=True, error_model="numpy")
def resolve_overlaps(b, pos, p):
    """``resolve_overlaps_row`` with the kernel parameters; from ``p.grid_min`` robots the cell-list
    version, which pushes the same pairs in the same order (bit-identical) at O(N) per sweep."""
    grid = pos.shape[1] >= p.grid_min
    if p.obstacle_sides.shape[0] == 0:
        if grid:
            return resolve_overlaps_grid(b, pos, p.radius, p.arena, p.overlap_iters, 0.5 * p.radius)
        return resolve_overlaps_row(b, pos, p.radius, p.arena, p.overlap_iters)
    # with obstacles: one sweep at a time, each followed by the obstacle push-out (no reflection)
    no_heading = np.empty((0, 0))
    no_vel = np.empty((0, 0, 2))
    worst = 0.0
    for _ in range(p.overlap_iters):
        if grid:
            worst = resolve_overlaps_grid(b, pos, p.radius, p.arena, 1, 0.5 * p.radius)
        else:
            worst = resolve_overlaps_row(b, pos, p.radius, p.arena, 1)
        pushed = obstacles_row(b, pos, no_heading, no_vel, p.obstacles, p.obstacle_sides, p.radius, p.arena, False)
        if worst == 0.0 and not pushed:
            break
    return worst
