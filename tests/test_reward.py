"""The reward formulas (rl.reward.kind) on a hand-built state, against hand computations."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import hand_state
from swarmwall.config import load_config
from swarmwall.world.reward import reward
from swarmwall.world.state import Readings

# Three robots: 0 and 1 of swarm A, 2 of swarm B; K = 3 slots each. SafeDist 1.5 m.
#   robot 0 senses robot 1 (nestmate, 0.5 m) and robot 2 (non-nestmate, 1.2 m)
#   robot 1 senses robot 0 (nestmate, 0.5 m) only
#   robot 2 senses robot 0 (non-nestmate, 0.6 m), robot 1 (non-nestmate, 2.0 m); it has stood still 60 steps
METRICS = {"coverage_a": np.array([0.4]), "coverage_b": np.array([0.25]), "mixing": np.array([0.3])}


def readings() -> Readings:
    r = Readings.empty(1, 3, 3)
    for i, slots in enumerate([[(1, 0.5, 1), (2, 1.2, 0)], [(0, 0.5, 1)], [(0, 0.6, 0), (1, 2.0, 0)]]):
        for k, (j, d, same) in enumerate(slots):
            r.nbr[0, i, k], r.dist[0, i, k], r.same[0, i, k], r.valid[0, i, k] = j, d, same, 1
    return r


def state():
    s = hand_state([[1, 1], [1.5, 1], [2, 1]], [0, 0, 1])
    s.still[0] = [0, 0, 60]
    return s


@pytest.mark.parametrize(("kind", "want"), [
    # C_own - M - 0.5 [close] - 0.1 [deadlock]
    ("model", [0.4 - 0.3 - 0.5, 0.4 - 0.3, 0.25 - 0.3 - 0.5 - 0.1]),
    # own non-nestmate share: robot 0 1/2, robot 1 0, robot 2 2/2
    ("individual", [0.4 - 0.5 - 0.5, 0.4 - 0.0, 0.25 - 1.0 - 0.5 - 0.1]),
    # mixing weighted 3x
    ("mixing_first", [0.4 - 0.9 - 0.5, 0.4 - 0.9, 0.25 - 0.9 - 0.5 - 0.1]),
    # graded: 0.5 * (1 - d / 1.5) over non-nestmates within 1.5 m (robot 2's at 2.0 m does not count)
    ("graded", [0.4 - 0.3 - 0.5 * (1 - 1.2 / 1.5), 0.4 - 0.3, 0.25 - 0.3 - 0.5 * (1 - 0.6 / 1.5) - 0.1]),
])
def test_reward_kinds_match_hand_computation(kind, want):
    cfg = load_config(None, [f'rl.reward.kind="{kind}"'])
    r = reward(cfg, METRICS, readings(), state())
    assert r.shape == (1, 3) and r.dtype == np.float32
    np.testing.assert_allclose(r[0], np.array(want, np.float32), rtol=0, atol=1e-6)


def test_default_kind_is_models_and_weights_apply():
    assert load_config().rl.reward.kind == "model"
    cfg = load_config(None, ['rl.reward.kind="mixing_first"', "rl.reward.mixing_over_coverage=2",
                             "rl.reward.w_mixing=0.5", "rl.reward.w_coverage=2"])
    r = reward(cfg, METRICS, readings(), state())
    np.testing.assert_allclose(r[0, 1], 2 * 0.4 - 2 * 0.5 * 0.3, atol=1e-6)
    with pytest.raises(Exception, match="kind"):
        load_config(None, ['rl.reward.kind="nonsense"'])
