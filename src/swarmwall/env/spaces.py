"""What the three front ends share: the observation formats and their spaces, and the action rule.

Observation formats (``obs_format``), for one robot with K neighbour slots:

- ``"dict"``: ``{"tokens": (K, 3) float32, "mask": (K,)}``, tokens = (d / UWB range, AoA / pi,
  same-swarm bit), mask 1 where a neighbour is present; absent slots are zero tokens.
- ``"flat"``: one ``(K, 4)`` float32 array, the three token features plus the mask as a fourth
  channel (1.0 present, 0.0 absent), for libraries and MLP policies that take a single ``Box``.

Both hold exactly the same numbers. Actions (``action_type``): ``"modes"``, an integer mode 0..3 per
robot (see :func:`check_actions`); ``"continuous"``, a (turn rate rad/s, speed m/s) pair per robot,
clipped to :func:`action_bounds` (see :func:`check_continuous`).

Gymnasium is imported only by the functions that build spaces, so the batched env needs none.
"""

from __future__ import annotations

import numpy as np

from swarmwall.controllers import rl

OBS_FORMATS = ("dict", "flat")
ACTION_TYPES = ("modes", "continuous")
# Per-channel bounds of a token: d / range >= 0 (noise can push it past 1, so no finite upper
# bound), AoA / pi in [-1, 1], same-swarm bit; the flat format adds the mask channel in [0, 1].
_LOW = (0.0, -1.0, 0.0, 0.0)
_HIGH = (np.inf, 1.0, 1.0, 1.0)


def check_obs_format(obs_format: str) -> str:
    if obs_format not in OBS_FORMATS:
        raise ValueError(f"obs_format must be one of {OBS_FORMATS}, got {obs_format!r}")
    return obs_format


def check_action_type(action_type: str) -> str:
    if action_type not in ACTION_TYPES:
        raise ValueError(f"action_type must be one of {ACTION_TYPES}, got {action_type!r}")
    return action_type


def action_bounds(cfg) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) (2,) float64 of a continuous action (turn rate rad/s, speed m/s):
    [-continuous.turn_rate_max, 0] to [continuous.turn_rate_max, world.speed]."""
    t = float(cfg.continuous.turn_rate_max)
    return np.array([-t, 0.0]), np.array([t, float(cfg.world.speed)])


def continuous_space(cfg, lead: tuple[int, ...] = ()):
    """Gymnasium Box of continuous actions, shape ``lead + (2,)``, float32, :func:`action_bounds`."""
    from gymnasium import spaces

    low, high = action_bounds(cfg)
    shape = lead + (2,)
    return spaces.Box(low=np.broadcast_to(low.astype(np.float32), shape).copy(),
                      high=np.broadcast_to(high.astype(np.float32), shape).copy(), dtype=np.float32)


def check_continuous(actions, shape: tuple[int, ...], low: np.ndarray, high: np.ndarray,
                     what: str = "actions") -> np.ndarray:
    """The continuous action rule: ``actions`` of ``shape`` (..., 2), real and finite; each
    (turn rate, speed) is clipped to [low, high] (out-of-range values are the policy's to make, as
    a Gaussian policy's are). Booleans, strings, NaN and infinities are refused with a ValueError.
    Returns float64 of ``shape``."""
    a = np.asarray(actions)
    if a.shape != tuple(shape):
        raise ValueError(f"{what} must have shape {tuple(shape)} (turn rate rad/s, speed m/s), got {a.shape}")
    if a.dtype.kind not in "iuf":
        first = _plain(a.flat[0]) if a.size else None
        raise ValueError(f"{what} must be real numbers (turn rate rad/s, speed m/s), got {first!r} ({a.dtype})")
    bad = ~np.isfinite(a)
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{what} must be finite, got {_plain(a[bad].flat[0])!r} at {where}")
    return np.clip(a.astype(np.float64), low, high)


def _box(k: int, lead: tuple[int, ...], channels: int):
    from gymnasium import spaces

    shape = lead + (k, channels)
    low = np.broadcast_to(np.array(_LOW[:channels], np.float32), shape)
    high = np.broadcast_to(np.array(_HIGH[:channels], np.float32), shape)
    return spaces.Box(low=low.copy(), high=high.copy(), dtype=np.float32)


def token_space(k: int, lead: tuple[int, ...] = ()):
    """Gymnasium Box of neighbour tokens, shape ``lead + (k, 3)``."""
    return _box(k, lead, 3)


def mask_space(k: int, lead: tuple[int, ...] = ()):
    """The int8 0/1 mask of ``lead`` robots: ``MultiBinary(k)`` for one robot (an integer ``n``, the
    form every library's converter reads) and ``Box(0, 1, lead + (k,), int8)`` for several (a
    multi-dimensional ``MultiBinary`` has a tuple ``n``, which TorchRL cannot turn into a spec)."""
    from gymnasium import spaces

    if not lead:
        return spaces.MultiBinary(int(k))
    return spaces.Box(low=0, high=1, shape=lead + (int(k),), dtype=np.int8)


def observation_space(obs_format: str, k: int, lead: tuple[int, ...] = ()):
    """The Gymnasium space of ``obs_format`` for ``lead`` robots: a ``Dict(tokens Box(lead + (k, 3)),
    mask`` :func:`mask_space` ``)`` (mask int8) or a ``Box(lead + (k, 4))``."""
    from gymnasium import spaces

    if check_obs_format(obs_format) == "flat":
        return _box(k, lead, 4)
    return spaces.Dict({"tokens": token_space(k, lead), "mask": mask_space(k, lead)})


def flat_obs(tokens: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The flat format: tokens (..., K, 3) and mask (..., K) -> (..., K, 4) float32."""
    return np.concatenate([tokens, mask[..., None].astype(np.float32)], axis=-1)


def format_obs(tokens: np.ndarray, mask: np.ndarray, obs_format: str):
    """Tokens (..., K, 3) float32 and mask (..., K) bool in ``obs_format`` (the dict keeps the bool mask;
    the PettingZoo and Gymnasium front ends cast it to their int8 ``MultiBinary``)."""
    if obs_format == "flat":
        return flat_obs(tokens, mask)
    return {"tokens": tokens, "mask": mask}


def check_actions(actions, shape: tuple[int, ...], what: str = "actions", n_actions: int = rl.N_ACTIONS) -> np.ndarray:
    """The action rule of every front end: ``actions`` of ``shape``, each an integer mode
    0..n_actions-1 (the controller's modes: 4 for ``rl``, 5 for ``rl_seek``). Integer dtypes are
    accepted, and floats only when every value is exactly an integer (2.0, not 2.7); booleans,
    strings, NaN and out-of-range values are refused with a ValueError naming the first bad value.
    Returns int8 modes of ``shape``."""
    a = np.asarray(actions)
    if a.shape != tuple(shape):
        raise ValueError(f"{what} must have shape {tuple(shape)}, got {a.shape}")
    top = n_actions - 1
    rule = f"{what} must be {'an integer mode' if a.ndim == 0 else 'integer modes'} 0..{top}"
    if a.dtype.kind == "f":
        bad = ~np.isfinite(a) | (a != np.round(a)) | (a < 0) | (a > top)
    elif a.dtype.kind in "iu":
        bad = (a < 0) | (a > top)
    else:
        first = _plain(a.flat[0]) if a.size else None
        raise ValueError(f"{rule}, got {first!r} ({type(first).__name__ if a.ndim == 0 else a.dtype})")
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        at = f" at {where}" if where else ""
        raise ValueError(f"{rule}, got {_plain(a[bad].flat[0])!r}{at}")
    return a.astype(np.int8)


def _plain(x):
    """A NumPy scalar as the Python value it holds, for error messages."""
    return x.item() if isinstance(x, np.generic) else x


def check_action(value, agent: str, n_actions: int = rl.N_ACTIONS) -> int:
    """One agent's action under the same rule (``agent`` names it in the error): a scalar."""
    what = f"the action of {agent}"
    if np.shape(value) != ():
        raise ValueError(f"{what} must be an integer mode 0..{n_actions - 1}, got {value!r}")
    return int(check_actions(value, (), what, n_actions))
