"""Every client library takes the continuous-control env (``action_type="continuous"``) with its
own defaults, in both observation formats: a short rollout and one update each, on a tiny world
(as tests/test_marl_clients.py does for the four modes; SB3, SuperSuit into SB3 and BenchMARL's
MAPPO and IPPO take both action types there)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
gymnasium = pytest.importorskip("gymnasium")

from swarmwall.config import load_config  # noqa: E402
from swarmwall.env import GYM_ID, parallel_env  # noqa: E402
from test_marl_clients import _one_update  # noqa: E402  (a Gaussian policy-gradient step for float actions)

TINY = ["world.robots_a=3", "world.robots_b=3"]
FORMATS = ["dict", "flat"]
CONT = {"action_type": "continuous"}
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::UserWarning")


def tiny():
    return load_config(None, TINY)


@pytest.mark.parametrize("obs_format", FORMATS)
def test_gymnasium_and_pettingzoo_checkers(obs_format):
    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import parallel_api_test

    genv = gymnasium.make(GYM_ID, cfg=tiny(), max_steps=10, obs_format=obs_format, **CONT).unwrapped
    assert genv.action_space.shape == (6, 2) and genv.action_space.dtype == np.float32
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")
        check_env(genv, skip_render_check=True)
    penv = parallel_env(tiny(), max_cycles=10, obs_format=obs_format, **CONT)
    space = penv.action_space("a_0")
    np.testing.assert_array_equal(space.low, [-2.0, 0.0])
    np.testing.assert_array_equal(space.high, np.array([2.0, 0.2], np.float32))
    parallel_api_test(penv, num_cycles=12)


@pytest.mark.parametrize("obs_format", FORMATS)
def test_torchrl_pettingzoo_wrapper_defaults(obs_format):
    pytest.importorskip("torchrl", reason="torchrl is not installed (the marl extra)")
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    env = PettingZooWrapper(env=parallel_env(tiny(), case=2, max_cycles=20, obs_format=obs_format, **CONT))
    spec = env.full_action_spec["a", "action"]
    assert spec.shape == (3, 2) and spec.dtype.is_floating_point
    td = env.rollout(6)
    obs = td["a", "observation"]
    leaves = [obs["tokens"], obs["mask"]] if obs_format == "dict" else [obs]
    assert td["a", "action"].shape == (6, 3, 2)
    assert _one_update(leaves, td["a", "action"], td["next", "a", "reward"]) > 0


@pytest.mark.parametrize("obs_format", FORMATS)
def test_torchrl_make_env_swarm_groups(obs_format):
    pytest.importorskip("torchrl", reason="torchrl is not installed (the marl extra)")
    from swarmwall.env.torchrl import make_env

    env = make_env(tiny(), group_map="swarm", max_cycles=20, obs_format=obs_format, seed=1, **CONT)
    assert list(env.group_map) == ["a", "b"]
    td = env.rollout(4)
    leaves = [td["b", "observation", "tokens"]] if obs_format == "dict" else [td["b", "observation"]]
    assert _one_update(leaves, td["b", "action"], td["next", "b", "reward"]) > 0


@pytest.mark.filterwarnings("ignore")
def test_rllib_ppo_on_continuous_control():
    """examples/rllib_ppo.py with ``--action-type continuous``: RLlib's PPO with its defaults (a Gaussian)."""
    pytest.importorskip("ray.rllib", reason="ray[rllib] dependencies are not installed (the marl extra)")
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "rllib_ppo.py"
    spec = importlib.util.spec_from_file_location("example_rllib_ppo_continuous", path)
    ex = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = ex
    spec.loader.exec_module(ex)
    env = ex.make_env({"overrides": TINY, "max_cycles": 10, "obs_format": "flat", "action_type": "continuous"})
    assert env.action_space["a_0"].shape == (2,)
    results = ex.train(ex.parse(["--iterations", "1", "--batch", "120", "--minibatch", "60", "--epochs", "1",
                                 "--fragment", "20", "--max-cycles", "20", "--action-type", "continuous",
                                 *[f"--set={s}" for s in TINY]]))
    assert len(results) == 1
    assert results[-1]["env_runners"]["num_env_steps_sampled_lifetime"] >= 120 / 6
