"""TorchRL on the swarmwall PettingZoo env: a ``PettingZooWrapper`` rollout, then independent
Q-learning (one Q-network shared by every robot, TorchRL's ``DQNLoss``) for a few hundred steps.

    pip install -e '.[env,marl]' -c constraints.txt
    python examples/torchrl_iql.py --frames 2000 --case 3

All 60 robots form one TorchRL group ("agents"), so tensors are (60, ...) per step and one MLP
over the flat (7, 4) observation scores every robot's four modes: parameter sharing, as in the
paper, with a plain MLP instead of the paper's attention network (that is ``swarmwall train``).
A demonstration that the env plugs into TorchRL, not a reproduction.
"""

from __future__ import annotations

import argparse
import time

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.modules import EGreedyModule, QValueModule
from torchrl.objectives import DQNLoss, SoftUpdate

from swarmwall.config import load_config
from swarmwall.env import parallel_env
from swarmwall.env.torchrl import make_env as torchrl_env

GROUP = "agents"


def make_env(cfg, max_cycles: int, seed: int):
    """The package's TorchRL env (flat observations), all robots in one group ("agents")."""
    return torchrl_env(cfg, max_cycles=max_cycles, obs_format="flat", seed=seed)


def make_qnet(env, hidden: int) -> TensorDictSequential:
    """Q-values of every robot from its own (K, 4) observation, shared weights, greedy action."""
    k, c = env.observation_spec[GROUP, "observation"].shape[-2:]
    mlp = nn.Sequential(nn.Flatten(-2), nn.Linear(k * c, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                        nn.Linear(hidden, env.full_action_spec[GROUP, "action"].space.n))
    values = TensorDictModule(mlp, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "action_value")])
    greedy = QValueModule(spec=env.full_action_spec[GROUP, "action"], action_value_key=(GROUP, "action_value"),
                          out_keys=[(GROUP, "action"), (GROUP, "action_value"), (GROUP, "chosen_action_value")])
    return TensorDictSequential(values, greedy)


def mean_reward(env, policy, steps: int, names: tuple[str, ...]) -> tuple[float, float]:
    """Mean per-robot reward and final mixing (%) of one rollout of ``policy`` (None: random);
    ``names`` are the env's metric names."""
    with torch.no_grad():
        td = env.rollout(steps, policy=policy, break_when_any_done=True)
    # the world metrics travel in every agent's info, as an array named by the env's metadata
    mixing = td["next", GROUP, "info", "metrics"][-1, 0, names.index("mixing")]
    return float(td["next", GROUP, "reward"].mean()), 100 * float(mixing)


def train(args) -> dict:
    torch.manual_seed(args.seed)
    cfg = load_config(None, [f"run.case={args.case}"] + list(args.set or []))
    env = make_env(cfg, args.max_cycles, args.seed)
    # 1. a plain rollout through the wrapper, random actions
    td = env.rollout(5)
    print(f"rollout: {tuple(td.batch_size)} steps, observation {tuple(td[GROUP, 'observation'].shape)}, "
          f"info keys {sorted(td[GROUP, 'info'].keys())}")
    # 2. independent Q-learning with one shared network
    qnet = make_qnet(env, args.hidden)
    explore = EGreedyModule(spec=env.full_action_spec[GROUP, "action"], action_key=(GROUP, "action"),
                            eps_init=1.0, eps_end=0.05, annealing_num_steps=max(1, args.frames // 2))
    policy = TensorDictSequential(qnet, explore)
    collector = Collector(env, policy, frames_per_batch=args.batch_frames, total_frames=args.frames)
    buffer = ReplayBuffer(storage=LazyTensorStorage(args.buffer), batch_size=args.batch)
    loss = DQNLoss(qnet, action_space=env.full_action_spec[GROUP, "action"], delay_value=True)
    loss.set_keys(action_value=(GROUP, "action_value"), action=(GROUP, "action"),
                  value=(GROUP, "chosen_action_value"), reward=(GROUP, "reward"), done=(GROUP, "done"),
                  terminated=(GROUP, "terminated"))
    loss.make_value_estimator(gamma=args.gamma)
    target = SoftUpdate(loss, eps=0.95)
    optim = torch.optim.Adam(loss.parameters(), lr=args.lr)
    t0 = time.perf_counter()
    frames, losses = 0, []
    for batch in collector:
        buffer.extend(batch.reshape(-1))
        frames += batch.numel()
        for _ in range(args.updates):
            value = loss(buffer.sample())["loss"]
            optim.zero_grad()
            value.backward()
            optim.step()
            target.step()
            losses.append(float(value.detach()))
        explore.step(batch.numel())
    collector.shutdown()
    took = time.perf_counter() - t0
    robots = len(env.group_map[GROUP])
    print(f"trained {frames} swarm steps ({frames * robots} robot transitions, {len(losses)} updates) "
          f"in {took:.1f} s; last loss {losses[-1]:.4f}")
    # 3. the greedy policy against random modes on the next replications
    eval_env = make_env(cfg, args.eval_steps, args.seed + 1)
    names = parallel_env(cfg).metadata["metric_names"]
    r_greedy, mix_greedy = mean_reward(eval_env, qnet, args.eval_steps, names)
    r_random, mix_random = mean_reward(eval_env, None, args.eval_steps, names)
    print(f"  IQL (greedy)   mean reward per robot-step {r_greedy:+.3f}   final mixing {mix_greedy:5.1f} %")
    print(f"  random modes   mean reward per robot-step {r_random:+.3f}   final mixing {mix_random:5.1f} %")
    env.close()
    eval_env.close()
    return {"frames": frames, "updates": len(losses), "losses": losses, "greedy": r_greedy, "random": r_random}


def parse(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2000, help="swarm steps collected")
    ap.add_argument("--batch-frames", type=int, default=50, help="swarm steps per collector batch")
    ap.add_argument("--updates", type=int, default=10, help="gradient steps per batch")
    ap.add_argument("--batch", type=int, default=64, help="swarm steps per gradient step (x robots transitions)")
    ap.add_argument("--buffer", type=int, default=5000)
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--case", type=int, default=3)
    ap.add_argument("--max-cycles", type=int, default=500, help="episode length")
    ap.add_argument("--eval-steps", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", help="config override, e.g. --set world.robots_a=10")
    return ap.parse_args(argv)


if __name__ == "__main__":
    train(parse())
