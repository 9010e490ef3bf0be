"""Observation formats, numeric infos and the action rule, the same in the three front ends."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
gymnasium = pytest.importorskip("gymnasium")

with warnings.catch_warnings():
    warnings.simplefilter("ignore", DeprecationWarning)
    from pettingzoo.test import parallel_api_test

from swarmwall.config import load_config  # noqa: E402
from swarmwall.env import GYM_ID, make_vec, parallel_env  # noqa: E402
from swarmwall.env.spaces import check_actions  # noqa: E402


def small():
    return load_config(None, ["world.robots_a=6", "world.robots_b=5", "run.case=3"])


def test_flat_holds_the_dict_numbers_in_every_front_end():
    vd, vf = make_vec(2, small(), seed=3), make_vec(2, small(), seed=3, obs_format="flat")
    od, _ = vd.reset()
    of, _ = vf.reset()
    acts = np.random.default_rng(0).integers(0, 4, (5, 2, vd.n_agents))
    for a in acts:
        assert of.shape == (2, 11, 7, 4) and of.dtype == np.float32
        np.testing.assert_array_equal(of[..., :3], od["tokens"])
        np.testing.assert_array_equal(of[..., 3], od["mask"].astype(np.float32))
        od, *_ = vd.step(a)
        of, *_ = vf.step(a)
    assert od["mask"].any() and not od["mask"].all()  # both present and absent slots were compared

    pd, pf = parallel_env(small(), max_cycles=5), parallel_env(small(), max_cycles=5, obs_format="flat")
    obs_d, _ = pd.reset(seed=1)
    obs_f, _ = pf.reset(seed=1)
    space = pf.observation_space("a_0")
    assert space.shape == (7, 4) and space.dtype == np.float32
    for a in pd.possible_agents:
        assert space.contains(obs_f[a])
        np.testing.assert_array_equal(obs_f[a][:, :3], obs_d[a]["tokens"])
        np.testing.assert_array_equal(obs_f[a][:, 3], obs_d[a]["mask"])

    gd = gymnasium.make(GYM_ID, cfg=small(), max_steps=5)
    gf = gymnasium.make(GYM_ID, cfg=small(), max_steps=5, obs_format="flat")
    o_d, _ = gd.reset(seed=2)
    o_f, _ = gf.reset(seed=2)
    assert gf.observation_space.shape == (11, 7, 4) and gf.observation_space.contains(o_f)
    np.testing.assert_array_equal(o_f, np.concatenate([o_d["tokens"], o_d["mask"][..., None]], -1))
    with pytest.raises(ValueError, match="obs_format"):
        make_vec(1, small(), obs_format="box")


def test_flat_parallel_api_and_check_env():
    parallel_api_test(parallel_env(small(), max_cycles=20, obs_format="flat"), num_cycles=25)
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(GYM_ID, cfg=small(), max_steps=10, obs_format="flat")
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")
        check_env(env.unwrapped, skip_render_check=True)


def _numeric(value) -> bool:
    return np.asarray(value).dtype.kind in "biuf"


def test_infos_are_numeric_and_named_in_metadata():
    env = parallel_env(small(), max_cycles=3)
    _, infos = env.reset(seed=0)
    _, _, _, _, infos = env.step(dict.fromkeys(env.agents, 2))
    names = env.metadata["metric_names"]
    for info in infos.values():
        assert all(_numeric(v) for v in info.values()), info
        assert info["metrics"].shape == (len(names),)
        assert env.metadata["mode_names"][info["mode"]] == "standstill"
    by_name = env.world_metrics()
    assert list(by_name) == list(names)
    np.testing.assert_array_equal(infos["a_0"]["metrics"], list(by_name.values()))

    g = gymnasium.make(GYM_ID, cfg=small(), max_steps=3)
    g.reset(seed=0)
    _, _, _, _, info = g.step(g.action_space.sample())
    assert all(_numeric(v) for v in info.values()), info
    assert info["metrics"].shape == (len(g.unwrapped.metadata["metric_names"]),)
    assert g.unwrapped.world_metrics()["mixing"] == info["metrics"][2]


BAD = [2.7, -0.5, "1", True, None, 4, -1, float("nan"), [1]]


@pytest.mark.parametrize("bad", BAD, ids=repr)
def test_bad_actions_are_refused_by_every_front_end(bad):
    env = parallel_env(small(), max_cycles=3)
    env.reset(seed=0)
    acts = dict.fromkeys(env.agents, 0)
    acts["b_2"] = bad
    with pytest.raises(ValueError, match="b_2"):
        env.step(acts)

    vec = make_vec(1, small())
    vec.reset(seed=0)
    a = np.zeros((1, vec.n_agents), dtype=object)
    a[0, 3] = bad
    if np.asarray(bad).ndim == 0:  # the same value inside an array of its own type
        typed = np.full((1, vec.n_agents), bad) if not isinstance(bad, list) else a
        for arr in (a, typed):
            with pytest.raises(ValueError, match="mode"):
                vec.step(arr)
    g = gymnasium.make(GYM_ID, cfg=small(), max_steps=3)
    g.reset(seed=0)
    if np.asarray(bad).ndim == 0:
        with pytest.raises(ValueError, match="mode"):
            g.step(np.full(vec.n_agents, bad))


def test_good_actions_and_the_rule_itself():
    env = parallel_env(small(), max_cycles=3)
    env.reset(seed=0)
    acts = {a: v for a, v in zip(env.agents, [0, 1, 2, 3, np.int64(2), np.uint8(1), 3.0, np.float32(1.0), 2,
                                              np.array(3), 0], strict=True)}
    env.step(acts)  # integers of any type, and floats that are exact integers
    assert check_actions([[0, 3.0]], (1, 2)).dtype == np.int8
    with pytest.raises(ValueError, match="shape"):
        check_actions([0, 1], (1, 2))
    with pytest.raises(ValueError, match=r"got 2\.7 at \(0, 1\)"):
        check_actions([[0, 2.7]], (1, 2))
