"""Throughput benchmarks of the step kernel (used by ``swarmwall bench`` and ``benchmarks/``)."""

from __future__ import annotations

import math
import os
import platform
import statistics
import time
from collections.abc import Callable

import numba

from swarmwall.config import load_config
from swarmwall.simulation import Session


def time_steps(controller: str, case: int, reps: int, robots_per_swarm: int, steps: int, repeats: int,
               arena: float | None = None, extra: bool = True) -> float:
    """Median seconds per step of ``reps`` replications (after a JIT warm-up); ``extra=False``
    computes only the paper's metrics (coverage, mixing, state counts)."""
    n = 2 * robots_per_swarm
    arena = arena if arena is not None else 10.0 * math.sqrt(n / 60.0)
    cfg = load_config(None, [f"world.robots_a={robots_per_swarm}", f"world.robots_b={robots_per_swarm}",
                             f"world.arena={arena}", f"controller.name=\"{controller}\"", f"run.case={case}"])
    session = Session(cfg, reps, extra=extra)
    session.step()  # compile / load the cache
    start = session.state
    times = []
    for _ in range(repeats):
        session.reset(start)
        t0 = time.perf_counter()
        for _ in range(steps):
            session.step()
        times.append((time.perf_counter() - t0) / steps)
    return statistics.median(times)


def run_benchmarks(repeats: int = 5, echo: Callable[[str], None] | None = None,
                   scaling: tuple[int, ...] = (60, 200, 1000, 10_000)) -> dict:
    say = echo or (lambda _msg: None)
    agent_steps = 100 * 60 / time_steps("sm", 3, 100, 30, 100, repeats, extra=False)
    say(f"SM, case 3, 100 reps x 60 robots, the paper's metrics every step: {agent_steps / 1e6:.2f} "
        "M agent-steps/s")
    agent_steps_all = 100 * 60 / time_steps("sm", 3, 100, 30, 100, repeats)
    say(f"  with every metric (clusters, kNN purity, contacts, gap, ...): {agent_steps_all / 1e6:.2f} "
        "M agent-steps/s")
    rows = []
    for n in scaling:
        # few steps for large N keep the default run short (N = 10,000: 10 steps per timed run)
        dt = time_steps("sm", 3, 1, n // 2, max(10, 20000 // n), repeats)
        rows.append({"robots": n, "steps_per_s": 1.0 / dt, "ms_per_step": dt * 1e3})
        say(f"  one replication, N = {n:>6}: {1.0 / dt:10.0f} steps/s ({dt * 1e3:.3f} ms/step)")
    return {
        "agent_steps_per_s": agent_steps,
        "agent_steps_per_s_all_metrics": agent_steps_all,
        "scaling": rows,
        "threads": numba.get_num_threads(),
        "cpus": os.cpu_count(),
        "machine": platform.processor() or platform.machine(),
    }
