"""Invariants over long runs of every controller on every layout: no overlap beyond tolerance,
never outside the arena, all finite, metrics in range and state counts that add up."""

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from helpers import hand_state, noiseless_params, tiny_config
from swarmwall.controllers import CONTROLLERS
from swarmwall.kernel.rollout import step
from swarmwall.simulation import Session
from swarmwall.world.layouts import LAYOUTS

TOL = 1e-3  # m: what overlap resolution may leave after its sweeps
STEPS = 300


@pytest.mark.parametrize("controller", sorted(CONTROLLERS))
@pytest.mark.parametrize("case", sorted(layout.number for layout in LAYOUTS.values()))
def test_long_run_invariants(controller, case):
    cfg = tiny_config(f'controller.name="{controller}"', f"run.case={case}", "sensing.sigma_d=0.2", robots=30)
    spec = CONTROLLERS[controller]
    session = Session(cfg, 3)
    p = session.params
    for t in range(STEPS):
        actions = None
        if spec.needs_policy:  # a fixed rotation of modes exercises every mode
            actions = np.full((session.batch, cfg.n_robots), (t // 50) % 4, np.int8)
        res = session.step(actions)
        if t % 25 == 0:
            s, m, r = res.state, res.metrics, res.readings
            assert np.isfinite(s.pos).all() and np.isfinite(s.heading).all()
            assert all(np.isfinite(v).all() for v in m.values())
            assert (s.pos >= p.radius - 1e-9).all() and (s.pos <= p.arena - p.radius + 1e-9).all()
            for b in range(s.batch):
                assert pdist(s.pos[b]).min() >= 2 * p.radius - TOL
            for name in ("coverage_a", "coverage_b", "mixing"):
                assert ((m[name] >= 0) & (m[name] <= 1)).all(), name
            assert (sum(m[f"n_{state}"] for state in spec.states) == s.n_robots).all()
            assert (r.dist >= 0).all() and (r.aoa >= -np.pi).all() and (r.aoa < np.pi).all()


def test_walls_reflect_heading():

    p = noiseless_params()
    s = hand_state([[9.895, 5.0], [1.0, 1.0]], [0, 1], headings=[0.0, np.pi / 2])
    s1, _ = step(s, p, "crw")
    assert s1.pos[0, 0, 0] == pytest.approx(9.9)
    assert abs(abs(s1.heading[0, 0]) - np.pi) < 1e-9
