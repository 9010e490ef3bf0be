"""Gymnasium form: ``gymnasium.make("swarmwall/MultiRobotWalling-v0")``, the whole team as one env.

Why this form (docs/env.md says more): every robot acts every step and the paper trains one shared
network on all robots' transitions, so the honest single-"agent" view is the team: observation of
all N robots, one mode per robot, every robot's reward kept. Gymnasium needs a scalar reward, so the
returned reward is the team mean of the per-robot rewards; the per-robot rewards are in
``info["rewards"]`` (N,). A single-robot view would have to drive the other N - 1 robots with some
fixed policy, which turns the problem into a different, non-stationary one.

Observation: ``Dict({"tokens": Box((N, K, 3), float32), "mask": MultiBinary((N, K))})``, or with
``obs_format="flat"`` one ``Box((N, K, 4), float32)`` (the mask as a fourth channel); action:
``MultiDiscrete([4] * N)``, integer modes (``env.spaces.check_actions``), or with
``action_type="continuous"`` ``Box((N, 2), float32)`` of (turn rate rad/s, speed m/s), clipped to
its bounds (``hybrid=True``: a robot that stops is committed for the walling timer); episodes are truncated
after ``max_steps`` (default ``rl.episode_steps``), never terminated. ``reset(seed=s)`` shows
replication 0 of seed s; later resets without a seed move on to replications 1, 2, ...

Info (numeric only): "metrics" (M,) float64 of the world, named by ``metadata["metric_names"]``
(also by name from :meth:`world_metrics`), "committed" (N,) bool, "mode" (N,) int8 codes named by
``metadata["mode_names"]``, "rep" (the replication index) and, after a step, "rewards" (N,).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from swarmwall.config import Config
from swarmwall.env.spaces import check_actions, check_continuous, continuous_space, observation_space
from swarmwall.env.vector import VecEnv, WorldRenderer

ENV_ID = "swarmwall/MultiRobotWalling-v0"


class MultiRobotWallingEnv(gymnasium.Env):
    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 30}

    def __init__(self, cfg: Config | None = None, *, case: int | str | None = None, timer_s: float | None = None,
                 max_steps: int | None = None, render_mode: str | None = None, overrides: list[str] | None = None,
                 obs_format: str = "dict", action_type: str = "modes", hybrid: bool = False):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self._vec = VecEnv(1, cfg, case=case, controller="rl", timer_s=timer_s, max_steps=max_steps,
                           autoreset=False, overrides=overrides, obs_format=obs_format, action_type=action_type,
                           hybrid=hybrid)
        n = self._vec.n_agents
        self.obs_format = self._vec.obs_format
        self.metadata = {**type(self).metadata, "mode_names": self._vec.mode_names,
                         "metric_names": tuple(self._vec.metric_names)}
        self.observation_space = observation_space(self.obs_format, self._vec.k, (n,))
        self.action_type = self._vec.action_type
        if self.action_type == "continuous":
            self.action_space = continuous_space(self._vec.cfg, (n,))
        else:
            self.action_space = spaces.MultiDiscrete(np.full(n, self._vec.n_actions, np.int64))
        self.render_mode = render_mode
        self._renderer = None

    @property
    def swarm(self) -> np.ndarray:
        return self._vec.swarm

    def _obs(self, obs):
        if self.obs_format == "flat":
            return obs[0]
        return {"tokens": obs["tokens"][0], "mask": obs["mask"][0].astype(np.int8)}

    def _info(self, info: dict[str, Any]) -> dict[str, Any]:
        return {"metrics": self._vec.metrics_array(info["metrics"]), "committed": info["committed"][0],
                "mode": info["mode"][0], "rep": int(info["reps"][0])}

    def world_metrics(self) -> dict[str, float]:
        """The world's metrics of the current step by name (coverage_a, coverage_b, mixing, ...)."""
        return self._vec.world_metrics()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)  # keeps Gymnasium's np_random contract; the world uses the counter RNG
        obs, info = self._vec.reset(seed=seed)
        if self.render_mode == "human":
            self.render()
        return self._obs(obs), self._info(info)

    def step(self, action):
        if self.action_type == "continuous":
            a = check_continuous(action, (self._vec.n_agents, 2), self._vec.action_low, self._vec.action_high, "action")
        else:
            a = check_actions(action, (self._vec.n_agents,), "action", self._vec.n_actions)
        obs, rew, term, trunc, info = self._vec.step(a[None])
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
