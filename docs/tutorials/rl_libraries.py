"""Use the swarmwall environment from Stable-Baselines3 (through SuperSuit) and from TorchRL.

    python docs/tutorials/rl_libraries.py              # a short PPO run and a TorchRL rollout
    python docs/tutorials/rl_libraries.py --steps 256  # what the tests run

Needs the env, examples and marl extras (`make` installs them all). Every robot is one agent of a
PettingZoo ParallelEnv; both libraries share one policy over all robots (parameter sharing).
"""

from __future__ import annotations

import argparse

import numpy as np

from swarmwall.config import load_config
from swarmwall.env import parallel_env
from swarmwall.world.layouts import get_layout


def sb3_ppo(cfg, steps: int) -> float:
    """Train SB3's PPO with an MLP on the flat observations for ``steps`` env steps; the mean
    reward per robot and step of the trained (deterministic) policy on a fresh episode."""
    import supersuit as ss
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed

    # one world of N robots -> N SB3 sub-environments; flat observations are a Box((7, 4))
    robots = ss.pettingzoo_env_to_vec_env_v1(parallel_env(cfg, max_cycles=200, obs_format="flat"))
    vec = ss.concat_vec_envs_v1(robots, 1, num_cpus=0, base_class="stable_baselines3")
    vec.venv.reset(seed=0)  # world i of the stack: seed i; each reset moves it on to its next replication
    set_random_seed(0)  # torch and NumPy (PPO's own seed= does not reach through SuperSuit's wrapper)
    model = PPO("MlpPolicy", vec, n_steps=64, batch_size=256, n_epochs=1, verbose=0)
    model.learn(total_timesteps=steps)

    env = parallel_env(cfg, max_cycles=50, obs_format="flat")
    obs, _ = env.reset(seed=1)
    rewards = []
    while env.agents:
        agents = list(env.agents)
        actions, _ = model.predict(np.stack([obs[a] for a in agents]), deterministic=True)
        obs, rew, *_ = env.step(dict(zip(agents, actions.tolist(), strict=True)))
        rewards.append(np.mean(list(rew.values())))
    return float(np.mean(rewards))


def torchrl_rollout(cfg, steps: int) -> tuple[int, ...]:
    """A TorchRL rollout of random actions: every robot in one group, tensors (steps, robots, ...)."""
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import MarlGroupMapType

    env = PettingZooWrapper(env=parallel_env(cfg, max_cycles=steps, obs_format="flat"),
                            group_map=MarlGroupMapType.ALL_IN_ONE_GROUP, categorical_actions=True, seed=0)
    td = env.rollout(steps)
    return tuple(td["agents", "observation"].shape)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="PPO training steps (env steps of all robots)")
    parser.add_argument("--case", default="uniform", help="layout, by name or number")
    args = parser.parse_args()
    cfg = load_config(None, [f"run.case={get_layout(args.case).number}"])
    print(f"SB3 PPO, {args.steps} steps: mean reward per robot-step {sb3_ppo(cfg, args.steps):.4f}")
    print(f"TorchRL rollout: observation tensor {torchrl_rollout(cfg, 20)} (steps, robots, neighbours, features)")


if __name__ == "__main__":
    main()
