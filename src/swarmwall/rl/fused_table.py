"""The fused policy without the GEMM: a table of the piecewise-affine map from a token to its
query, key and value terms, and the attention kernel that reads it.

A token is x = (u, v, s): u = distance / range, v = bearing / pi, s the same-swarm bit (0 or 1).
Its embedding is h = ReLU(z), z = u w_e[0] + v w_e[1] + s w_e[2] + b_e (BatchNorm folded in), and
the projection is qk = h @ w_qk = sum over hidden units m with z_m > 0 of z_m w_qk[m] (2H values).
For a fixed s each z_m is affine in (u, v), so qk is exactly affine in (u, v) wherever no unit
changes sign: inside each cell of the 128 lines z_m = 0. On a grid over (u, v) the units whose line
misses a cell (with a margin) are active or inactive over all of it, and their part of qk is one
affine map per cell, tabulated as three rows: ``qk = u T[0] + v T[1] + T[2] + the crossing units``,
where the few units whose line crosses the cell are added one by one, as the GEMM would. So a token
costs 3 + c rows of 2H (c crossing units: 3.8 a cell on average for the shipped policy, 18 at
most) instead of H = 128: the same function, summed in another order (float rounding differs, as
between any two BLAS libraries). Tokens outside the grid or with a bit other than 0 or 1 take the
direct sum over all units.

The same holds for every other linear map of h, so the table also carries each token's part of the
Q-values, h @ a_n for every head n (the value, output and head projections folded into (H, A)), and
a robot's Q-values are b_head + c + sum over heads and tokens of beta * (h @ a_n): 2H + heads x A
columns per token, and no hidden vector h is ever formed (``attend``: one kernel per batch, each
robot's tokens projected into buffers that stay in L1). The row of a token, the scores and the
softmax pool are explicit vector code (``rl.simd``); the kernels here have no fastmath flags, so
the batch kernel and the RL rollout kernel, which inlines ``robot_q``, round alike.

The table is built from the folded arrays (``fused.fold_arrays``) in well under a second, so it
serves inference (a policy loaded once), not training's acting step, which refolds every update.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import prange

from swarmwall.rl.lanes import LANES
from swarmwall.rl.simd import CHUNK, project_cell, scores_lanes, softmax_pool_lanes, transpose_keys

# The grid over (u, v): u in [0, 1.25) (a noisy distance can exceed the range a little), v in
# [-1, 1]; cells of 1/16 x 1/16. Finer cells mean fewer crossing units but a larger table, read
# from further down the cache hierarchy: this one (2 x 20 x 32 cells x 3 rows x 272 float32 =
# 4.2 MB, 3.8 crossing units a cell) answered more decisions/s than cells of 1/32 (16.7 MB, 1.9
# crossing units) or 1/64 (docs/benchmarks.md).
U_LO, U_HI, V_LO, V_HI = 0.0, 1.25, -1.0, 1.0
CELLS_U, CELLS_V = 20, 32
# A unit counts as crossing a cell when its z is within this margin of 0 anywhere on the cell
# (relative to the size of z's terms): far above float32 rounding, so a unit taken as constant in
# sign over a cell never changes sign on a token that the cell index puts there.
_MARGIN = 1e-4


def table_weights(f: dict[str, np.ndarray]) -> np.ndarray:
    """w (H, W) float32: the maps of h that the table tabulates, w_qk's query and key columns, then
    head n's a_n (H, A) in columns 2H + n*A..2H + (n + 1)*A, then zero columns up to a multiple of
    ``simd.CHUNK`` (W = 2H + heads * A rounded up)."""
    a = f["a"]  # (heads, H, A)
    cols = [f["w_qk"], a.transpose(1, 0, 2).reshape(a.shape[1], -1)]
    pad = -sum(c.shape[1] for c in cols) % CHUNK
    return np.ascontiguousarray(np.concatenate([*cols, np.zeros((a.shape[1], pad), np.float32)], axis=1))


def build_table(f: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The table of the folded arrays ``f`` (``fused.fold_arrays``: w_e (3, H), b_e (H,), w_qk
    (H, 2H), a (heads, H, A)).

    Returns ``w`` = ``table_weights(f)`` (H, W); ``table`` (2, CELLS_U, CELLS_V, 3, W) float32, the
    rows u, v, 1 of the affine part of each cell for bit 0 and 1; ``cross_ptr``
    (2 * CELLS_U * CELLS_V + 1,) int64 and ``cross_idx`` int32, the units crossing cell (s, i, j) at
    cross_idx[cross_ptr[c]:cross_ptr[c + 1]] with c = (s * CELLS_U + i) * CELLS_V + j; ``grid`` (4,)
    float32: u_lo, v_lo, 1/du, 1/dv.
    """
    cells_u, cells_v = CELLS_U, CELLS_V
    w_e = f["w_e"].astype(np.float64)
    b_e = f["b_e"].astype(np.float64)
    w = table_weights(f)
    w64 = w.astype(np.float64)
    us = np.linspace(U_LO, U_HI, cells_u + 1)
    vs = np.linspace(V_LO, V_HI, cells_v + 1)
    table = np.empty((2, cells_u, cells_v, 3, w64.shape[1]), np.float32)
    crossing = []
    for s in (0, 1):
        off = b_e + s * w_e[2]  # (H,)
        z = us[None, :, None] * w_e[0][:, None, None] + vs[None, None, :] * w_e[1][:, None, None] + off[:, None, None]
        corners = np.stack([z[:, :-1, :-1], z[:, 1:, :-1], z[:, :-1, 1:], z[:, 1:, 1:]])  # (4, H, cu, cv)
        scale = np.abs(w_e[0]) * max(abs(U_LO), abs(U_HI)) + np.abs(w_e[1]) * max(abs(V_LO), abs(V_HI)) + np.abs(off)
        margin = (_MARGIN * scale + 1e-30)[:, None, None]
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        active = lo > margin  # (H, cu, cv): z > 0 on the whole cell
        crossing.append(~active & (hi >= -margin))
        coef = np.stack([w_e[0], w_e[1], off], axis=1)  # (H, 3): z_m = coef_m . (u, v, 1)
        rows = (coef[:, :, None] * w64[:, None, :]).reshape(len(off), -1)  # (H, 3 * W)
        table[s] = (active.reshape(len(off), -1).T.astype(np.float64) @ rows).reshape(table.shape[1:])
    cross = np.stack(crossing).transpose(0, 2, 3, 1).reshape(-1, w_e.shape[1])  # (cells, H)
    cross_ptr = np.zeros(cross.shape[0] + 1, np.int64)
    np.cumsum(cross.sum(axis=1), out=cross_ptr[1:])
    cross_idx = np.nonzero(cross)[1].astype(np.int32)  # row-major: each cell's units in order
    grid = np.array([U_LO, V_LO, cells_u / (U_HI - U_LO), cells_v / (V_HI - V_LO)], np.float32)
    return {"w": w, "table": table, "cross_ptr": cross_ptr, "cross_idx": cross_idx, "grid": grid}


@numba.njit(cache=True, inline="always")
def _project_token(x0, x1, x2, w_e, b_e, w, table, cross_ptr, cross_idx, grid, out, units, zs):
    """out (W,) = ReLU(embedding of the token (x0, x1, x2)) @ w, from the table; units (H,) int32
    and zs (H,) float32: scratch for the active crossing units and their z."""
    cu, cv = table.shape[1], table.shape[2]
    fu = (x0 - grid[0]) * grid[2]
    fv = (x1 - grid[1]) * grid[3]
    s = 0 if x2 == 0.0 else (1 if x2 == 1.0 else -1)
    if s >= 0 and fu >= 0.0 and fu < cu and fv >= 0.0 and fv < cv:
        iu, iv = int(fu), int(fv)
        cell = (s * cu + iu) * cv + iv
        n_on = 0
        for p in range(cross_ptr[cell], cross_ptr[cell + 1]):  # the crossing units that are on
            u = cross_idx[p]
            z = x0 * w_e[0, u] + x1 * w_e[1, u] + x2 * w_e[2, u] + b_e[u]  # as _add_unit computes it
            units[n_on] = u
            zs[n_on] = z
            n_on += 1 if z > 0.0 else 0  # no branch to mispredict: the slot is overwritten if off
        project_cell(table[s, iu, iv], x0, x1, w, units, zs, n_on, out)
    else:  # off the grid, a bit other than 0 or 1, or NaN: every unit
        out[:] = 0.0
        for u in range(w_e.shape[1]):
            _add_unit(out, u, x0, x1, x2, w_e, b_e, w)


@numba.njit(cache=True, inline="always")
def _add_unit(out, u, x0, x1, x2, w_e, b_e, w):
    """out += ReLU(z_u) w[u], z_u computed as ``fused._embed_present`` computes it."""
    z = x0 * w_e[0, u] + x1 * w_e[1, u] + x2 * w_e[2, u] + b_e[u]
    if z > 0.0:
        for c in range(w.shape[1]):
            out[c] += z * w[u, c]


@numba.njit(parallel=True, cache=True)
def project(tok, w_e, b_e, w, table, cross_ptr, cross_idx, grid, out):
    """out (V, W) = ReLU(embedding of tok (V, 3)) @ w, row by row from the table (what ``attend``
    computes per token; for tests and diagnostics)."""
    for r in prange(tok.shape[0]):
        units, zs = np.empty(w_e.shape[1], np.int32), np.empty(w_e.shape[1], np.float32)
        _project_token(tok[r, 0], tok[r, 1], tok[r, 2], w_e, b_e, w, table, cross_ptr, cross_idx, grid, out[r],
                       units, zs)


@numba.njit(cache=True)
def robot_buffers(width, hid, n_act):
    """One thread's scratch for ``robot_q`` (tokens of <= LANES neighbours, table rows of ``width``)."""
    return (np.zeros((LANES, width), np.float32),  # the tokens' table rows (stale past the count)
            np.zeros((LANES, hid), np.float32),  # queries (rows past the robot's count: stale, never read)
            np.zeros((hid, LANES), np.float32),  # keys, transposed: feature x token (stale past the count)
            np.empty((LANES, LANES), np.float32),  # scores
            np.empty(LANES, np.float32), np.empty(n_act, np.float32),
            np.empty(hid, np.int32), np.empty(hid, np.float32))  # the active crossing units of a token


@numba.njit(cache=True, inline="always")
def robot_q(x, m, r, w_e, b_e, w, table, cross_ptr, cross_idx, grid, b_q, c, b_head, heads, q_out, buf):
    """q_out[r] (A,): the Q-values of robot r's tokens x[r] (K, 3) with mask m[r] (K,), K <= LANES,
    from the table (``build_table``; b_q (H,) the scaled query bias, c (A,) the bias paid when anyone
    is sensed, b_head (A,) the head's bias): its present tokens' rows, then per head the scores,
    softmax and pool (``rl.simd``), and the pooled value terms. ``buf``: ``robot_buffers``."""
    rows, q, kt, e, beta, acc, units, zs = buf
    k = m.shape[1]
    hid = b_q.shape[0]
    n_act = b_head.shape[0]
    d = hid // heads
    cnt = 0
    for j in range(k):
        if not m[r, j]:
            continue
        row = rows[cnt]
        _project_token(x[r, j, 0], x[r, j, 1], x[r, j, 2], w_e, b_e, w, table, cross_ptr, cross_idx, grid, row,
                       units, zs)
        for u in range(hid):
            q[cnt, u] = row[u] + b_q[u]
        cnt += 1
    for t in range(n_act):
        q_out[r, t] = b_head[t]
    if cnt == 0:
        return
    transpose_keys(rows, hid, kt)  # lanes >= cnt: stale rows' keys, selected away below
    inv = np.float32(1.0) / np.float32(cnt)
    for t in range(n_act):
        acc[t] = c[t]
    for n in range(heads):
        scores_lanes(q, kt, e, n * d, (n + 1) * d)  # rows >= cnt: stale queries, never read
        softmax_pool_lanes(e, cnt, inv, beta)  # lanes >= cnt: stale keys, selected away
        for j in range(cnt):
            for t in range(n_act):
                acc[t] += beta[j] * rows[j, 2 * hid + n * n_act + t]
    for t in range(n_act):
        q_out[r, t] += acc[t]


# Without the runtime's reference counting (``_nrt=False``; it allocates nothing): the table's arrays
# pass through inlined helpers for every token, and each pass counted every one of them up and down
# atomically (docs/benchmarks.md).
@numba.njit(cache=True, _nrt=False)
def robots_q(x, m, lo, hi, w_e, b_e, w, table, cross_ptr, cross_idx, grid, b_q, c, b_head, heads, q_out, buf):
    """``robot_q`` of robots lo .. hi - 1."""
    for r in range(lo, hi):
        robot_q(x, m, r, w_e, b_e, w, table, cross_ptr, cross_idx, grid, b_q, c, b_head, heads, q_out, buf)


@numba.njit(parallel=True, cache=True)
def attend(x, m, w_e, b_e, w, table, cross_ptr, cross_idx, grid, b_q, c, b_head, heads, q_out, n_chunks):
    """Q-values q_out (M, A) of the tokens x (M, K, 3) with mask m (M, K), K <= LANES: ``robot_q``
    of every robot, in ``n_chunks`` chunks of robots over the threads."""
    mm = m.shape[0]
    n_chunks = max(1, min(mm, n_chunks))
    for ch in prange(n_chunks):
        buf = robot_buffers(w.shape[1], b_q.shape[0], b_head.shape[0])
        robots_q(x, m, ch * mm // n_chunks, (ch + 1) * mm // n_chunks, w_e, b_e, w, table, cross_ptr, cross_idx,
                 grid, b_q, c, b_head, heads, q_out, buf)
