"""Every client library takes the continuous-control env (``action_type="continuous"``) with its
own defaults, in both observation formats: a short rollout and one update each, on a tiny world
(as tests/test_marl_clients.py does for the four modes)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
gymnasium = pytest.importorskip("gymnasium")

from swarmwall.config import load_config  # noqa: E402
from swarmwall.env import GYM_ID, parallel_env  # noqa: E402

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


def _one_update(obs: list, actions, rewards) -> float:
    """One policy-gradient step of a small Gaussian policy on a rollout's observation leaves
    (T, n, ...), continuous actions (T, n, 2) and rewards (T, n, 1); returns how far its weights
    moved (> 0: gradients flowed from the library's tensors)."""
    import torch

    x = torch.cat([o.float().reshape(*o.shape[:2], -1) for o in obs], dim=-1)
    net = torch.nn.Linear(x.shape[-1], 2)
    before = net.weight.detach().clone()
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    logp = torch.distributions.Normal(net(x), 1.0).log_prob(actions.float()).sum(-1)
    loss = -(logp * (rewards.float().squeeze(-1) - rewards.float().mean())).mean() - logp.mean()
    opt.zero_grad()
    loss.backward()
    opt.step()
    return float((net.weight.detach() - before).abs().sum())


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


@pytest.mark.parametrize("obs_format", FORMATS)
def test_stable_baselines3_on_the_gymnasium_env(obs_format):
    pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed (the examples extra)")
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env

    env = gymnasium.make(GYM_ID, cfg=tiny(), max_steps=20, obs_format=obs_format, **CONT)
    check_env(env.unwrapped)
    model = PPO("MultiInputPolicy" if obs_format == "dict" else "MlpPolicy", env, n_steps=16, batch_size=16,
                n_epochs=1, device="cpu", seed=0)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(16)
    assert model.num_timesteps == 16
    assert any((p.detach() != b).any() for p, b in zip(model.policy.parameters(), before, strict=True))


@pytest.mark.parametrize("obs_format", FORMATS)
def test_supersuit_to_stable_baselines3(obs_format):
    ss = pytest.importorskip("supersuit", reason="supersuit is not installed (the marl extra)")
    pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed (the examples extra)")
    from stable_baselines3 import PPO

    robots = ss.pettingzoo_env_to_vec_env_v1(parallel_env(tiny(), max_cycles=20, obs_format=obs_format, **CONT))
    vec = ss.concat_vec_envs_v1(robots, 2, num_cpus=0, base_class="stable_baselines3")
    assert vec.num_envs == 12 and vec.action_space.shape == (2,)
    model = PPO("MultiInputPolicy" if obs_format == "dict" else "MlpPolicy", vec, n_steps=8, batch_size=24,
                n_epochs=1, device="cpu")
    model.learn(96)
    assert model.num_timesteps == 96
    vec.close()


@pytest.mark.parametrize(("obs_format", "groups", "algorithm", "driven"),
                         [("dict", "swarm", "mappo", None), ("flat", "agents", "ippo", "b")])
def test_benchmarl_continuous_task(tmp_path, obs_format, groups, algorithm, driven):
    pytest.importorskip("benchmarl", reason="benchmarl is not installed (the marl extra)")
    from benchmarl.algorithms import IppoConfig, MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from swarmwall.env.benchmarl import SwarmWallTask

    task = SwarmWallTask.WALLING.get_task({"obs_format": obs_format, "group_map": groups, "max_cycles": 30,
                                           "driven_swarm": driven, "driver": "potential", "overrides": TINY,
                                           **CONT})
    c = ExperimentConfig.get_from_yaml()
    c.sampling_device = c.train_device = c.buffer_device = "cpu"
    c.max_n_frames = c.on_policy_collected_frames_per_batch = 30
    c.on_policy_n_envs_per_worker = 1
    c.on_policy_n_minibatch_iters, c.on_policy_minibatch_size = 1, 30
    c.evaluation = c.render = c.create_json = c.checkpoint_at_end = False
    c.loggers = []
    c.save_folder = str(tmp_path)
    algo = {"mappo": MappoConfig, "ippo": IppoConfig}[algorithm].get_from_yaml()
    mlp = MlpConfig.get_from_yaml()
    exp = Experiment(task=task, algorithm_config=algo, model_config=mlp, critic_model_config=mlp, seed=0, config=c)
    assert exp.continuous_actions
    before = [p.detach().clone() for p in exp.policy.parameters()]
    exp.run()
    assert exp.n_iters_performed == 1 and exp.total_frames == 30
    assert any((p.detach() != b).any() for p, b in zip(exp.policy.parameters(), before, strict=True))
    g = next(iter(exp.group_map))
    assert exp.action_spec[g, "action"].shape[-1] == 2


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
