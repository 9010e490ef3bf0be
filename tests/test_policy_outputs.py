"""A policy's outputs enter the kernels only as integer modes 0..3, one per free robot: anything else
is one error naming the robot, in the batched env and in ``simulation.run`` alike."""

from __future__ import annotations

import numpy as np
import pytest

from swarmwall.config import load_config
from swarmwall.env import make_vec
from swarmwall.errors import SwarmwallError
from swarmwall.simulation import PolicyOutputError, run


def small(steps: int = 3):
    return load_config(None, ["world.robots_a=4", "world.robots_b=4", f"run.steps={steps}", "run.reps=2",
                              "controller.name=rl"])


def constant(value):
    return lambda tokens, mask: np.full(tokens.shape[:-2], value)


@pytest.mark.parametrize("bad", [9, -3, 1.7, 4, np.nan, np.inf], ids=repr)
def test_bad_policy_outputs_are_refused_naming_the_robot(bad):
    vec = make_vec(1, small(), policy=constant(bad))
    vec.reset(seed=0)
    with pytest.raises(PolicyOutputError, match=r"robot 0 of world 0") as err:
        vec.step(None)
    assert isinstance(err.value, SwarmwallError) and "\n" not in str(err.value)
    with pytest.raises(PolicyOutputError, match="robot 0 of world 0|integer mode"):
        run(small(), policy=constant(bad))


def test_the_first_bad_robot_is_named_and_wrong_counts_are_refused():
    def one_bad(tokens, mask):
        out = np.zeros(tokens.shape[:-2], np.int64)
        out[..., 5] = 7
        return out

    vec = make_vec(2, small(), policy=one_bad)
    vec.reset(seed=0)
    with pytest.raises(PolicyOutputError, match="mode 7 for robot 5 of world 0"):
        vec.step(None)
    vec = make_vec(1, small(), policy=lambda t, m: np.zeros(3, np.int64))
    vec.reset(seed=0)
    with pytest.raises(PolicyOutputError, match="3 value"):
        vec.step(None)
    for wrong in ("1", True):
        vec = make_vec(1, small(), policy=constant(wrong))
        vec.reset(seed=0)
        with pytest.raises(PolicyOutputError, match="type"):
            vec.step(None)


def test_exact_integer_floats_act_like_the_integers():
    a = run(small(20), policy=constant(2.0))
    b = run(small(20), policy=constant(np.int64(2)))
    np.testing.assert_array_equal(a.metrics, b.metrics)
    assert a.metric("n_standstill")[:, -1].sum() > 0
