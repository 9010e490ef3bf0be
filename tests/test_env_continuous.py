"""Continuous control (``action_type="continuous"``): bounds and clipping, the decision inside the
step kernel, the hybrid timer, determinism, and in-kernel drivers (the potential field included)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmwall.config import load_config
from swarmwall.controllers import continuous, get_controller
from swarmwall.env import make_vec

TINY = ["world.robots_a=3", "world.robots_b=3"]


def wrap_angle(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def tiny(*sets: str):
    return load_config(None, [*TINY, *sets])


def test_bounds_and_clipping():
    vec = make_vec(2, tiny("continuous.turn_rate_max=1.5", "world.speed=0.3"), action_type="continuous", seed=2)
    np.testing.assert_array_equal(vec.action_low, [-1.5, 0.0])
    np.testing.assert_array_equal(vec.action_high, [1.5, 0.3])
    vec.reset(seed=2)
    h0, p0 = vec.state.heading.copy(), vec.state.pos.copy()
    # a turn far beyond the limit and a negative speed: the heading turns by turn_rate_max * dt, nobody moves
    _, _, _, _, info = vec.step(np.broadcast_to([40.0, -3.0], (2, 6, 2)))
    np.testing.assert_allclose(wrap_angle(vec.state.heading - h0), 1.5 * 0.1, atol=1e-12)
    np.testing.assert_array_equal(vec.state.pos, p0)
    assert (info["mode"] == continuous.STANDSTILL).all() and not vec.state.moving.any()
    # a speed beyond world.speed moves at world.speed; a speed inside the bounds moves at that speed
    vec.step(np.broadcast_to([0.0, 9.0], (2, 6, 2)))
    speeds = np.hypot(vec.state.vel[..., 0], vec.state.vel[..., 1])
    assert speeds.max() == pytest.approx(0.3) and (speeds <= 0.3 + 1e-12).all()
    vec.step(np.broadcast_to([0.0, 0.1], (2, 6, 2)))
    speeds = np.hypot(vec.state.vel[..., 0], vec.state.vel[..., 1])
    assert (speeds <= 0.1 + 1e-12).all() and speeds.max() == pytest.approx(0.1)
    assert (vec.state.ctrl == continuous.MOVING).all()
    for bad, match in [(np.full((2, 6, 2), np.nan), "finite"), (np.zeros((2, 6)), "shape"),
                       (np.full((2, 6, 2), "1"), "real numbers")]:
        with pytest.raises(ValueError, match=match):
            vec.step(bad)


def test_the_decision_is_the_numba_plugin_in_the_step_kernel(monkeypatch):
    """No per-robot Python: the env writes the (B, N, 2) record and makes one kernel call per step."""
    import swarmwall.simulation as simulation

    spec = get_controller("continuous")
    assert hasattr(spec.decide, "py_func") and spec.python is None and not spec.needs_policy
    vec = make_vec(2, tiny(), action_type="continuous", seed=1)
    vec.reset(seed=1)
    calls = []
    original = simulation.advance
    monkeypatch.setattr(simulation, "advance", lambda *a, **k: calls.append(a[3]) or original(*a, **k))
    actions = np.random.default_rng(0).uniform(vec.action_low, vec.action_high, (2, 6, 2))
    vec.step(actions)
    assert len(calls) == 1 and calls[0].spec is spec
    np.testing.assert_array_equal(calls[0].params.actions, actions)  # what the kernel read, clipped already


def _run(vec, actions):
    vec.reset(seed=5)
    out = []
    for a in actions:
        vec.step(a)
        out.append(np.concatenate([vec.state.pos, vec.state.heading[..., None]], -1))
    return np.stack(out)


def test_same_seed_and_actions_give_the_same_trajectory():
    actions = np.random.default_rng(3).uniform([-2, 0], [2, 0.2], (30, 2, 6, 2))
    a = _run(make_vec(2, tiny(), action_type="continuous"), actions)
    b = _run(make_vec(2, tiny(), action_type="continuous"), actions)
    np.testing.assert_array_equal(a, b)
    c = _run(make_vec(2, tiny(), action_type="continuous"), actions[::-1])
    assert not np.array_equal(a, c)


def test_the_hybrid_timer_commits_a_robot_that_stops():
    cfg = tiny("controller.timer_s=0.5", "world.arena=3.0")  # hold 5 steps; nestmates often meet
    hold = 5
    go = np.broadcast_to([0.7, 0.2], (1, 6, 2)).copy()
    # every robot stops at once: nobody moves, so no timer is reset; all stand hold steps in all
    vec = make_vec(1, cfg, action_type="continuous", hybrid=True, seed=0)
    vec.reset(seed=0)
    _, _, _, _, info = vec.step(np.zeros((1, 6, 2)))
    for k in range(hold - 1):
        assert info["committed"].all() and (vec.state.timer == hold - 1 - k).all()
        h = vec.state.heading.copy()
        _, _, _, _, info = vec.step(go)
        assert (vec.state.ctrl == continuous.STANDSTILL).all() and (vec.state.heading == h).all()
    assert not info["committed"].any()
    vec.step(go)
    assert (vec.state.ctrl == continuous.MOVING).all() and vec.state.moving.all()
    # robot 0 stops once while the others move: a moving nestmate within r_enc resets its timer
    vec.reset(seed=0)
    stop = go.copy()
    stop[0, 0] = [0.0, 0.0]
    vec.step(stop)
    assert vec.state.timer[0, 0] == hold - 1
    resets = 0
    for _ in range(3 * hold):
        r, timer, heading = vec.readings, int(vec.state.timer[0, 0]), vec.state.heading[0, 0]
        reset = bool(((r.valid[0, 0] == 1) & (r.same[0, 0] == 1) & (r.dist[0, 0] < cfg.sensing.r_enc)
                      & (r.moving[0, 0] == 1)).any())
        vec.step(go)
        if timer > 0:  # committed: still, heading kept, timer down or reset by a moving nestmate
            resets += reset
            assert vec.state.timer[0, 0] == (hold - 1 if reset else timer - 1)
            assert vec.state.ctrl[0, 0] == continuous.STANDSTILL and vec.state.heading[0, 0] == heading
            assert not vec.state.moving[0, 0]
        else:  # free again: it moves as asked
            assert vec.state.ctrl[0, 0] == continuous.MOVING and vec.state.moving[0, 0]
    assert resets > 0
    # without hybrid a stop lasts one step
    free = make_vec(1, cfg, action_type="continuous", seed=0)
    free.reset(seed=0)
    free.step(stop)
    assert free.state.timer[0, 0] == 0
    free.step(go)
    assert free.state.ctrl[0, 0] == continuous.MOVING


@pytest.mark.parametrize("action_type", ["continuous", "modes"])
def test_a_potential_driven_swarm_moves_as_the_potential_controller(action_type):
    """The driven swarm's robots make the potential field's decision inside the kernel: with the
    learners standing still, the driven robots' velocities are those of ``potential.velocity``."""
    from swarmwall.controllers import potential

    vec = make_vec(1, tiny(), action_type=action_type, driven_swarm="b", driver="potential", seed=4)
    vec.reset(seed=4)
    assert list(vec.learners) == [True] * 3 + [False] * 3
    still = np.zeros((1, 6, 2)) if action_type == "continuous" else np.full((1, 6), 2)
    for _ in range(3):
        r, s, p = vec.readings, vec.state, vec.session.params
        c = potential.params(vec.cfg, vec.cfg.potential)
        want = [potential.velocity(0, i, s.heading[0, i], np.nan, s.vel[0], r.nbr, r.dist, r.aoa, r.same, r.valid,
                                   p, c) for i in range(3, 6)]
        vec.step(still)
        got = vec.state.vel[0, 3:]
        moved = np.abs(np.array(want)).sum(1) > 0
        # a wall reflects the velocity; elsewhere it is the potential field's
        inside = ((vec.state.pos[0, 3:] > p.radius + 0.05) & (vec.state.pos[0, 3:] < p.arena - p.radius - 0.05)).all(1)
        np.testing.assert_allclose(got[inside], np.array(want)[inside], atol=1e-12)
        assert moved.any()
