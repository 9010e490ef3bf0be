"""Train a shared-parameter DQN (Stable-Baselines3) on the swarmwall PettingZoo env, then compare it
with random modes and the SM controller on a fresh replication.

    pip install -e '.[env,examples]' -c constraints.txt   # stable-baselines3, with the pinned CPU torch
    python examples/train_pettingzoo.py --steps 3000

Parameter sharing, as in the paper: every robot of the ParallelEnv becomes one sub-environment of
an SB3 ``VecEnv`` (a thin adapter below), so one Q-network learns from all robots' transitions and
picks every robot's mode. ``--steps`` counts environment steps of the whole swarm; SB3 counts
per-robot transitions, so it sees ``steps * robots`` of them. This is a demonstration that the
env plugs into a standard library, not the paper's training (that is ``swarmwall train``): a few
thousand steps of a plain MLP DQN learn little beyond "avoid standing still next to strangers".

A robot committed to a STANDSTILL ignores its action; its transition still enters the replay
buffer (SB3 cannot drop single sub-env transitions), which only adds noise for that action.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from swarmwall import runtime
from swarmwall.config import load_config
from swarmwall.env import make_vec, parallel_env


def build_adapter():
    from stable_baselines3.common.vec_env import VecEnv

    class AgentsAsEnvs(VecEnv):
        """A PettingZoo ParallelEnv whose agents all live for the whole episode, seen by SB3 as
        ``len(possible_agents)`` environments that end (and reset) together."""

        def __init__(self, penv, seed: int):
            self.penv = penv
            self.agents = list(penv.possible_agents)
            a0 = self.agents[0]
            super().__init__(len(self.agents), penv.observation_space(a0), penv.action_space(a0))
            self._seed = seed
            self._first = True
            self._actions = None

        def _stack(self, obs):
            return {k: np.stack([obs[a][k] for a in self.agents]) for k in ("tokens", "mask")}

        def reset(self):
            # seed once; later episodes are the next replications of that seed (reproducible)
            obs, _ = self.penv.reset(seed=self._seed if self._first else None)
            self._first = False
            return self._stack(obs)

        def step_async(self, actions):
            self._actions = dict(zip(self.agents, np.asarray(actions).tolist(), strict=True))

        def step_wait(self):
            obs, rew, term, trunc, infos = self.penv.step(self._actions)
            stacked = self._stack(obs)
            rewards = np.array([rew[a] for a in self.agents], np.float32)
            done = any(term.values()) or any(trunc.values())
            dones = np.full(self.num_envs, done)
            out_infos = [{} for _ in self.agents]
            if done:
                for i, a in enumerate(self.agents):
                    out_infos[i]["terminal_observation"] = {k: v[i] for k, v in stacked.items()}
                    out_infos[i]["TimeLimit.truncated"] = bool(trunc[a]) and not bool(term[a])
                stacked = self.reset()
            return stacked, rewards, dones, out_infos

        def close(self):
            self.penv.close()

        def get_attr(self, attr_name, indices=None):
            return [getattr(self.penv, attr_name)] * len(self._get_indices(indices))

        def set_attr(self, attr_name, value, indices=None):
            setattr(self.penv, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [getattr(self.penv, method_name)(*args, **kwargs)] * len(self._get_indices(indices))

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(self._get_indices(indices))

    return AgentsAsEnvs


def evaluate(cfg, steps: int, seed: int, choose) -> tuple[float, float]:
    """Mean per-robot reward and final mixing (%) of one replication; ``choose(obs) -> (1, N)``."""
    v = make_vec(1, cfg, seed=seed, max_steps=steps, autoreset=False,
                 controller="rl" if choose is not None else "sm")
    obs, _ = v.reset()
    total = 0.0
    for _ in range(steps):
        obs, rew, _, _, info = v.step(choose(obs) if choose is not None else None)
        total += float(rew.mean())
    return total / steps, 100 * float(info["metrics"]["mixing"][0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=3000, help="environment steps of the swarm to train for")
    ap.add_argument("--case", type=int, default=3, help="initial layout 1..5")
    ap.add_argument("--max-cycles", type=int, default=200, help="episode length, steps")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eval-steps", type=int, default=300)
    ap.add_argument("--out", default=None, help="save the SB3 model here (.zip)")
    args = ap.parse_args()
    try:
        import torch
        from stable_baselines3 import DQN
    except ImportError:
        raise SystemExit("error: this example needs stable-baselines3: pip install 'swarmwall[env,examples]'") from None
    torch.manual_seed(args.seed)
    runtime.set_threads(torch=1)  # small network: threads only add overhead
    cfg = load_config(None, [f"run.case={args.case}"])
    venv = build_adapter()(parallel_env(cfg, max_cycles=args.max_cycles), seed=args.seed)
    n = venv.num_envs
    model = DQN("MultiInputPolicy", venv, learning_rate=1e-3, buffer_size=100_000, learning_starts=1_000,
                batch_size=64, gamma=0.99, train_freq=1, gradient_steps=1, target_update_interval=1000,
                exploration_fraction=0.5, exploration_final_eps=0.05, policy_kwargs={"net_arch": [128, 128]},
                seed=args.seed, verbose=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.steps * n, log_interval=None)
    wall = time.perf_counter() - t0
    print(f"trained {args.steps} swarm steps ({args.steps * n} robot transitions, {args.steps} gradient steps) "
          f"in {wall:.1f} s")
    if args.out:
        model.save(args.out)
        print(f"saved {args.out}")

    def greedy(obs):
        flat = {"tokens": obs["tokens"][0], "mask": obs["mask"][0].astype(np.int8)}
        return model.predict(flat, deterministic=True)[0][None]

    rng = np.random.default_rng(args.seed)
    eval_seed = args.seed + 1000  # a world not seen in training
    rows = [("DQN (greedy)", greedy), ("random modes", lambda obs: rng.integers(0, 4, obs["mask"].shape[:2])),
            ("SM controller", None)]
    print(f"evaluation: case {args.case}, {args.eval_steps} steps, seed {eval_seed}, replication 0")
    for name, choose in rows:
        r, mixing = evaluate(cfg, args.eval_steps, eval_seed, choose)
        print(f"  {name:<14} mean reward per robot-step {r:+.3f}   final mixing {mixing:5.1f} %")


if __name__ == "__main__":
    main()
