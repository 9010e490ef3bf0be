"""Upfront estimates of the memory and work of a run, refused above a limit before anything starts.

A request that cannot finish (a trillion replications) or cannot fit (metrics of 10^8 steps held
in memory) is refused with one line instead of ending in a hang or an out-of-memory kill.

The limits are the user's, set in the environment so that they never enter a config digest:
``SWARMWALL_MAX_MEMORY_GB`` (default: 80% of the physical memory) and ``SWARMWALL_MAX_AGENT_STEPS``
(default 1e12 robot-steps, about a day of simulation on one core). The estimates are deliberately
generous upper bounds of what the code holds at once; they are not measurements.
"""

from __future__ import annotations

import os

from swarmwall.config import MAX_REPS, Config
from swarmwall.errors import ConfigError

MEMORY_ENV = "SWARMWALL_MAX_MEMORY_GB"
WORK_ENV = "SWARMWALL_MAX_AGENT_STEPS"
DEFAULT_AGENT_STEPS = 1e12

# Bytes per robot of one replication: state (positions, velocities, heading, modes, timers) plus
# scratch of the metrics (hulls, cell lists), and per sensed neighbour slot (ids, distance, angle,
# flags, RL tokens). Upper bounds read off world/state.py and kernel/columns.py.
_ROBOT_BYTES = 400
_SLOT_BYTES = 64
# Bytes per metric value kept per step: the float64 array, plus the tidy table built from it
# (label columns, Arrow buffers) when it is written.
_METRIC_BYTES = 8 * 4
_METRIC_COLUMNS = 24


def _env_float(name: str, default: float) -> float:
    raw = os.environ.get(name)
    if raw is None or raw.strip() == "":
        return default
    try:
        value = float(raw)
    except ValueError:
        raise ConfigError(f"{name} must be a number, got {raw!r}") from None
    if not value > 0 or value != value or value == float("inf"):
        raise ConfigError(f"{name} must be a finite positive number, got {raw!r}")
    return value


def physical_memory() -> float:
    """Physical memory in bytes (a large number where the platform does not say)."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 64e9


def memory_limit() -> float:
    """The memory a run may plan to hold, bytes."""
    return _env_float(MEMORY_ENV, 0.8 * physical_memory() / 1e9) * 1e9


def work_limit() -> float:
    """The robot-steps a command may plan to simulate."""
    return _env_float(WORK_ENV, DEFAULT_AGENT_STEPS)


def run_bytes(cfg: Config, reps: int, steps: int | None = None, frames: int = 0) -> float:
    """Memory of ``reps`` replications of ``cfg`` simulated together for ``steps`` steps (default
    ``cfg.run.steps``), keeping ``frames`` position frames of every replication."""
    steps = cfg.run.steps if steps is None else steps
    n = cfg.n_robots
    state = reps * n * (_ROBOT_BYTES + _SLOT_BYTES * cfg.sensing.k)
    metrics = reps * (steps + 1) * _METRIC_COLUMNS * _METRIC_BYTES
    positions = reps * frames * n * 2 * 4
    return float(state + metrics + positions)


def _gb(x: float) -> str:
    return f"{x / 1e9:.3g} GB"


def check(what: str, memory: float = 0.0, agent_steps: float = 0.0, less: str = "fewer replications or steps") -> None:
    """Refuse (``ConfigError``, one line) a request whose memory estimate or work is over the limit;
    ``less`` says what to reduce."""
    mem_max = memory_limit()
    if memory > mem_max:
        raise ConfigError(f"{what} would hold about {_gb(memory)} in memory, over the limit of {_gb(mem_max)} "
                          f"({less}, or raise {MEMORY_ENV})")
    work_max = work_limit()
    if agent_steps > work_max:
        raise ConfigError(f"{what} is {agent_steps:.3g} robot-steps of simulation, over the limit of "
                          f"{work_max:.3g} ({less}, or raise {WORK_ENV})")


def check_run(cfg: Config, reps: int | None = None, frames: int = 0, what: str = "this run") -> None:
    """``check`` for ``reps`` (default ``cfg.run.reps``) replications of ``cfg`` run in one batch."""
    reps = cfg.run.reps if reps is None else reps
    check(what, run_bytes(cfg, reps, frames=frames), float(reps) * cfg.run.steps * cfg.n_robots)


def network_bytes(hidden: int, heads: int, k: int, observations: float, training: bool) -> float:
    """Memory of a Q-network of width ``hidden`` and ``heads`` heads: its parameters in every copy
    training keeps (online, target, gradients, Adam's two moments, folded copies), plus the
    activations of one pass over ``observations`` observations of ``k`` tokens (``training``: kept
    for the backward pass)."""
    params = 4.0 * (4 * hidden * hidden + 16 * hidden)  # embed, in/out projections, head, norm
    per_token = hidden * (12 if training else 4) + heads * k * (4 if training else 2)
    return 8 * params + float(observations) * k * per_token * 4


def check_training(cfg: Config, runs: int = 1, parallel: int = 1) -> None:
    """``check`` for ``swarmwall train``: the replay buffer (held twice while a checkpoint is written),
    the training worlds, an evaluation run and the network (a gradient update on a batch of
    transitions, or the greedy pass over every training or evaluation robot, whichever is larger);
    work = training steps of every training world. ``runs`` runs (``train --seeds``) of which
    ``parallel`` train at once multiply the work and the memory."""
    rl = cfg.rl
    # obs and next_obs (K tokens of 3 float32 + a bool mask each), action int64, reward, discount
    transition = 2 * cfg.sensing.k * (3 * 4 + 1) + 8 + 4 + 4
    shape = (rl.hidden, rl.heads, cfg.sensing.k)
    net = max(network_bytes(*shape, 2 * rl.batch_size, training=True),
              network_bytes(*shape, max(rl.num_envs, rl.eval_reps) * cfg.n_robots, training=False))
    memory = (2 * rl.buffer_size * transition + run_bytes(cfg, rl.num_envs, steps=1)
              + run_bytes(cfg, rl.eval_reps, steps=rl.eval_steps) + net)
    what = "this training run" if runs == 1 else f"{runs} training runs ({min(runs, parallel)} at once)"
    check(what, memory * min(runs, parallel), float(rl.total_steps) * rl.num_envs * cfg.n_robots * runs,
          less="fewer steps, seeds or jobs, or smaller rl.buffer_size, batch_size, hidden or num_envs")


def check_replications(start: int, count: int, what: str = "--rep-start") -> None:
    """Refuse replication ids ``start .. start + count - 1`` outside 0 .. MAX_REPS - 1, the range of
    replications of the config (``run.reps``), which keeps them apart from the training worlds'."""
    if not 0 <= start or not 0 < count or start + count > MAX_REPS:
        raise ConfigError(f"{what} {start} with {count} replications would use replication ids {start} .. "
                          f"{start + count - 1}; they must lie in 0 .. {MAX_REPS - 1:,}")
