"""The MARL libraries of examples/ on the env, each for a few hundred steps (tiny worlds).

Each test skips, with the reason, only when its optional package is not installed (they are in
the ``marl`` extra, which ``make test`` installs)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TINY = ["world.robots_a=6", "world.robots_b=6"]


def example(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # BenchMARL pickles the task class by module name
    spec.loader.exec_module(module)
    return module


def sets(*extra: str) -> list[str]:
    return [f"--set={s}" for s in TINY + list(extra)]


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_torchrl_rollout_and_iql(capsys):
    pytest.importorskip("torchrl", reason="torchrl is not installed (the marl extra)")
    ex = example("torchrl_iql")
    out = ex.train(ex.parse(["--frames", "300", "--batch-frames", "50", "--updates", "4", "--batch", "16",
                             "--max-cycles", "100", "--eval-steps", "30", *sets()]))
    printed = capsys.readouterr().out
    assert "rollout: (5,) steps, observation (5, 12, 7, 4)" in printed
    assert out["frames"] == 300 and out["updates"] == 24
    assert all(np.isfinite(out["losses"])) and np.isfinite(out["greedy"])


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("algorithm", ["mappo", "iql"])
def test_benchmarl_custom_task(tmp_path, algorithm):
    pytest.importorskip("benchmarl", reason="benchmarl is not installed (the marl extra)")
    ex = example("benchmarl_task")
    exp = ex.train(ex.parse(["--algorithm", algorithm, "--frames", "300", "--batch-frames", "100",
                             "--max-cycles", "100", "--out", str(tmp_path), *sets()]))
    assert exp.total_frames == 300 and exp.n_iters_performed == 3
    assert exp.group_map == {"agents": [f"a_{i}" for i in range(6)] + [f"b_{i}" for i in range(6)]}
    assert exp.observation_spec["agents", "observation"].shape == (12, 28)


def test_supersuit_vec_env_feeds_sb3_ppo_mlp():
    pytest.importorskip("supersuit", reason="supersuit is not installed (the marl extra)")
    pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed (the examples extra)")
    from swarmwall.config import load_config

    ex = example("supersuit_sb3_ppo")
    vec = ex.make_vec_env(load_config(None, TINY), copies=2, max_cycles=50, seed=4)
    obs = vec.reset()
    assert obs.shape == (24, 7, 4) and vec.num_envs == 24
    assert not np.array_equal(obs[:12], obs[12:])  # the two copies are different replications
    vec.close()
    out = ex.train(ex.parse(["--steps", "2400", "--copies", "2", "--n-steps", "50", "--batch", "200",
                             "--max-cycles", "60", "--eval-steps", "20", *sets()]))
    assert out["num_envs"] == 24 and out["timesteps"] >= 2400 and np.isfinite(out["reward"])


@pytest.mark.filterwarnings("ignore")
@pytest.mark.parametrize("obs_format", ["flat", "dict"])
def test_rllib_parallel_pettingzoo_env_ppo(obs_format):
    pytest.importorskip("ray.rllib", reason="ray[rllib] dependencies are not installed (the marl extra)")
    ex = example("rllib_ppo")
    env = ex.make_env({"overrides": TINY, "max_cycles": 10, "obs_format": obs_format})
    obs, infos = env.reset(seed=0)
    assert len(obs) == 12 and isinstance(infos["a_0"]["mode"], int)
    assert env.observation_space["a_0"].contains(obs["a_0"])
    results = ex.train(ex.parse(["--iterations", "2", "--batch", "240", "--minibatch", "60", "--epochs", "2",
                                 "--fragment", "20", "--max-cycles", "50", "--obs-format", obs_format, *sets()]))
    assert len(results) == 2
    assert results[-1]["env_runners"]["num_env_steps_sampled_lifetime"] >= 2 * 240 / 12
