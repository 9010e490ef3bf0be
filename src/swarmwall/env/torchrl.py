"""The walling env as a TorchRL env: ``swarmwall.env.torchrl.make_env(...)``.

    from swarmwall.env.torchrl import make_env
    env = make_env(case=3, group_map="swarm")   # groups "a" and "b", dict observations
    td = env.rollout(100)

It is TorchRL's ``PettingZooWrapper`` around :func:`swarmwall.env.parallel_env`, with a group map
chosen by name: ``"agents"`` (every robot in one group, the paper's parameter sharing), ``"swarm"``
(one group per swarm, for a policy per swarm) or any dict of group -> agent names. Both observation
formats work as they come: ``"dict"`` gives ``(group, "observation", "tokens")`` (n, K, 3) and
``(group, "observation", "mask")`` (n, K) int8, ``"flat"`` one ``(group, "observation")``
(n, K, 4). ``action_type="continuous"`` gives each group a bounded ``(group, "action")`` (n, 2) of
(turn rate rad/s, speed m/s) instead of the modes. TorchRL is optional (the ``marl`` extra) and
imported only when an env is made.
"""

from __future__ import annotations

from typing import Any

from swarmwall.config import Config
from swarmwall.env import parallel_env

GROUP_MAPS = ("agents", "swarm")


def require(module: str, what: str):
    """Import ``module``, or an ImportError in one line saying which extra installs it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise ImportError(f"{what} needs {module.split('.')[0]}: pip install 'swarmwall[marl]' ({err})") from None


def groups_of(env, groups: str | dict[str, list[str]] = "agents") -> dict[str, list[str]]:
    """The TorchRL group map of the PettingZoo ``env``: ``"agents"`` -> ``{"agents": every agent}``, ``"swarm"`` ->
    ``{"a": [a_0, ...], "b": [...]}`` (learning swarms only), a dict -> itself."""
    if isinstance(groups, dict):
        return {str(g): list(agents) for g, agents in groups.items()}
    if groups == "agents":
        return {"agents": list(env.possible_agents)}
    if groups == "swarm":
        return env.swarm_groups()
    raise ValueError(f"group_map must be one of {GROUP_MAPS} or a dict of group -> agents, got {groups!r}")


def make_env(cfg: Config | None = None, *, group_map: str | dict[str, list[str]] = "agents", seed: int | None = None,
             device: Any = "cpu", categorical_actions: bool = True, **env_kwargs: Any):
    """A TorchRL ``PettingZooWrapper`` of ``parallel_env(cfg, **env_kwargs)`` (``case=``, ``timer_s=``,
    ``max_cycles=``, ``obs_format=``, ``overrides=[...]``, ``driven_swarm=``, ``driver=``, ``action_type=``,
    ``hybrid=``...), grouped
    by ``group_map`` and reset with ``seed`` (replication 0 of it; later resets move on)."""
    pz = require("torchrl.envs.libs.pettingzoo", "swarmwall.env.torchrl")
    penv = parallel_env(cfg, **env_kwargs)
    return pz.PettingZooWrapper(env=penv, group_map=groups_of(penv, group_map),
                                categorical_actions=categorical_actions, seed=seed, device=device)
