"""Every client library takes the env with its own defaults, in both observation formats: a short
rollout and one update each, on a tiny world. Each test skips, with the reason, only when its
library is not installed (the ``marl`` and ``examples`` extras, which ``make test`` installs)."""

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
ACTIONS = ["modes", "continuous"]  # the four modes; turn rate and speed (tests/test_marl_continuous.py has the rest)
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::UserWarning")


def tiny():
    return load_config(None, TINY)


@pytest.mark.parametrize("obs_format", FORMATS)
def test_gymnasium_and_pettingzoo_checkers(obs_format):
    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import parallel_api_test

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")
        check_env(gymnasium.make(GYM_ID, cfg=tiny(), max_steps=10, obs_format=obs_format).unwrapped,
                  skip_render_check=True)
    parallel_api_test(parallel_env(tiny(), max_cycles=10, obs_format=obs_format), num_cycles=12)


def _one_update(obs: list, actions, rewards) -> float:
    """One policy-gradient step of a small torch network on a rollout's observation leaves (T, n, ...),
    actions (T, n) (modes; a categorical policy) or (T, n, 2) floats (continuous; a unit Gaussian)
    and rewards (T, n, 1); returns how far its weights moved (> 0: gradients flowed from the
    library's tensors)."""
    import torch

    x = torch.cat([o.float().reshape(*o.shape[:2], -1) for o in obs], dim=-1)
    continuous = actions.dtype.is_floating_point
    net = torch.nn.Linear(x.shape[-1], 2 if continuous else 4)
    before = net.weight.detach().clone()
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    if continuous:
        logp = torch.distributions.Normal(net(x), 1.0).log_prob(actions.float()).sum(-1)
    else:
        logp = torch.log_softmax(net(x), -1).gather(-1, actions.long().unsqueeze(-1)).squeeze(-1)
    loss = -(logp * (rewards.float().squeeze(-1) - rewards.float().mean())).mean() - logp.mean()
    opt.zero_grad()
    loss.backward()
    opt.step()
    return float((net.weight.detach() - before).abs().sum())


@pytest.mark.parametrize("obs_format", FORMATS)
def test_torchrl_pettingzoo_wrapper_defaults(obs_format):
    """``PettingZooWrapper(env=parallel_env(...))`` exactly as TorchRL's docs show it: no arguments."""
    pytest.importorskip("torchrl", reason="torchrl is not installed (the marl extra)")
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    env = PettingZooWrapper(env=parallel_env(tiny(), case=2, max_cycles=20, obs_format=obs_format))
    assert env.group_map == {"a": ["a_0", "a_1", "a_2"], "b": ["b_0", "b_1", "b_2"]}  # TorchRL's own default
    td = env.rollout(6)
    obs = td["a", "observation"]
    leaves = [obs["tokens"], obs["mask"]] if obs_format == "dict" else [obs]
    assert leaves[0].shape[:2] == (6, 3)
    if obs_format == "dict":
        assert obs["mask"].dtype.is_floating_point is False and obs["tokens"].shape == (6, 3, 7, 3)
    assert _one_update(leaves, td["a", "action"], td["next", "a", "reward"]) > 0


@pytest.mark.parametrize("obs_format", FORMATS)
def test_torchrl_make_env_groups_and_gym_wrapper(obs_format):
    pytest.importorskip("torchrl", reason="torchrl is not installed (the marl extra)")
    from torchrl.envs.libs.gym import GymWrapper

    from swarmwall.env.torchrl import make_env

    one = make_env(tiny(), max_cycles=20, obs_format=obs_format, seed=1)
    assert one.group_map == {"agents": [f"{s}_{i}" for s in "ab" for i in range(3)]}
    by_swarm = make_env(tiny(), group_map="swarm", max_cycles=20, obs_format=obs_format, seed=1)
    assert list(by_swarm.group_map) == ["a", "b"]
    td1, td2 = one.rollout(4), by_swarm.rollout(4)
    if obs_format == "flat":
        np.testing.assert_array_equal(td1["agents", "observation"][0, :3], td2["a", "observation"][0])  # same seed
    # the Gymnasium team env through TorchRL's GymWrapper (its mask: Box int8 of shape (N, K))
    genv = GymWrapper(gymnasium.make(GYM_ID, cfg=tiny(), max_steps=20, obs_format=obs_format),
                      categorical_action_encoding=True)
    td = genv.rollout(5)
    leaves = [td["tokens"], td["mask"]] if obs_format == "dict" else [td["observation"]]
    assert leaves[0].shape[:2] == (5, 6) and td["action"].shape == (5, 6)
    assert _one_update(leaves, td["action"], td["next", "reward"].expand(5, 6).unsqueeze(-1)) > 0


@pytest.mark.parametrize("action_type", ACTIONS)
@pytest.mark.parametrize("obs_format", FORMATS)
def test_stable_baselines3_on_the_gymnasium_env(obs_format, action_type):
    pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed (the examples extra)")
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env

    env = gymnasium.make(GYM_ID, cfg=tiny(), max_steps=20, obs_format=obs_format, action_type=action_type)
    check_env(env.unwrapped)
    model = PPO("MultiInputPolicy" if obs_format == "dict" else "MlpPolicy", env, n_steps=16, batch_size=16,
                n_epochs=1, device="cpu", seed=0)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(16)
    assert model.num_timesteps == 16
    assert any((p.detach() != b).any() for p, b in zip(model.policy.parameters(), before, strict=True))


@pytest.mark.parametrize("action_type", ACTIONS)
@pytest.mark.parametrize("obs_format", FORMATS)
def test_supersuit_to_stable_baselines3(obs_format, action_type):
    ss = pytest.importorskip("supersuit", reason="supersuit is not installed (the marl extra)")
    pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed (the examples extra)")
    from stable_baselines3 import PPO

    robots = ss.pettingzoo_env_to_vec_env_v1(parallel_env(tiny(), max_cycles=20, obs_format=obs_format,
                                                          action_type=action_type))
    vec = ss.concat_vec_envs_v1(robots, 2, num_cpus=0, base_class="stable_baselines3")
    assert vec.num_envs == 12 and vec.action_space.shape == ((2,) if action_type == "continuous" else ())
    # no seed=: SB3's seed() does not reach through SuperSuit's concatenated env (examples/supersuit_sb3_ppo.py)
    model = PPO("MultiInputPolicy" if obs_format == "dict" else "MlpPolicy", vec, n_steps=8, batch_size=24,
                n_epochs=1, device="cpu")
    model.learn(96)
    assert model.num_timesteps == 96
    vec.close()


BENCHMARL_RUNS = [("dict", "swarm", "mappo", None, "sm", "modes"), ("flat", "agents", "iql", "b", "sm", "modes"),
                  ("dict", "swarm", "mappo", None, "sm", "continuous"),
                  ("flat", "agents", "ippo", "b", "potential", "continuous")]


@pytest.mark.parametrize(("obs_format", "groups", "algorithm", "driven", "driver", "action_type"), BENCHMARL_RUNS)
def test_benchmarl_task_from_the_package(tmp_path, obs_format, groups, algorithm, driven, driver, action_type):
    pytest.importorskip("benchmarl", reason="benchmarl is not installed (the marl extra)")
    from benchmarl.algorithms import IppoConfig, IqlConfig, MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from swarmwall.env.benchmarl import SwarmWallTask

    task = SwarmWallTask.WALLING.get_task({"obs_format": obs_format, "group_map": groups, "max_cycles": 30,
                                           "driven_swarm": driven, "driver": driver, "action_type": action_type,
                                           "overrides": TINY})
    c = ExperimentConfig.get_from_yaml()
    c.sampling_device = c.train_device = c.buffer_device = "cpu"
    c.max_n_frames = c.on_policy_collected_frames_per_batch = c.off_policy_collected_frames_per_batch = 30
    c.on_policy_n_envs_per_worker = c.off_policy_n_envs_per_worker = 1
    c.on_policy_n_minibatch_iters, c.on_policy_minibatch_size = 1, 30
    c.off_policy_n_optimizer_steps, c.off_policy_train_batch_size, c.off_policy_memory_size = 1, 16, 300
    c.evaluation = c.render = c.create_json = c.checkpoint_at_end = False
    c.loggers = []
    c.save_folder = str(tmp_path)
    algo = {"mappo": MappoConfig, "iql": IqlConfig, "ippo": IppoConfig}[algorithm].get_from_yaml()
    mlp = MlpConfig.get_from_yaml()
    exp = Experiment(task=task, algorithm_config=algo, model_config=mlp, critic_model_config=mlp, seed=0, config=c)
    assert exp.continuous_actions == (action_type == "continuous")
    before = [p.detach().clone() for p in exp.policy.parameters()]
    exp.run()
    assert exp.n_iters_performed == 1 and exp.total_frames == 30
    assert any((p.detach() != b).any() for p, b in zip(exp.policy.parameters(), before, strict=True))
    want = {"a": 3, "b": 3} if groups == "swarm" else {"agents": 3 if driven else 6}
    assert {g: len(agents) for g, agents in exp.group_map.items()} == want
    g = next(iter(want))
    spec = exp.observation_spec[g, "observation"]
    if obs_format == "flat":
        assert spec.shape == (want[g], 28)
    else:
        assert spec["tokens"].shape == (want[g], 21) and spec["mask"].shape == (want[g], 7)
    if action_type == "continuous":
        assert exp.action_spec[g, "action"].shape == (want[g], 2)


def test_benchmarl_task_defaults_and_bad_parameters():
    pytest.importorskip("benchmarl", reason="benchmarl is not installed (the marl extra)")
    from swarmwall.env.benchmarl import SwarmWallTask, TaskConfig

    task = SwarmWallTask.WALLING.get_task()
    assert task.config == TaskConfig().__dict__ and task.max_steps(None) == load_config().rl.episode_steps
    assert SwarmWallTask.WALLING.get_task({"max_cycles": 40}).max_steps(None) == 40
    with pytest.raises(TypeError, match="robots"):
        SwarmWallTask.WALLING.get_task({"robots": 3})
    with pytest.raises(ValueError, match="group_map"):
        SwarmWallTask.WALLING.get_task({"group_map": "pairs"})
    with pytest.raises(ValueError, match="driver"):
        SwarmWallTask.WALLING.get_task({"driven_swarm": "b", "driver": "dqn"})
    with pytest.raises(ValueError, match="action_type"):
        SwarmWallTask.WALLING.get_task({"action_type": "velocity"})


def test_a_missing_library_is_one_line(monkeypatch):
    import importlib
    import sys

    monkeypatch.setitem(sys.modules, "benchmarl", None)  # as if it were not installed
    monkeypatch.delitem(sys.modules, "swarmwall.env.benchmarl", raising=False)
    with pytest.raises(ImportError, match=r"^swarmwall.env.benchmarl needs benchmarl: pip install 'swarmwall\[marl\]'"):
        importlib.import_module("swarmwall.env.benchmarl")
    from swarmwall.env.torchrl import make_env

    monkeypatch.setitem(sys.modules, "torchrl.envs.libs.pettingzoo", None)
    with pytest.raises(ImportError, match=r"^swarmwall.env.torchrl needs torchrl: pip install") as err:
        make_env(tiny())
    assert "\n" not in str(err.value)
