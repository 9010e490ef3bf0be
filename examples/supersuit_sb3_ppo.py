"""SuperSuit + Stable-Baselines3: the usual PettingZoo pipeline, ``pettingzoo_env_to_vec_env_v1`` then
``concat_vec_envs_v1``, feeding SB3 PPO with a plain ``MlpPolicy`` on the flat observation format.

    pip install -e '.[env,examples,marl]' -c constraints.txt
    python examples/supersuit_sb3_ppo.py --steps 20000 --copies 2

``pettingzoo_env_to_vec_env_v1`` turns the 60 robots of one world into 60 sub-environments (one
shared policy, parameter sharing as in the paper) and ``concat_vec_envs_v1`` stacks ``--copies``
worlds side by side into one SB3 ``VecEnv``. The copies are copies of one env and would all show
the same replication, so the example resets SuperSuit's concatenated env once with a seed, which
gives copy i the seed ``seed + i`` (SB3's own ``seed()`` does not reach through SuperSuit's
wrapper, so PPO gets no ``seed=``; torch and NumPy are seeded with SB3's ``set_random_seed``). ``MlpPolicy`` takes the
``Box((7, 4))`` of ``obs_format="flat"`` and flattens it; the Dict format would need
``MultiInputPolicy``. A demonstration that the env plugs into the pipeline, not the paper's
training (that is ``swarmwall train``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import supersuit as ss
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed

from swarmwall.config import load_config
from swarmwall.env import parallel_env


def make_vec_env(cfg, copies: int, max_cycles: int, seed: int):
    """``copies`` worlds of every robot as SB3 sub-environments: copies x robots of them."""
    robots = ss.pettingzoo_env_to_vec_env_v1(parallel_env(cfg, max_cycles=max_cycles, obs_format="flat"))
    vec = ss.concat_vec_envs_v1(robots, copies, num_cpus=0, base_class="stable_baselines3")
    vec.venv.reset(seed=seed)  # copy i: seed + i; SB3's next reset() moves each on to its next replication
    return vec


def greedy_reward(model: PPO, cfg, steps: int, seed: int) -> float:
    """Mean per-robot reward of the deterministic policy on one fresh replication."""
    env = parallel_env(cfg, max_cycles=steps, obs_format="flat")
    obs, _ = env.reset(seed=seed)
    total = []
    while env.agents:
        agents = list(env.agents)
        acts, _ = model.predict(np.stack([obs[a] for a in agents]), deterministic=True)
        obs, rew, *_ = env.step(dict(zip(agents, acts.tolist(), strict=True)))
        total.append(np.mean(list(rew.values())))
    return float(np.mean(total))


def train(args) -> dict:
    cfg = load_config(None, [f"run.case={args.case}"] + list(args.set or []))
    set_random_seed(args.seed)
    vec = make_vec_env(cfg, args.copies, args.max_cycles, args.seed)
    model = PPO("MlpPolicy", vec, n_steps=args.n_steps, batch_size=args.batch, n_epochs=args.epochs,
                learning_rate=args.lr, policy_kwargs={"net_arch": [args.hidden, args.hidden]}, device="cpu",
                verbose=0)
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    took = time.perf_counter() - t0
    print(f"PPO MlpPolicy on {vec.num_envs} sub-environments ({args.copies} worlds x robots): "
          f"{model.num_timesteps} robot transitions in {took:.1f} s")
    reward = greedy_reward(model, cfg, args.eval_steps, args.seed + 1000)
    print(f"  PPO (deterministic) mean reward per robot-step {reward:+.3f}")
    vec.close()
    return {"timesteps": model.num_timesteps, "num_envs": vec.num_envs, "reward": reward}


def parse(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="robot transitions (SB3 timesteps)")
    ap.add_argument("--copies", type=int, default=2, help="worlds side by side")
    ap.add_argument("--n-steps", type=int, default=64, help="PPO rollout length per sub-environment")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--case", type=int, default=3)
    ap.add_argument("--max-cycles", type=int, default=500, help="episode length")
    ap.add_argument("--eval-steps", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", help="config override, e.g. --set world.robots_a=10")
    return ap.parse_args(argv)


if __name__ == "__main__":
    train(parse())
