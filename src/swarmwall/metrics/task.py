"""Task metrics derived from a rollout's per-step columns (docs/tasks.md).

Throughput and wall persistence are functions of the recorded cumulative trips and of the
``stopped`` / ``stop_starts`` columns; nothing here simulates.
"""

from __future__ import annotations

import numpy as np


def throughput(trips: np.ndarray, n_robots: int, window: int) -> np.ndarray:
    """Round trips per robot per 1,000 steps over the last ``window`` steps, (..., T + 1) from the
    cumulative trips (..., T + 1) of a swarm of ``n_robots`` at steps 0..T. Before ``window`` steps
    have passed the window is the steps so far; step 0 gives 0."""
    trips = np.asarray(trips, np.float64)
    t = np.arange(trips.shape[-1])
    back = np.maximum(t - window, 0)
    span = np.maximum(t - back, 1)
    return (trips - trips[..., back]) / (max(n_robots, 1) * span) * 1000.0


def wall_lifetime(stopped: np.ndarray, starts: np.ndarray, n_robots: int) -> np.ndarray:
    """Mean length in steps of a robot's stretch of standing still, per replication: the robot-steps
    stood still over steps 1..T divided by the stretches begun in them; (R,) from the (R, T + 1)
    ``stopped`` fraction and ``stop_starts`` count columns. NaN where no robot ever stopped."""
    still = (np.asarray(stopped)[:, 1:] * n_robots).sum(axis=1)
    begun = np.asarray(starts)[:, 1:].sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(begun > 0, still / np.maximum(begun, 1), np.nan)


def persistence(stopped: np.ndarray, early: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """(early, late) fraction of robots standing still, per replication: means of ``stopped``
    (R, T + 1) over the first and the last ``early`` fraction of steps 1..T. Walls that dissolve
    show late < early."""
    s = np.asarray(stopped)[:, 1:]
    w = max(1, int(np.ceil(early * s.shape[1])))
    return s[:, :w].mean(axis=1), s[:, -w:].mean(axis=1)


def task_summary(metric, sizes: list[int], window: int) -> dict[str, np.ndarray]:
    """Per replication (R,) scores of a task run, from ``metric(name)`` -> (R, T + 1) columns and the
    swarm sizes: ``trips_<s>`` round trips per robot of swarm s by the end, ``throughput_<s>`` its
    trips per robot per 1,000 steps over the last ``window`` steps, ``trips`` per robot of all
    swarms, ``mixing`` and ``stopped`` means over steps 1..T, ``stopped_early`` / ``stopped_late``
    (``persistence``) and ``wall_lifetime`` (steps, ``wall_lifetime``)."""
    letters = "abcd"
    out: dict[str, np.ndarray] = {}
    total = 0.0
    for s, n in enumerate(sizes):
        trips = metric(f"trips_{letters[s]}")
        out[f"trips_{letters[s]}"] = trips[:, -1] / n
        out[f"throughput_{letters[s]}"] = throughput(trips, n, window)[:, -1]
        total = total + trips[:, -1]
    out["trips"] = total / sum(sizes)
    out["mixing"] = metric("mixing")[:, 1:].mean(axis=1)
    stopped = metric("stopped")
    out["stopped"] = stopped[:, 1:].mean(axis=1)
    out["stopped_early"], out["stopped_late"] = persistence(stopped)
    out["wall_lifetime"] = wall_lifetime(stopped, metric("stop_starts"), sum(sizes))
    return out
