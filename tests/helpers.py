"""Shared test helpers: tiny configs, a stand-in policy, hand-built worlds, a policy's return."""

from __future__ import annotations

import numpy as np

from swarmwall.config import Config, load_config
from swarmwall.world.params import kernel_params
from swarmwall.world.state import WorldState

TINY_ROBOTS = 6  # per swarm: a chunk of a tiny plan takes a fraction of a second


def tiny_config(*sets: str, robots: int | tuple[int, int] = TINY_ROBOTS) -> Config:
    """A small validated config: ``robots`` per swarm (or (A, B)), then ``sets`` ("key=value",
    values in TOML syntax)."""
    a, b = (robots, robots) if isinstance(robots, int) else robots
    return load_config(None, [f"world.robots_a={a}", f"world.robots_b={b}", *sets])


def standin_policy(tokens: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """A deterministic stand-in for the trained network: wall next to a close non-nestmate, avoid a
    farther one, otherwise spread out from nestmates, random-walk when alone. tokens (..., K, 3),
    mask (..., K) -> modes (...) int8."""
    other = mask & (tokens[..., 2] < 0.5)
    near = (other & (tokens[..., 0] < 0.3)).any(axis=-1)
    act = np.where(mask.any(axis=-1), 0, 3)
    act = np.where(other.any(axis=-1), 1, act)
    return np.where(near, 2, act).astype(np.int8)


def policy_return(cfg: Config, policy, case: int, reps: int, steps: int) -> float:
    """Mean per-robot undiscounted training reward of ``policy`` (the RL controller) over ``steps``
    steps of replications 0..reps-1 of ``case``."""
    from swarmwall.simulation import Session
    from swarmwall.world.reward import reward

    session = Session(cfg.replace(**{"controller.name": "rl", "run.case": case}), reps, policy, extra=False)
    total = 0.0
    for _ in range(steps):
        res = session.step()
        total += reward(cfg, res.metrics, res.readings, res.state).astype(np.float64)
    return float(np.mean(total))


def noiseless_params(**overrides):
    sets = ["sensing.sigma_d=0", "sensing.sigma_aoa_deg=0", "world.crw_sigma=0"]
    sets += [f"{k.replace('__', '.')}={v}" for k, v in overrides.items()]
    return kernel_params(load_config(None, sets))


def hand_state(positions, swarm, headings=None, ctrl=None, timer=None, moving=None, seed=0) -> WorldState:
    """One replication with robots at ``positions`` (n, 2) of swarms ``swarm`` (n,)."""
    pos = np.asarray(positions, float)[None]
    n = pos.shape[1]
    return WorldState(
        pos=pos.copy(),
        heading=np.zeros((1, n)) if headings is None else np.asarray(headings, float)[None],
        vel=np.zeros((1, n, 2)),
        ctrl=np.zeros((1, n), np.int8) if ctrl is None else np.asarray(ctrl, np.int8)[None],
        timer=np.zeros((1, n), np.int32) if timer is None else np.asarray(timer, np.int32)[None],
        moving=np.ones((1, n), np.uint8) if moving is None else np.asarray(moving, np.uint8)[None],
        still=np.zeros((1, n), np.int32),
        swarm=np.asarray(swarm, np.int8),
        reps=np.zeros(1, np.int64),
        step=0,
        seed=seed,
    )


# A tiny RL training config (a few hundred steps), for tests of training runs.
TINY_RL = ["rl.episode_steps=100", "rl.buffer_size=2000", "rl.learning_starts=100", "rl.batch_size=16",
        "rl.hidden=16", "rl.target_every=50", "rl.eps_steps=200", "rl.eval_every=1000000",
        "rl.checkpoint_every=1000000", "rl.cases=[1, 3]", "rl.eval_reps=1", "rl.eval_steps=20",
        "controller.timer_s=0.5", "rl.total_steps=260"]


def tiny_rl(*extra: str):
    return tiny_config(*TINY_RL, *extra)


def same_run(a, b):
    """Two training run directories hold the same run: weights, replay, curve, manifest checks."""
    import json

    import torch

    from swarmwall.rl import checkpoint as ck

    ca = ck.load(a / ck.CHECKPOINT_NAME, ck.CHECKPOINT_FORMAT)
    cb = ck.load(b / ck.CHECKPOINT_NAME, ck.CHECKPOINT_FORMAT)
    for part in ("net", "target"):
        for k, v in ca[part].items():
            assert torch.equal(v, cb[part][k]), (part, k)
    for k, v in ca["replay"].items():
        if isinstance(v, torch.Tensor):
            assert torch.equal(v, cb["replay"][k]), k
    assert (a / "learning_curve.csv").read_bytes() == (b / "learning_curve.csv").read_bytes()
    ma, mb = (json.loads((d / "manifest.json").read_text()) for d in (a, b))
    assert ma["learning_curve"] == mb["learning_curve"] and ma["final_eval"] == mb["final_eval"]
    assert ma["check"] == mb["check"]
