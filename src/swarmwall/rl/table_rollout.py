"""Whole RL rollouts in one kernel call: the table policy (``rl.fused_table``) decides inside the
multi-step kernel of ``world.rollout``, so a thread runs its replications to the end of the block
with no Python, no per-step barrier and the candidate-list sensing of the SM's rollouts.

Per row and step: sense (``world.rollout.sense_row_listed``), the tokens of every robot free to decide
(timer 0) exactly as ``Readings.tokens`` makes them, ``fused_table.robot_q`` for each of them and
the first best mode (``argmax``), then ``world.step.advance_row``. Every robot's Q-values depend
on its own tokens only, so this is the trajectory of stepping ``Session`` with the same table
policy, bit for bit (tests/test_table_rollout.py). ``FusedPolicy.run_block`` is the entry point.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from swarmwall.rl.fused_table import robot_buffers, robot_q
from swarmwall.world.rollout import close_step, extras_later, later_buffers, sense_row_listed, start_row, step_buffers
from swarmwall.world.step import advance_row


# without reference counting (see world.step.decide_row): the table's arrays pass through inlined
# helpers for every token
@njit(cache=True, error_model="numpy", _nrt=False)
def decide_modes(b, timer, dist, aoa, same, valid, p, tok, msk, q, buf, actions,
                 w_e, b_e, w, table, cross_ptr, cross_idx, grid, b_q, c, b_head, heads):
    """The modes ``actions[b]`` of row ``b``'s robots free to decide (timer 0; 0 for the others),
    chosen by the table policy from their readings; ``tok`` (N, K, 3), ``msk`` (N, K), ``q`` (N, A)
    and ``buf`` (``robot_buffers``) are scratch."""
    n, k = msk.shape
    n_act = b_head.shape[0]
    for i in range(n):
        actions[b, i] = 0
        if timer[b, i] != 0:
            continue
        for j in range(k):  # Readings.tokens: (d / range, AoA / pi, same bit), empty slots 0
            present = valid[b, i, j] != 0
            msk[i, j] = present
            tok[i, j, 0] = np.float32(dist[b, i, j] / p.uwb_range) if present else np.float32(0.0)
            tok[i, j, 1] = np.float32(aoa[b, i, j] / np.pi) if present else np.float32(0.0)
            tok[i, j, 2] = np.float32(same[b, i, j]) if present else np.float32(0.0)
        robot_q(tok, msk, i, w_e, b_e, w, table, cross_ptr, cross_idx, grid, b_q, c, b_head, heads, q, buf)
        best = 0
        for a in range(n_act):  # numpy's argmax: the first maximum, or the first NaN
            if q[i, a] != q[i, a]:
                best = a
                break
            if q[i, a] > q[i, best]:
                best = a
        actions[b, i] = best


@njit(parallel=True, cache=True, error_model="numpy")
def table_rollout_kernel(cid, reps, seed, step0, steps, pos, heading, vel, ctrl, timer, moving, still, swarm,
                         target, trips, p, extra, cols, metrics_out, save_every, pos_out,
                         nbr, dist, aoa, same, mov, valid,
                         w_e, b_e, w, table, cross_ptr, cross_idx, grid, b_q, c, b_head, heads):
    """``world.rollout.rollout_kernel`` (same arguments, sensing always from candidate lists) with
    the RL modes of the free robots chosen by the table policy (its arrays after ``valid``: see
    ``fused_table.robot_q``)."""
    nb, n = heading.shape
    k = p.k
    n_act = b_head.shape[0]
    actions, m = step_buffers(nb, n)
    later = extras_later(p, n, extra, True)
    for b_ in prange(nb):
        b = np.int64(b_)  # prange's index is uint64: as int64, one compiled signature serves both loop kinds
        rep = reps[b]
        sc, ref, nl = start_row(pos, b, p)
        knn_out, d2, parent = later_buffers(n, later)
        tok = np.zeros((n, k, 3), np.float32)
        msk = np.zeros((n, k), np.bool_)
        q = np.empty((n, n_act), np.float32)
        buf = robot_buffers(w.shape[1], b_q.shape[0], n_act)
        for s in range(steps + 1):
            t = step0 + s
            nl = sense_row_listed(b, rep, seed, t, pos, heading, swarm, moving, p, nl, ref, sc,
                                  nbr, dist, aoa, same, mov, valid, knn_out)
            if s > 0:  # the previous step's metrics are complete once this step has sensed
                close_step(b, s - 1, pos, swarm, p, later, nl, knn_out, d2, parent, m, cols, metrics_out, save_every,
                           pos_out)
            if s == steps:
                break  # the final state's readings stay in the buffers
            decide_modes(b, timer, dist, aoa, same, valid, p, tok, msk, q, buf, actions,
                         w_e, b_e, w, table, cross_ptr, cross_idx, grid, b_q, c, b_head, heads)
            advance_row(cid, b, rep, seed, t, pos, heading, vel, ctrl, timer, moving, still, swarm, target, trips,
                        nbr, dist, aoa, same, mov, valid, actions, p, extra, m, later)
