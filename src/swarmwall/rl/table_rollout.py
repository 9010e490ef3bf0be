"""The RL controller's in-kernel policy: the table policy (``rl.fused_table``) as the policy stage
of the one block loop (``kernel.rollout``), so a thread runs its replications to the end of the
block with no Python, no per-step barrier and the candidate-list sensing of the SM's rollouts.

Per row and step, after sensing: the tokens of every robot free to decide (timer 0) exactly as
``Readings.tokens`` makes them, ``fused_table.robot_q`` for each of them and the first best mode
(``argmax``); then the step. Every robot's Q-values depend on its own tokens only, so this is the
trajectory of stepping ``Session`` with the same table policy, bit for bit
(tests/test_table_rollout.py). ``FusedPolicy.run_block`` passes :data:`TABLE_STAGE` with its arrays.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarmwall.rl.fused_table import robot_buffers, robot_q


# without reference counting (see kernel.decide.decide_row): the table's arrays pass through inlined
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


@njit(cache=True, error_model="numpy")
def table_scratch(n, k, policy):
    """Per-row scratch of :func:`choose`: tokens (N, K, 3), mask (N, K), Q-values (N, A) and
    ``robot_buffers``."""
    w, b_q, b_head = policy[2], policy[7], policy[9]
    n_act = b_head.shape[0]
    return (np.zeros((n, k, 3), np.float32), np.zeros((n, k), np.bool_), np.empty((n, n_act), np.float32),
            robot_buffers(w.shape[1], b_q.shape[0], n_act))


@njit(cache=True, error_model="numpy")
def choose(b, timer, dist, aoa, same, valid, p, actions, scratch, policy):
    """The policy stage (``kernel.rollout.PolicyStage``): ``decide_modes`` with the table's arrays
    ``policy`` (w_e .. heads, as ``fused_table.robot_q`` takes them)."""
    tok, msk, q, buf = scratch
    w_e, b_e, w, table, cross_ptr, cross_idx, grid, b_q, c, b_head, heads = policy
    decide_modes(b, timer, dist, aoa, same, valid, p, tok, msk, q, buf, actions,
                 w_e, b_e, w, table, cross_ptr, cross_idx, grid, b_q, c, b_head, heads)
