"""The walling task for BenchMARL: ``from swarmwall.env.benchmarl import SwarmWallTask``.

    task = SwarmWallTask.WALLING.get_task()                       # the defaults of TaskConfig
    task = SwarmWallTask.WALLING.get_task({"case": 1, "group_map": "swarm", "overrides": ["world.robots_a=20"]})
    Benchmark(algorithm_configs=[MappoConfig.get_from_yaml()], tasks=[task], ...)   # or Experiment(task=task, ...)

The task parameters are :class:`TaskConfig`'s fields: the env's keywords, and ``overrides`` for any
other config key ("section.key=value"). The env is :func:`swarmwall.env.torchrl.make_env` with
BenchMARL's seed and device; both observation formats reach BenchMARL's models as flat features
(tokens flattened to 3K, the mask cast to float, or the flat format's (K, 4) flattened to 4K), the
actions are the four modes (discrete algorithms: MAPPO, IPPO, IQL, VDN, QMIX, ...), or with
``action_type="continuous"`` a bounded (turn rate, speed) per robot (continuous algorithms: MAPPO,
IPPO, MADDPG, ISAC, ...). Importing this
module needs BenchMARL (the ``marl`` extra); without it the ImportError says so in one line.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from swarmwall.env.torchrl import GROUP_MAPS, make_env, require

require("benchmarl", "swarmwall.env.benchmarl")

import torch  # noqa: E402
from benchmarl.environments.common import Task  # noqa: E402
from benchmarl.environments.pettingzoo.common import PettingZooClass  # noqa: E402
from torchrl.envs import DTypeCastTransform, FlattenObservation  # noqa: E402

from swarmwall.env.drivers import check_driven  # noqa: E402
from swarmwall.env.spaces import check_action_type, check_obs_format  # noqa: E402
from swarmwall.env.vector import env_config  # noqa: E402
from swarmwall.world.state import MAX_SWARMS  # noqa: E402


@dataclass
class TaskConfig:
    """The parameters of the walling task (``None``: the config's value).

    Attributes:
        case: the layout (``run.case``). timer_s: the walling timer (``controller.timer_s``).
        max_cycles: episode length in steps (None: ``rl.episode_steps``).
        obs_format: "dict" or "flat". group_map: "agents" (one group) or "swarm" (one per swarm).
        driven_swarm: a swarm driven by ``driver`` ("sm", "crw" or "potential") instead of learning, or None.
        action_type: "modes" (the four RL modes) or "continuous" (turn rate, speed).
        hybrid: continuous control with the walling timer (a robot that stops is committed).
        overrides: any other config keys, "section.key=value".
    """

    case: int | str | None = None
    timer_s: float | None = None
    max_cycles: int | None = None
    obs_format: str = "dict"
    group_map: str = "agents"
    driven_swarm: str | None = None
    driver: str = "sm"
    action_type: str = "modes"
    hybrid: bool = False
    overrides: list[str] = field(default_factory=list)

    def __post_init__(self):
        check_obs_format(self.obs_format)
        check_action_type(self.action_type)
        if self.group_map not in GROUP_MAPS:
            raise ValueError(f"group_map must be one of {GROUP_MAPS}, got {self.group_map!r}")
        check_driven(self.driven_swarm, self.driver, MAX_SWARMS)  # the env checks it against its swarms
        self.overrides = list(self.overrides or [])


class SwarmWallClass(PettingZooClass):
    """BenchMARL's task class of the walling env (``config``: :class:`TaskConfig`'s fields)."""

    def __init__(self, name: str, config: dict[str, Any] | None):
        super().__init__(name, asdict(TaskConfig(**(config or {}))))

    def get_env_fun(self, num_envs, continuous_actions, seed, device):
        kwargs = dict(self.config)
        return lambda: make_env(None, seed=seed, device=device, **kwargs)

    def supports_continuous_actions(self) -> bool:
        return self.config["action_type"] == "continuous"

    def supports_discrete_actions(self) -> bool:
        return self.config["action_type"] == "modes"

    def has_state(self) -> bool:
        return False

    def has_render(self, env) -> bool:
        return False

    def max_steps(self, env) -> int:
        c = self.config
        if c["max_cycles"] is not None:
            return int(c["max_cycles"])
        return int(env_config(None, case=c["case"], overrides=c["overrides"]).rl.episode_steps)

    def get_env_transforms(self, env) -> list:
        """Every group's observation as flat features: BenchMARL's MLPs read one feature dimension."""
        groups = list(env.group_map)
        if self.config["obs_format"] == "flat":
            return [FlattenObservation(-2, -1, in_keys=[(g, "observation") for g in groups])]
        return [FlattenObservation(-2, -1, in_keys=[(g, "observation", "tokens") for g in groups]),
                DTypeCastTransform(torch.int8, torch.float32, in_keys=[(g, "observation", "mask") for g in groups])]

    @staticmethod
    def env_name() -> str:
        return "swarmwall"


class SwarmWallTask(Task):
    """The swarmwall tasks: walling between the swarms (the layout and everything else is in the config)."""

    WALLING = None

    @staticmethod
    def associated_class():
        return SwarmWallClass

    def get_from_yaml(self, path: str | None = None):
        """The task with :class:`TaskConfig`'s defaults (BenchMARL has no yaml of it), or from ``path``."""
        return self.get_task(config={}) if path is None else super().get_from_yaml(path)
