"""Gymnasium form: ``gymnasium.make("swarmwall/MultiRobotWalling-v0")``, the whole team as one env.

Why this form (docs/env.md says more): every robot acts every step and the paper trains one shared
network on all robots' transitions, so the honest single-"agent" view is the team: observation of
all N robots, one mode per robot, every robot's reward kept. Gymnasium needs a scalar reward, so the
returned reward is the team mean of the per-robot rewards; the per-robot rewards are in
``info["rewards"]`` (N,). A single-robot view would have to drive the other N - 1 robots with some
fixed policy, which turns the problem into a different, non-stationary one.

Observation: ``Dict({"tokens": Box((N, K, 3), float32), "mask": MultiBinary((N, K))})``; action:
``MultiDiscrete([4] * N)``; episodes are truncated after ``max_steps`` (default
``rl.episode_steps``), never terminated. ``reset(seed=s)`` shows replication 0 of seed s; later
resets without a seed move on to replications 1, 2, ...
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from swarmwall.config import Config
from swarmwall.env.vector import N_ACTIONS, VecEnv, WorldRenderer, token_space

ENV_ID = "swarmwall/MultiRobotWalling-v0"


class MultiRobotWallingEnv(gymnasium.Env):
    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 30}

    def __init__(self, cfg: Config | None = None, *, case: int | str | None = None, timer_s: float | None = None,
                 max_steps: int | None = None, render_mode: str | None = None, overrides: list[str] | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self._vec = VecEnv(1, cfg, case=case, controller="rl", timer_s=timer_s, max_steps=max_steps,
                           autoreset=False, overrides=overrides)
        n, k = self._vec.n_agents, self._vec.k
        self.observation_space = spaces.Dict({"tokens": token_space(k, (n,)), "mask": spaces.MultiBinary((n, k))})
        self.action_space = spaces.MultiDiscrete(np.full(n, N_ACTIONS, np.int64))
        self.render_mode = render_mode
        self._renderer = None

    @property
    def swarm(self) -> np.ndarray:
        return self._vec.swarm

    def _obs(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {"tokens": obs["tokens"][0], "mask": obs["mask"][0].astype(np.int8)}

    def _info(self, info: dict[str, Any]) -> dict[str, Any]:
        return {"metrics": {name: float(v[0]) for name, v in info["metrics"].items()},
                "committed": info["committed"][0], "mode": info["mode"][0], "rep": int(info["reps"][0])}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)  # keeps Gymnasium's np_random contract; the world uses the counter RNG
        obs, info = self._vec.reset(seed=seed)
        if self.render_mode == "human":
            self.render()
        return self._obs(obs), self._info(info)

    def step(self, action):
        obs, rew, term, trunc, info = self._vec.step(np.asarray(action).reshape(1, -1))
        out = self._info(info)
        out["rewards"] = rew[0]
        if self.render_mode == "human":
            self.render()
        return self._obs(obs), float(rew[0].mean()), bool(term[0]), bool(trunc[0]), out

    def render(self):
        if self.render_mode is None:
            return None
        if self._renderer is None:
            self._renderer = WorldRenderer(self._vec.cfg, self.render_mode, 480, "swarmwall (Gymnasium)")
        return self._renderer.render(self._vec)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def register() -> None:
    """Register :data:`ENV_ID` with Gymnasium (idempotent)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="swarmwall.env.gym:MultiRobotWallingEnv")
