"""One swarm driven by a built-in controller while the other learns (``driven_swarm``, ``driver``)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmwall.config import load_config
from swarmwall.controllers.rl import AVOID_NON_NESTMATE, RANDOM_WALK, STANDSTILL
from swarmwall.env import make_vec


def meeting(*more):
    return load_config(None, ["world.robots_a=6", "world.robots_b=6", "run.case=3", *more])


def sm_rule(state, readings, params, row, i):
    """The SM's choice for one free robot, written out robot by robot from its readings."""
    others = [readings.dist[row, i, s] for s in range(readings.dist.shape[2])
              if readings.valid[row, i, s] and not readings.same[row, i, s]]
    wall_over = state.ctrl[row, i] in (STANDSTILL, AVOID_NON_NESTMATE)
    if wall_over and any(d < params.safe_dist for d in others):
        return AVOID_NON_NESTMATE
    return STANDSTILL if any(d < params.r_enc for d in others) else RANDOM_WALK


def test_a_driven_sm_swarm_walls_by_the_sm_rule_and_ignores_actions():
    vec = make_vec(2, meeting(), driven_swarm="b", driver="sm", seed=3)
    other = make_vec(2, meeting(), driven_swarm="b", driver="sm", seed=3)
    assert vec.learners.tolist() == [True] * 6 + [False] * 6
    vec.reset()
    other.reset()
    rng = np.random.default_rng(0)
    seen = {STANDSTILL: 0, AVOID_NON_NESTMATE: 0, RANDOM_WALK: 0}
    for _ in range(150):
        acts = rng.integers(0, 4, (2, 12))
        junk = acts.copy()
        junk[:, 6:] = rng.integers(0, 4, (2, 6))  # the driven swarm's entries are ignored
        state, readings = vec.state, vec.readings
        free = state.timer == 0
        want = {(r, i): sm_rule(state, readings, vec.session.params, r, i) for r in range(2) for i in range(6, 12)
                if free[r, i]}
        obs, rew, _, _, info = vec.step(acts)
        obs2, rew2, _, _, _ = other.step(junk)
        np.testing.assert_array_equal(obs["tokens"], obs2["tokens"])
        np.testing.assert_array_equal(rew, rew2)
        for (r, i), mode in want.items():
            assert info["mode"][r, i] == mode, (r, i)
            seen[mode] += 1
    assert all(n > 0 for n in seen.values()), seen  # walls, their ends and plain walking all happened


def test_a_crw_driver_only_walks_and_the_learners_keep_their_modes():
    vec = make_vec(1, meeting(), driven_swarm="a", driver="crw", seed=1)
    vec.reset()
    for _ in range(40):
        _, _, _, _, info = vec.step(np.full((1, 12), STANDSTILL))
        assert (info["mode"][0, :6] == RANDOM_WALK).all() and (info["mode"][0, 6:] == STANDSTILL).all()


def test_a_policy_is_asked_for_the_free_learners_only():
    asked = []

    def policy(tokens, mask):
        asked.append(tokens.shape[1])
        return np.full(tokens.shape[:-2], STANDSTILL)

    vec = make_vec(1, meeting(), driven_swarm="b", policy=policy, seed=0)
    vec.reset()
    vec.step(None)
    assert asked == [6]  # the six robots of swarm A, all free at the start


def test_the_pettingzoo_env_has_the_learners_as_agents():
    pytest.importorskip("pettingzoo")
    from pettingzoo.test import parallel_api_test

    from swarmwall.env import parallel_env

    env = parallel_env(meeting(), max_cycles=15, driven_swarm="a")
    assert env.possible_agents == [f"b_{i}" for i in range(6)] and env.swarm_groups() == {"b": env.possible_agents}
    obs, _ = env.reset(seed=0)
    assert set(obs) == set(env.possible_agents) and env.state().shape == (12, 4)
    parallel_api_test(parallel_env(meeting(), max_cycles=15, driven_swarm="b", obs_format="flat"), num_cycles=20)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"driven_swarm": "b", "driver": "potential", "controller": "sm"}, "controller 'rl'"),
    ({"action_type": "continuous", "controller": "sm"}, "controller must be 'rl'"),
    ({"hybrid": True}, "continuous"),
    ({"action_type": "velocity"}, "action_type"),
    ({"driven_swarm": "c"}, "driven_swarm"),
    ({"driven_swarm": "b", "controller": "sm"}, "controller 'rl'"),
    ({"driver": "dqn"}, "driver"),
])
def test_bad_driven_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_vec(1, meeting(), **kwargs)
