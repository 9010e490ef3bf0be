"""Which RL policy a results directory was made with: loading it, its behavioural fingerprint
(part of every RL chunk's digest) and the file it came from (recorded in the manifest)."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from typing import Any

import numpy as np

from swarmwall.config import Config
from swarmwall.errors import ExperimentError
from swarmwall.simulation import Policy
from swarmwall.world.state import TOKEN_CHANNELS

PolicyLoader = Callable[[Config], Policy]


def default_policy_loader(cfg: Config) -> Policy:
    """The policy of ``cfg.controller.policy`` (None = the shipped one), via ``swarmwall.rl``.

    Any failure is an :class:`ExperimentError` saying how to proceed: RL cells never silently fall
    back to another controller.
    """
    try:
        from swarmwall.rl.policy import load_policy
    except ImportError as err:
        raise ExperimentError(
            f"the RL cells need the trained policy, but swarmwall.rl.policy cannot be imported ({err}); "
            "install the 'rl' extra, or leave RL out with --controllers sm,crw") from None
    try:
        return load_policy(cfg.controller.policy, precision=cfg.controller.precision)
    except Exception as err:  # whatever the loader raises (its own errors included), one line
        which = cfg.controller.policy or "the shipped policy"
        raise ExperimentError(f"cannot load RL policy {which}: {err}; pass --policy PATH, or leave RL "
                              "out with --controllers sm,crw") from None


def policy_fingerprint(policy: Policy, k: int, n_obs: int = 512) -> str:
    """A behavioural digest of ``policy``: the hash of its greedy actions on fixed observations.

    It identifies the policy whatever it is (a checkpoint, an injected callable), so a DIR whose RL
    rows came from another policy is refused like any other changed config.
    """
    rng = np.random.Generator(np.random.PCG64(20251022))
    tokens = np.empty((1, n_obs, k, len(TOKEN_CHANNELS)), np.float32)
    for c, (_, low, high) in enumerate(TOKEN_CHANNELS):  # a bit channel has integer bounds
        tokens[..., c] = (rng.integers(low, high + 1, (1, n_obs, k)) if isinstance(low, int)
                          else rng.uniform(low, high, (1, n_obs, k)))
    n_valid = rng.integers(0, k + 1, n_obs)
    mask = np.arange(k)[None, None, :] < n_valid[None, :, None]
    tokens[~mask] = 0.0
    actions = np.asarray(policy(tokens, mask)).astype(np.int64).reshape(-1)
    if actions.shape != (n_obs,):
        raise ExperimentError(f"the RL policy returned {actions.size} actions for {n_obs} robots")
    return hashlib.sha256(actions.tobytes()).hexdigest()[:16]


def policy_info(policy: Any, source: str | None) -> dict[str, Any]:
    """What identifies the policy beyond its fingerprint: its file and that file's sha256 when it
    came from ``swarmwall.rl`` (an injected callable has none)."""
    info: dict[str, Any] = {"class": type(policy).__name__}
    try:
        from swarmwall.rl.policy import is_loaded_policy, resolve_path

        if is_loaded_policy(policy):
            path = resolve_path(source)
            info["file"] = str(path)
            info["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
            info["precision"] = policy.precision
            info["backend"] = policy.backend
    except Exception:  # informational only; the fingerprint is what the digest uses
        pass
    return info
