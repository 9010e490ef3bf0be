"""PettingZoo ``ParallelEnv`` of one world (``swarmwall.env.parallel_env(...)``), a thin dict view of
:class:`swarmwall.env.vector.VecEnv` with one environment; see that module for the semantics.

Agents: ``a_0 .. a_{n-1}`` (swarm A, orange) then ``b_0 .. b_{m-1}`` (swarm B) (then ``c_``, ``d_``
with more swarms), all live for the whole episode and all truncated together after ``max_cycles``
steps (no terminations). With ``driven_swarm="b"`` (and ``driver="sm"``, ``"crw"`` or ``"potential"``)
swarm B is driven by that built-in controller (``env.drivers``) and only the other swarms' robots are
agents.

Observation of an agent (``obs_format="dict"``, the default): ``Dict({"tokens": Box((K, 3),
float32), "mask": MultiBinary(K)})``: tokens are (d / UWB range, AoA / pi, same-swarm bit) of the
sensed neighbours, nearest first; mask is 1 where a neighbour is present (int8, since Gymnasium has
no boolean Box); absent slots are zero tokens. Channel 0 is bounded below by 0 only (noise can push
d a little past the range). ``obs_format="flat"``: the same numbers as one ``Box((K, 4), float32)``,
the mask as the fourth channel.

Action: ``Discrete(4)``, the RL modes (0 avoid nestmate, 1 avoid non-nestmate, 2 standstill,
3 random walk), each an integer (``env.spaces.check_action``; 2.7, -0.5, "1" or True are errors).
A robot committed to a STANDSTILL ignores its action. ``action_type="continuous"``: ``Box((2,),
float32)`` from [-turn_rate_max, 0] to [turn_rate_max, world.speed], (turn rate rad/s, speed m/s),
clipped to those bounds (``env.spaces.check_continuous``); ``hybrid=True`` commits a robot that
stops for the walling timer. Reward: MODEL.md's per-robot reward.

Infos are numeric only, so that wrappers can turn them into tensors: ``infos[agent]`` =
``{"committed": bool (its next action will be ignored), "mode": int (its mode code, named by
metadata["mode_names"]), "metrics": (M,) float64 (the world's metrics of the step, named by
metadata["metric_names"])}``; :meth:`world_metrics` gives them by name.

Seeding: ``reset(seed=s)`` shows replication 0 of seed s (so ``reset(seed=s)`` is the same world
as ``simulate --seed s``'s first replication); each later ``reset()`` without a seed moves on to
replication 1, 2, ... of the same seed. ``render_mode``: "rgb_array" returns the viewer's frame
(H, W, 3) uint8, "human" shows it in a pygame window.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from swarmwall.config import Config
from swarmwall.env.spaces import check_action, check_continuous, continuous_space, observation_space
from swarmwall.env.vector import VecEnv, WorldRenderer
from swarmwall.world.state import SWARM_LETTERS


class SwarmWallParallelEnv(ParallelEnv):
    metadata = {"name": "swarmwall_v0", "render_modes": ["human", "rgb_array"], "render_fps": 30,
                "is_parallelizable": True}

    def __init__(self, cfg: Config | None = None, *, case: int | str | None = None, controller: str | None = "rl",
                 timer_s: float | None = None, max_cycles: int | None = None, render_mode: str | None = None,
                 overrides: list[str] | None = None, render_size: int = 480, obs_format: str = "dict",
                 driven_swarm: str | None = None, driver: str = "sm", action_type: str = "modes",
                 hybrid: bool = False):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self._vec = VecEnv(1, cfg, case=case, controller=controller, timer_s=timer_s, max_steps=max_cycles,
                           autoreset=False, overrides=overrides, obs_format=obs_format,
                           driven_swarm=driven_swarm, driver=driver, action_type=action_type, hybrid=hybrid)
        self.cfg = self._vec.cfg
        self.obs_format = self._vec.obs_format
        self.metadata = {**type(self).metadata, "mode_names": self._vec.mode_names,
                         "metric_names": tuple(self._vec.metric_names)}
        self.max_cycles = self._vec.max_steps
        self.render_mode = render_mode
        self.render_size = render_size
        names = [f"{SWARM_LETTERS[s]}_{i}" for s, n in enumerate(self.cfg.swarm_sizes) for i in range(n)]
        self._index = {a: i for i, a in enumerate(names) if self._vec.learners[i]}
        self.possible_agents = list(self._index)
        self.agents: list[str] = []
        self._obs_space = observation_space(self.obs_format, self._vec.k)
        self.action_type = self._vec.action_type
        self._act_space = (continuous_space(self.cfg) if self.action_type == "continuous"
                           else spaces.Discrete(self._vec.n_actions))
        self.observation_spaces = dict.fromkeys(self.possible_agents, self._obs_space)
        self.action_spaces = dict.fromkeys(self.possible_agents, self._act_space)
        self._renderer: WorldRenderer | None = None

    def observation_space(self, agent: str) -> spaces.Space:
        return self.observation_spaces[agent]  # the same object every call, as PettingZoo asks

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[agent]

    def swarm_groups(self) -> dict[str, list[str]]:
        """The agents by swarm: ``{"a": ["a_0", ...], "b": [...]}`` (learning swarms only)."""
        groups: dict[str, list[str]] = {}
        for agent in self.possible_agents:
            groups.setdefault(agent.split("_")[0], []).append(agent)
        return groups

    @property
    def states(self) -> tuple[str, ...]:
        return self._vec.spec.states

    def _split(self, obs) -> dict[str, Any]:
        if self.obs_format == "flat":
            return {a: obs[0, i] for a, i in self._index.items()}
        tok = obs["tokens"][0]
        mask = obs["mask"][0].astype(np.int8)
        return {a: {"tokens": tok[i], "mask": mask[i]} for a, i in self._index.items()}

    def _infos(self, info: dict[str, Any]) -> dict[str, dict[str, Any]]:
        metrics = self._vec.metrics_array(info["metrics"])
        committed = info["committed"][0]
        mode = info["mode"][0]
        return {a: {"committed": bool(committed[i]), "mode": int(mode[i]), "metrics": metrics.copy()}
                for a, i in self._index.items()}

    def world_metrics(self) -> dict[str, float]:
        """The world's metrics of the current step by name (coverage_a, coverage_b, mixing, ...)."""
        return self._vec.world_metrics()

    def reset(self, seed: int | None = None, options: dict | None = None):
        self._vec.max_steps = int(self.max_cycles)  # PettingZoo's api test sets max_cycles after __init__
        obs, info = self._vec.reset(seed=seed)
        self.agents = list(self.possible_agents)
        if self.render_mode == "human":
            self.render()
        return self._split(obs), self._infos(info)

    def step(self, actions: dict[str, int]):
        if not self.agents:
            raise RuntimeError("the episode has ended (all agents truncated); call reset()")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions missing for {len(missing)} agent(s), e.g. {missing[0]}")
        cont = self.action_type == "continuous"
        a = np.zeros((1, self._vec.n_agents, 2) if cont else (1, self._vec.n_agents), np.float64 if cont else np.int64)
        for agent, act in actions.items():
            if agent not in self._index:
                raise ValueError(f"unknown agent {agent!r}")
            if cont:
                a[0, self._index[agent]] = check_continuous(act, (2,), self._vec.action_low, self._vec.action_high,
                                                            f"the action of {agent}")
            else:
                a[0, self._index[agent]] = check_action(act, agent, self._vec.n_actions)
        obs, rew, term, trunc, info = self._vec.step(a)
        r = rew[0]
        rewards = {ag: float(r[i]) for ag, i in self._index.items()}
        terminations = dict.fromkeys(self.possible_agents, bool(term[0]))
        truncations = dict.fromkeys(self.possible_agents, bool(trunc[0]))
        observations = self._split(obs)
        infos = self._infos(info)
        if term[0] or trunc[0]:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """Global state (N, 4) float32: true x, y (m), heading (rad) and controller mode code."""
        s = self._vec.state
        return np.concatenate([s.pos[0], s.heading[0][:, None], s.ctrl[0][:, None]], axis=1).astype(np.float32)

    def render(self):
        if self.render_mode is None:
            return None
        if self._renderer is None:
            self._renderer = WorldRenderer(self.cfg, self.render_mode, self.render_size, "swarmwall (PettingZoo)")
        return self._renderer.render(self._vec)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def parallel_env(cfg: Config | None = None, **kwargs: Any) -> SwarmWallParallelEnv:
    """The PettingZoo ParallelEnv: ``parallel_env(cfg=None, case=, controller="rl", timer_s=,
    max_cycles=, render_mode=, overrides=[...], obs_format="dict" | "flat", driven_swarm=None | "a" | "b",
    driver="sm" | "crw" | "potential", action_type="modes" | "continuous", hybrid=False)``."""
    return SwarmWallParallelEnv(cfg, **kwargs)


def env(cfg: Config | None = None, **kwargs: Any):
    """The same environment in PettingZoo's AEC form (via ``parallel_to_aec``)."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(cfg, **kwargs))
