"""RLlib on the swarmwall env: ``ParallelPettingZooEnv`` around the PettingZoo env, trained with
RLlib's PPO, one policy shared by every robot.

    pip install -e '.[env,marl]' -c constraints.txt
    python examples/rllib_ppo.py --iterations 5

RLlib's default models take a 1-D ``Box`` (or images), so the observation passes through RLlib's
``FlattenObservations`` connector: the flat (7, 4) one into 28 features, the dict one
(``--obs-format dict``: tokens (7, 3) and mask (7,)) into 21 + 7. Every agent id maps to one
module ("shared"): parameter sharing, as in the paper. ``--action-type continuous`` gives each
robot a (turn rate, speed) ``Box`` instead of the four modes (RLlib's PPO then learns a Gaussian).
Everything runs in this process (``num_env_runners=0``, local learner) on a local Ray instance. A
demonstration that the env plugs into RLlib, not the paper's training (that is ``swarmwall train``).

About the install: ``ray[rllib]`` 2.61.0 pins ``gymnasium==1.2.2`` while the project pins 1.4.0
(used by PettingZoo 1.28, SuperSuit and SB3), so the ``marl`` extra installs ray and the other
dependencies of RLlib one by one, not through the ``rllib`` extra; this example (and its test)
shows that RLlib runs with Gymnasium 1.4.0.
"""

from __future__ import annotations

import argparse
import time

import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.connectors.env_to_module import FlattenObservations
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

from swarmwall.config import load_config
from swarmwall.env import parallel_env

ENV_NAME = "swarmwall_walling"


def make_env(env_config: dict) -> ParallelPettingZooEnv:
    """RLlib's env creator: ``env_config`` = {"overrides": [...], "max_cycles": int, "obs_format": str,
    "action_type": "modes" | "continuous"}."""
    cfg = load_config(None, list(env_config.get("overrides", [])))
    return ParallelPettingZooEnv(parallel_env(cfg, max_cycles=env_config.get("max_cycles", 200),
                                              obs_format=env_config.get("obs_format", "flat"),
                                              action_type=env_config.get("action_type", "modes")))


def flatten(env=None, spaces=None, device=None) -> FlattenObservations:
    """Each robot's observation as one feature vector for RLlib's default MLP."""
    return FlattenObservations(multi_agent=True)


def build(args):
    register_env(ENV_NAME, make_env)
    env_config = {"overrides": [f"run.case={args.case}"] + list(args.set or []), "max_cycles": args.max_cycles,
                  "obs_format": args.obs_format, "action_type": args.action_type}
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config)
        .env_runners(num_env_runners=0, rollout_fragment_length=args.fragment, env_to_module_connector=flatten)
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, episode, **kw: "shared")
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={"shared": RLModuleSpec(
            model_config={"fcnet_hiddens": [args.hidden, args.hidden]})}))
        .training(train_batch_size_per_learner=args.batch, minibatch_size=args.minibatch, num_epochs=args.epochs,
                  lr=args.lr)
        .debugging(seed=args.seed)
        .build_algo()
    )


def train(args) -> list[dict]:
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    algo = build(args)
    results = []
    t0 = time.perf_counter()
    try:
        for i in range(args.iterations):
            r = algo.train()
            runners = r["env_runners"]
            steps = runners.get("num_env_steps_sampled_lifetime", float("nan"))
            ret = runners.get("agent_episode_returns_mean", {}).get("shared") or runners.get("episode_return_mean")
            print(f"iteration {i + 1}: {steps} env steps sampled in all, "
                  f"mean episode return (summed over robots) {ret}")
            results.append(r)
        print(f"{args.iterations} PPO iterations in {time.perf_counter() - t0:.1f} s")
    finally:
        algo.stop()
        if started:
            ray.shutdown()
    return results


def parse(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--batch", type=int, default=2000, help="agent steps per training batch")
    ap.add_argument("--minibatch", type=int, default=256)
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--fragment", type=int, default=50, help="env steps per rollout fragment")
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--case", type=int, default=3)
    ap.add_argument("--max-cycles", type=int, default=200, help="episode length")
    ap.add_argument("--obs-format", choices=["flat", "dict"], default="flat")
    ap.add_argument("--action-type", choices=["modes", "continuous"], default="modes")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", help="config override, e.g. --set world.robots_a=10")
    return ap.parse_args(argv)


if __name__ == "__main__":
    train(parse())
