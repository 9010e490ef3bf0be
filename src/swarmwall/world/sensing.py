"""UWB-like relative sensing: the K nearest robots within range, with noise and packet loss.

Which robots are in range, and which K are nearest, is decided by true distance; Gaussian noise is
then added to distance and angle of arrival (a negative noisy distance becomes 0); packet loss then
drops readings without refilling the slot from farther robots. Surviving readings are packed to the
front, nearest first, so slot 0 is always the nearest sensed robot.

With ``sensing.line_of_sight`` and obstacles, a robot whose centre-to-centre segment runs through an
obstacle is not sensed at all: the K chosen are the K nearest *visible* robots in range (the radio
does not reach an occluded robot, so it cannot take a slot; a farther visible one takes it).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from swarmwall import rng
from swarmwall.spatial import cell_list
from swarmwall.world.obstacles import blocked

TWO_PI = 2.0 * np.pi

# Robots per parallel task in the robot-parallel (wide) kernels: amortises a task's scratch and start.
ROBOT_CHUNK = 64


@njit(inline="always", cache=True)
def n_chunks(n):
    """How many chunks of ``ROBOT_CHUNK`` robots hold n robots."""
    return (n + ROBOT_CHUNK - 1) // ROBOT_CHUNK


@njit(inline="always", cache=True)
def chunk_span(c_, n):
    """(lo, hi): the robots lo .. hi - 1 of chunk ``c_`` (a prange index) of n robots."""
    c = np.int64(c_)  # prange's index is uint64: as int64, one compiled signature serves both loop kinds
    return c * ROBOT_CHUNK, min(n, (c + 1) * ROBOT_CHUNK)


# Beyond this the subtraction loop of ``wrap_angle`` would take more than a few turns (or forever,
# for inf), so the exact float remainder takes over.
_WRAP_LOOP_MAX = 8.0 * np.pi


@njit(inline="always", cache=True)
def wrap_angle(a):
    """Angle in [-pi, pi); nan for a non-finite angle. For the angles met here (|a| < 5 pi) a few
    subtractions, cheaper than a float modulo; any larger angle costs one ``fmod``."""
    if abs(a) > _WRAP_LOOP_MAX:
        a = np.fmod(a, TWO_PI)
    # the first turn each way as selects, not loop branches (an AoA is out of range about half the
    # time, at random); the loops then take the same further turns the plain loops would
    a = a - TWO_PI if a >= np.pi else a
    a = a + TWO_PI if a < -np.pi else a
    while a >= np.pi:
        a -= TWO_PI
    while a < -np.pi:
        a += TWO_PI
    return a


# Minimax odd polynomial for atan on [-1, 1] (max error 1.2e-7 rad, ~7e-6 degrees: four orders of
# magnitude below the 5-degree AoA noise), cheaper than libm's atan2 (docs/benchmarks.md).
_T = (0.99999934, -0.33329856, 0.19946536, -0.13908534, 0.09642004, -0.05590983, 0.02186123, -0.00405405)


@njit(inline="always", cache=True)
def fast_atan2(y, x):
    """atan2(y, x) in [-pi, pi], error < 2e-7 rad; exact 0 for y == 0, x > 0."""
    # every choice a select, no branch: the octant of a neighbour is random, so branches here were
    # mispredicted about half the time (docs/benchmarks.md); the arithmetic is the branchy form's
    ax = abs(x)
    ay = abs(y)
    swap = ay > ax
    num = ax if swap else ay
    den = ay if swap else ax
    z = num / (den if den != 0.0 else 1.0)  # den == 0: both are 0, answered below
    z2 = z * z
    r = z * (_T[0] + z2 * (_T[1] + z2 * (_T[2] + z2 * (_T[3] + z2 * (_T[4] + z2 * (_T[5] + z2 * (
        _T[6] + z2 * _T[7])))))))
    r = 0.5 * np.pi - r if swap else r
    r = np.pi - r if x < 0.0 else r
    r = -r if y < 0.0 else r
    return 0.0 if ax == 0.0 and ay == 0.0 else r


@njit(cache=True)
def sense_grid(pos, b, p):
    """The cell list of row ``b`` for sensing, or empty arrays when N < ``p.grid_min`` (brute force).

    Cells hold about K robots at the arena's mean density (never wider than the UWB range), so the
    ring search of ``cell_list.knn`` stops after a few cells around the robot."""
    n = pos.shape[1]
    if n < p.grid_min:
        e = np.empty(1, np.int64)
        f = np.empty(1)
        return e, e, e, e, f, f, 1.0, 0
    cell = min(p.uwb_range, np.sqrt(p.k * p.arena * p.arena / n))
    return cell_list.make(pos, b, max(cell, cell_list.min_cell_side(p.arena, n)))


@njit(cache=True, error_model="numpy")
def select_robot(pos, b, i, swarm, p, g, best_d2, best_j):
    """The K = len(best_d2) nearest robots j != i of row ``b`` within the UWB range, sorted by
    (squared distance, index), into ``best_d2``/``best_j``; returns how many. ``g`` is
    ``sense_grid``'s tuple."""
    n = pos.shape[1]
    k = best_d2.shape[0]
    r2 = p.uwb_range * p.uwb_range
    los = p.line_of_sight and p.obstacle_sides.shape[0] > 0
    if g[7] > 0:
        if los:
            return _knn_visible_grid(pos, b, i, g, r2, p, best_d2, best_j)
        return cell_list.knn(pos, b, i, g, r2, swarm, -1, best_d2, best_j)
    xi = pos[b, i, 0]
    yi = pos[b, i, 1]
    cnt = 0
    for j in range(n):
        if j == i:
            continue
        dx = pos[b, j, 0] - xi
        dy = pos[b, j, 1] - yi
        d2 = dx * dx + dy * dy
        # in index order a tie never displaces a kept robot, so a strict test suffices here
        if d2 < r2 and (cnt < k or d2 < best_d2[k - 1]):
            if los and blocked(xi, yi, pos[b, j, 0], pos[b, j, 1], p.obstacles, p.obstacle_sides):
                continue
            cnt = cell_list.insert_topk(best_d2, best_j, cnt, k, d2, j)
    return cnt


@njit(cache=True, error_model="numpy")
def _knn_visible_grid(pos, b, i, g, r2, p, best_d2, best_j):
    """``select_robot`` with line of sight on a cell list: every cell that can hold a robot in
    range is scanned (the ring search of ``cell_list.knn`` cannot stop early once occluded robots
    are skipped); the same (squared distance, index) choice as the brute-force loop."""
    start, items, cellx, celly, px, py, cell, nc = g
    k = best_d2.shape[0]
    xi = pos[b, i, 0]
    yi = pos[b, i, 1]
    reach = np.sqrt(r2)
    # cell coordinates are monotone and clamped, so these spans hold every robot within reach
    x0 = cell_list.cell_coord(xi - reach, cell, nc)
    x1 = cell_list.cell_coord(xi + reach, cell, nc)
    cnt = 0
    for gy in range(cell_list.cell_coord(yi - reach, cell, nc), cell_list.cell_coord(yi + reach, cell, nc) + 1):
        row = gy * nc
        for t in range(start[row + x0], start[row + x1 + 1]):
            dx = px[t] - xi
            dy = py[t] - yi
            d2 = dx * dx + dy * dy
            j = items[t]
            if j == i or d2 >= r2 or (cnt == k and d2 > best_d2[k - 1]):
                continue
            if blocked(xi, yi, px[t], py[t], p.obstacles, p.obstacle_sides):
                continue
            cnt = cell_list.insert_topk(best_d2, best_j, cnt, k, d2, j)
    return cnt


@njit(cache=True)
def scratch(k):
    """Per-thread sensing scratch for K neighbours: (best_d2 (K,), best_j (K,) int64, work (5, 2K)
    for ``emit_readings``)."""
    return np.empty(k), np.empty(k, np.int64), np.empty((5, 2 * k))


@njit(inline="always", cache=True, error_model="numpy")
def _normals(u, z, m):
    """``rng.to_normal`` of the first ``m`` uniforms ``u`` into ``z``: the central branch on every
    lane in a loop without branches (the compiler vectorises it), then the tails where they fall."""
    for t in range(m):
        z[t] = rng.normal_central(u[t])
    for t in range(m):
        if rng.in_tail(u[t]):
            z[t] = rng.normal_tail(u[t])


@njit(inline="always", cache=True, error_model="numpy")
def _bearings(dx, dy, out, m):
    """``fast_atan2`` of the first ``m`` offsets (dx, dy) into ``out`` (vectorised)."""
    for t in range(m):
        out[t] = fast_atan2(dy[t], dx[t])


@njit(inline="always", cache=True, error_model="numpy")
def emit_readings(b, i, rep, seed, step, pos, heading, swarm, moving, p, sc, cnt,
                  nbr, dist, aoa, same, mov, valid):
    """Noisy readings of robot ``i`` of row ``b`` of its ``cnt`` chosen neighbours (``sc``'s
    best_d2/best_j, nearest first), after packet loss; writes ``[b, i]`` of the (B, N, K) outputs.
    ``sc`` is ``scratch(K)``; best_d2/best_j are overwritten.

    The same arithmetic as drawing and computing each reading in turn, arranged in passes over the
    readings so that the normals' rational function and the bearings run as vector code: the
    draws (two a reading, distance then angle, from ``rng.NOISE``), the normals' central branch on
    every draw and then the tails where they fall (``rng.to_normal``), the bearings, the readings."""
    best_d2, best_j, work = sc
    k = nbr.shape[2]
    u = work[0]  # uniforms: the distance draws in [0, out), the angle draws in [k, k + out)
    z = work[1]  # their normals
    dx = work[2]  # offsets to the neighbours in [0, out)
    dy = work[3]
    bear = work[4]  # their bearings
    xi = pos[b, i, 0]
    yi = pos[b, i, 1]
    out = 0
    base = rng.key(seed, rep, step, i, rng.NOISE, 0)
    lbase = rng.key(seed, rep, step, i, rng.LOSS, 0) if p.p_loss > 0.0 else np.uint64(0)
    for s in range(cnt):  # packet loss: the survivors are packed to the front of best_d2/best_j
        j = best_j[s]
        if p.p_loss > 0.0 and rng.to_unit(rng.derive(lbase, j)) < p.p_loss:
            continue
        h = rng.derive(base, j)
        u[out] = rng.to_unit(rng.derive(h, 0))
        u[k + out] = rng.to_unit(rng.derive(h, 1))
        dx[out] = pos[b, j, 0] - xi
        dy[out] = pos[b, j, 1] - yi
        best_d2[out] = best_d2[s]
        best_j[out] = j
        out += 1
    for s in range(out, k):  # the lanes past the readings hold harmless values for the vector passes
        u[s] = 0.5
        u[k + s] = 0.5
        dx[s] = 1.0
        dy[s] = 0.0
    _normals(u, z, 2 * k)
    _bearings(dx, dy, bear, k)
    for s in range(out):
        j = best_j[s]
        d = np.sqrt(best_d2[s])
        if p.sigma_d > 0.0:
            d += p.sigma_d * z[s]
        if d < 0.0:
            d = 0.0
        a = bear[s] - heading[b, i]
        if p.sigma_aoa > 0.0:
            a += p.sigma_aoa * z[k + s]
        nbr[b, i, s] = j
        dist[b, i, s] = d
        aoa[b, i, s] = wrap_angle(a)
        same[b, i, s] = 1 if swarm[j] == swarm[i] else 0
        mov[b, i, s] = moving[b, j]
        valid[b, i, s] = 1
    for s in range(out, k):
        nbr[b, i, s] = -1
        dist[b, i, s] = 0.0
        aoa[b, i, s] = 0.0
        same[b, i, s] = 0
        mov[b, i, s] = 0
        valid[b, i, s] = 0


# without the runtime's reference counting: see kernel.decide.decide_row
@njit(cache=True, error_model="numpy", _nrt=False)
def sense_robots(b, lo, hi, rep, seed, step, pos, heading, swarm, moving, p, g, sc,
                 nbr, dist, aoa, same, mov, valid):
    """Readings of robots lo .. hi - 1 of row ``b`` (writes their ``[b, i]`` of the (B, N, K)
    outputs) by the per-step search. ``g`` is ``sense_grid``'s tuple; ``sc`` is ``scratch(K)``."""
    for i in range(lo, hi):
        cnt = select_robot(pos, b, i, swarm, p, g, sc[0], sc[1])
        emit_readings(b, i, rep, seed, step, pos, heading, swarm, moving, p, sc, cnt,
                      nbr, dist, aoa, same, mov, valid)


@njit(cache=True, error_model="numpy")
def sense_row(b, rep, seed, step, pos, heading, swarm, moving, p, nbr, dist, aoa, same, mov, valid):
    """Readings of every robot of replication row ``b``; writes row ``b`` of the (B, N, K) outputs."""
    sense_robots(b, 0, pos.shape[1], rep, seed, step, pos, heading, swarm, moving, p, sense_grid(pos, b, p),
                 scratch(nbr.shape[2]), nbr, dist, aoa, same, mov, valid)


@njit(parallel=True, cache=True)
def sense_kernel(reps, seed, step, pos, heading, swarm, moving, p, nbr, dist, aoa, same, mov, valid):
    """Readings for all replications; outputs are (B, N, K) arrays (see ``Readings``)."""
    for b_ in prange(pos.shape[0]):
        b = np.int64(b_)  # prange's index is uint64: as int64, one compiled signature serves both loop kinds
        sense_row(b, reps[b], seed, step, pos, heading, swarm, moving, p, nbr, dist, aoa, same, mov, valid)


@njit(parallel=True, cache=True)
def sense_kernel_wide(reps, seed, step, pos, heading, swarm, moving, p, nbr, dist, aoa, same, mov, valid):
    """``sense_kernel`` for few replications of many robots: rows in turn, robots in parallel. Each
    robot's readings depend only on the snapshot, so the result is the same as ``sense_kernel``'s."""
    n = pos.shape[1]
    for b in range(pos.shape[0]):
        g = sense_grid(pos, b, p)
        for c in prange(n_chunks(n)):
            lo, hi = chunk_span(c, n)
            sense_robots(b, lo, hi, reps[b], seed, step, pos, heading, swarm, moving, p, g, scratch(nbr.shape[2]),
                         nbr, dist, aoa, same, mov, valid)
