"""The batched native environment: E worlds of N robots each, stepped together by one
``simulation.Session``, with arrays shaped (envs, robots, ...). PettingZoo and Gymnasium wrap this class.

Observation of every robot: its neighbour tokens (K, 3) float32 = (d / UWB range, AoA / pi,
same-swarm bit), noisy, nearest first, and the mask (K,) bool of present neighbours (empty slots
are zero tokens with mask False): ``Readings.tokens``, exactly what the RL policy sees. With
``obs_format="flat"`` the same numbers come as one (K, 4) float32 array, the mask as the fourth
channel (``env.spaces``).

Action of every robot (``action_type="modes"``, the default): one of the four RL modes
(``controllers.rl.MODES``: 0 avoid nestmate, 1 avoid non-nestmate, 2 standstill, 3 random walk). A
robot committed to a STANDSTILL (``info["committed"]`` True: it has standstill steps left) ignores
its action, as in the paper's hybrid. With ``controller="sm"`` or ``"crw"`` the built-in controller
acts and actions are ignored (pass None); with ``controller="rl"`` and a ``policy`` callable,
``step(None)`` asks the policy. Actions follow ``env.spaces.check_actions``: integer modes,
anything else is a ValueError.

``action_type="continuous"``: each robot's action is (turn rate rad/s, speed m/s), (E, N, 2),
clipped to ``env.spaces.action_bounds`` (``continuous.turn_rate_max``, ``world.speed``) and
carried out inside the step kernel by the ``continuous`` controller (``controllers.continuous``:
the heading turns by turn rate x dt, the robot moves at its speed, with the collision-avoidance
safety layer, the physics and the walls of every controller). ``hybrid=True`` keeps the paper's
timer: a robot that stops is committed for the walling timer, with the moving-nestmate reset
(``info["committed"]``). A ``policy`` for ``step(None)`` then maps (tokens, mask) to (E, N, 2).

One swarm can be driven by a built-in controller while the others learn: ``driven_swarm="b"``
(a swarm letter) with ``driver="sm"``, ``"crw"`` or ``"potential"`` (``env.drivers``); its entries
of ``actions`` are ignored (and a ``policy`` is asked only for the learners), and ``learners``
tells which robots act.

Reward: ``world.reward.reward`` (MODEL.md), per robot, evaluated on the state the step leads to.

Episodes and seeds: all E worlds run in lockstep and end together after ``max_steps`` steps
(truncation; the model has no terminal state, so ``terminated`` is always False). Randomness is
keyed by (seed, replication, step, ...), and the step index is shared by the batch, so worlds
cannot be reset one at a time without breaking "a replication depends only on (seed, rep)".
``reset(seed=s)`` starts replications 0..E-1 of seed s; every later ``reset()`` without a seed
(and every autoreset) takes the next E replication indices of the same seed, so a training run is
a reproducible sequence of distinct episodes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swarmwall.config import Config, apply_overrides, load_config, validate
from swarmwall.controllers import continuous, get_controller, rl
from swarmwall.env.drivers import check_driven, driver_modes, in_kernel
from swarmwall.env.spaces import (
    action_bounds,
    check_action_type,
    check_actions,
    check_continuous,
    check_obs_format,
    format_obs,
)
from swarmwall.kernel.columns import metric_columns
from swarmwall.kernel.rollout import Controller
from swarmwall.simulation import Policy, Session, free_actions
from swarmwall.world.reward import reward
from swarmwall.world.state import Readings, WorldState, swarm_ids


def env_config(cfg: Config | None = None, case: int | str | None = None, controller: str | None = None,
               timer_s: float | None = None, robots_a: int | None = None, robots_b: int | None = None,
               overrides: list[str] | None = None) -> Config:
    """``cfg`` (default: the paper's) with the environment keyword arguments applied."""
    cfg = cfg or load_config()
    if overrides:
        cfg = validate(apply_overrides(cfg.to_dict(), list(overrides)))
    changes = {key: value for key, value in (("run.case", case), ("controller.name", controller),
                                              ("controller.timer_s", timer_s), ("world.robots_a", robots_a),
                                              ("world.robots_b", robots_b)) if value is not None}
    cfg = cfg.replace(**changes) if changes else cfg
    get_controller(cfg.controller.name)
    return cfg


class VecEnv:
    """E worlds of ``cfg`` (see the module docstring for observations, actions, rewards, episodes).

    ``controller`` defaults to "rl" (the caller chooses the modes) whatever ``cfg`` says; pass
    ``controller=None`` to keep ``cfg.controller.name``, or "sm" / "crw" to run a built-in one.

    Attributes:
        num_envs: E. n_agents: N robots per world (swarm A first). k: neighbour slots K.
        swarm: (N,) int8 swarm of each robot. metric_names: the names of ``info["metrics"]``.
        mode_names: name of each code of ``info["mode"]``. obs_format: "dict" or "flat".
        driven_swarm, driver: the swarm a built-in controller drives (None: none) and that controller.
        learners: (N,) bool, the robots whose actions count (all but the driven swarm's).
        action_type: "modes" or "continuous"; action_low, action_high: (2,) bounds of a continuous action.
    """

    def __init__(self, num_envs: int, cfg: Config | None = None, *, case: int | str | None = None,
                 controller: str | None = "rl", timer_s: float | None = None, max_steps: int | None = None,
                 seed: int | None = None, policy: Policy | None = None, autoreset: bool = True,
                 overrides: list[str] | None = None, obs_format: str = "dict", driven_swarm: str | None = None,
                 driver: str = "sm", action_type: str = "modes", hybrid: bool = False):
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.action_type = check_action_type(action_type)
        if action_type == "continuous" and controller not in ("rl", "continuous"):
            raise ValueError(f"action_type='continuous' lets the policy act: controller must be 'rl' (the "
                             f"default), not {controller!r}")
        if hybrid and action_type != "continuous":
            raise ValueError("hybrid=True is a setting of continuous control (action_type='continuous')")
        self.cfg = env_config(cfg, case=case, controller=controller, timer_s=timer_s, overrides=overrides)
        self._driven = check_driven(driven_swarm, driver, self.cfg.n_swarms)
        self._kernel_drivers = in_kernel(self._driven, driver, action_type)
        name = self.cfg.controller.name  # the learners' controller: rl (in the kernel), or any with a policy
        learners_act = name == "rl" if self._kernel_drivers else get_controller(name).needs_policy
        if self._driven is not None and not learners_act:
            raise ValueError(f"driven_swarm needs controller 'rl' (the learners' actions), not {name!r}")
        if self._kernel_drivers:
            self.cfg = self.cfg.replace(**{"controller.name": "continuous", "continuous.hybrid": bool(hybrid)})
        self.spec = get_controller(self.cfg.controller.name)
        self.action_low, self.action_high = action_bounds(self.cfg)
        self.obs_format = check_obs_format(obs_format)
        self.mode_names = self.spec.states
        # the modes an action picks from: the controller's (rl 4, rl_seek 5); 4 where actions are ignored
        self.n_actions = self.spec.n_modes if self.spec.needs_policy else rl.N_ACTIONS
        self.num_envs = int(num_envs)
        self.n_agents = self.cfg.n_robots
        self.k = self.cfg.sensing.k
        self.max_steps = int(max_steps if max_steps is not None else self.cfg.rl.episode_steps)
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        self.seed = int(self.cfg.run.seed if seed is None else seed)
        self.policy = policy
        self.autoreset = autoreset
        self.metric_names = [name for name, _ in metric_columns(self.spec.name, n_swarms=self.cfg.n_swarms)]
        self._next_rep = 0
        self.session: Session | None = None
        self.episode_step = 0
        self.swarm = swarm_ids(*self.cfg.swarm_sizes)
        self.driven_swarm, self.driver = driven_swarm, driver
        self.learners = self.swarm != (-1 if self._driven is None else self._driven)
        self._kind = np.where(self.learners, continuous.LEARN if action_type == "continuous" else continuous.MODES,
                              continuous.KINDS[driver]).astype(np.int8)
        self._record: continuous.ContinuousParams | None = None

    # --- helpers --------------------------------------------------------------------------------
    @property
    def state(self) -> WorldState | None:
        return None if self.session is None else self.session.state

    @property
    def readings(self) -> Readings | None:
        return None if self.session is None else self.session.readings

    @property
    def metrics(self) -> dict[str, np.ndarray] | None:
        """Name -> (E,) metrics of the current state."""
        return None if self.session is None else self.session.metrics

    @property
    def reps(self) -> np.ndarray:
        """(E,) replication index of each world in the current episode."""
        return self.state.reps.copy()

    def _obs(self):
        return format_obs(*self.session.observation(), self.obs_format)

    def _info(self) -> dict[str, Any]:
        return {"metrics": {name: v.copy() for name, v in self.metrics.items()}, "committed": self.state.timer > 0,
                "mode": self.state.ctrl.copy(), "reps": self.state.reps.copy(), "step": self.episode_step}

    def world_metrics(self, row: int = 0) -> dict[str, float]:
        """The metrics of world ``row`` at the current step, by name."""
        return {name: float(v[row]) for name, v in self.metrics.items()}

    def metrics_array(self, metrics: dict[str, np.ndarray], row: int = 0) -> np.ndarray:
        """(M,) float64 metrics of world ``row`` from an ``info["metrics"]`` dict, in ``metric_names``
        order: the fixed-shape form the PettingZoo and Gymnasium infos carry."""
        return np.array([metrics[name][row] for name in self.metric_names], np.float64)

    def _check_actions(self, actions) -> np.ndarray | None:
        if self.action_type == "continuous":
            return self._continuous_actions(actions)
        if actions is None:
            if (self.spec.needs_policy or self._kernel_drivers) and self.policy is None:
                raise ValueError("controller 'rl' needs actions (E, N) or a policy")
            if self._driven is None:
                return None
            tokens, mask = self.session.observation()
            actions = free_actions(self.policy, tokens, mask, (self.state.timer == 0) & self.learners, self.n_actions)
        else:
            actions = check_actions(actions, (self.num_envs, self.n_agents), n_actions=self.n_actions)
        if self._driven is not None and not self._kernel_drivers:
            driven = ~self.learners
            actions[:, driven] = driver_modes(self.driver, self.state, self.readings, self.session.params)[:, driven]
        return actions

    def _continuous_actions(self, actions) -> None:
        """Continuous actions checked, clipped and written into the controller's record (the kernel
        reads them; the driven robots' entries are never read); returns None (no modes)."""
        shape = (self.num_envs, self.n_agents, 2)
        if actions is None:
            if self.policy is None:
                if self.learners.any():
                    raise ValueError(f"continuous control needs actions {shape} (turn rate, speed) or a policy")
                return None
            tokens, mask = self.session.observation()
            actions = np.asarray(self.policy(tokens, mask))
            what = "the policy's actions"
        else:
            what = "actions"
        self._record.actions[...] = check_continuous(actions, shape, self.action_low, self.action_high, what)
        return None

    # --- API ------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start a new episode: obs {"tokens": (E, N, K, 3) float32, "mask": (E, N, K) bool} (flat:
        (E, N, K, 4) float32), info."""
        if seed is not None:
            if int(seed) < 0:
                raise ValueError("seed must be >= 0")
            self.seed = int(seed)
            self._next_rep = 0
        reps = np.arange(self._next_rep, self._next_rep + self.num_envs, dtype=np.int64)
        self._next_rep += self.num_envs
        cfg = self.cfg if self.seed == self.cfg.run.seed else self.cfg.replace(**{"run.seed": self.seed})
        self.session = Session(cfg, reps, self.policy)
        if self._kernel_drivers:  # the controller's record: this batch, each robot's kind, actions written in place
            self._record = continuous.record(cfg, self.num_envs, self._kind)
            self.session.controller = Controller(self.spec, self._record)
        self.episode_step = 0
        return self._obs(), self._info()

    def step(self, actions=None):
        """One step of every world.

        Args:
            actions: (E, N) integer modes (ignored for sm / crw and for committed robots), or with
                continuous control (E, N, 2) (turn rate rad/s, speed m/s), or None.

        Returns:
            obs (dict as in ``reset``), rewards (E, N) float32, terminated (E,) bool (always False),
            truncated (E,) bool, info: "metrics" (name -> (E,) of the step, names ``metric_names``),
            "committed" (E, N), "mode" (E, N) controller state codes, "reps", "step"; on an autoreset
            also "final_obs" (the last observation of the finished episode) and "final_reps".
        """
        if self.session is None:
            raise RuntimeError("call reset() before step()")
        if self.episode_step >= self.max_steps:
            raise RuntimeError("the episode has ended; call reset()")
        res = self.session.step(self._check_actions(actions))
        self.episode_step += 1
        rewards = reward(self.cfg, res.metrics, res.readings, res.state)
        obs = self._obs()
        info = self._info()
        done = self.episode_step >= self.max_steps
        terminated = np.zeros(self.num_envs, bool)
        truncated = np.full(self.num_envs, done)
        if done and self.autoreset:
            info["final_obs"] = obs
            info["final_reps"] = self.state.reps.copy()
            obs, _ = self.reset()
        return obs, rewards, terminated, truncated, info


class WorldRenderer:
    """Draws world 0 of a :class:`VecEnv` with the viewer's scene: "rgb_array" returns (H, W, 3)
    uint8, "human" shows it in a pygame window."""

    def __init__(self, cfg: Config, mode: str, size: int = 480, title: str = "swarmwall"):
        import pygame

        from swarmwall.viz.scene import Scene

        pygame.font.init()
        self.cfg, self.mode, self.title = cfg, mode, title
        self.scene = Scene(cfg, size=size, panel=size // 2)
        self.surface = self.scene.new_surface()
        self.window = None

    def render(self, vec: VecEnv) -> np.ndarray | None:
        import pygame

        from swarmwall.viz.scene import DrawOptions, surface_to_array

        opts = DrawOptions(info=[("controller", self.cfg.controller.name), ("case", str(self.cfg.run.case)),
                                 ("seed", str(vec.seed)), ("rep", str(int(vec.state.reps[0])))])
        metrics = {name: float(v[0]) for name, v in vec.metrics.items()}
        self.scene.draw(self.surface, vec.state, vec.readings, metrics, opts)
        if self.mode == "rgb_array":
            return surface_to_array(self.surface)
        if self.window is None:
            pygame.display.init()
            self.window = pygame.display.set_mode(self.scene.size_px)
            pygame.display.set_caption(self.title)
        pygame.event.pump()
        self.window.blit(self.surface, (0, 0))
        pygame.display.flip()
        return None

    def close(self) -> None:
        if self.window is not None:
            import pygame

            pygame.display.quit()
            self.window = None


def make_vec(num_envs: int, cfg: Config | None = None, **kwargs: Any) -> VecEnv:
    """E worlds in one batch: ``VecEnv(num_envs, cfg, case=..., controller=..., timer_s=...,
    max_steps=..., seed=..., policy=..., autoreset=..., overrides=[...], obs_format="dict" | "flat",
    driven_swarm=None | "a" | "b" ..., driver="sm" | "crw" | "potential", action_type="modes" | "continuous",
    hybrid=False)``."""
    return VecEnv(num_envs, cfg, **kwargs)
