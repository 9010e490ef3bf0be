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
from swarmwall.kernel.rollout import run_block
from swarmwall.simulation import Session

# How a timed run steps the world: "block", ``Session.run`` (for controllers without a policy the
# multi-step kernel, what ``simulate`` and ``reproduce`` run); "step", ``Session.step`` once per
# step (one kernel call each for sensing and for the rest, as RL and the viewer step); "search",
# ``run_block`` sensing with the per-step search instead of the candidate lists (the same results).
PATHS = ("block", "step", "search")


def time_steps(controller: str, case: int, reps: int, robots_per_swarm: int, steps: int, repeats: int,
               arena: float | None = None, extra: bool = True, path: str = "block", policy=None,
               sets: tuple[str, ...] = ()) -> float:
    """Median seconds per step of ``reps`` replications (after a JIT warm-up); ``extra=False``
    computes only the paper's metrics (coverage, mixing, state counts); ``path`` one of ``PATHS``
    ("search" only for controllers without a policy); ``policy`` for the RL controller; ``sets``
    further config overrides (``key=value``)."""
    n = 2 * robots_per_swarm
    arena = arena if arena is not None else 10.0 * math.sqrt(n / 60.0)
    cfg = load_config(None, list(sets)).replace(**{
        "world.robots_a": robots_per_swarm, "world.robots_b": robots_per_swarm, "world.arena": arena,
        "controller.name": controller, "run.case": case})
    session = Session(cfg, reps, policy, extra=extra)
    session.run(2)  # compile / load the cache, both paths
    session.step()
    start = session.state

    def timed() -> None:
        if path == "step":
            for _ in range(steps):
                session.step()
        elif path == "block":
            session.run(steps)
        else:
            run_block(start, session.params, session.controller, steps, extra=extra, lists=False)

    if path == "search":
        run_block(start, session.params, session.controller, 1, extra=extra, lists=False)
    times = []
    for _ in range(repeats):
        session.reset(start)
        t0 = time.perf_counter()
        timed()
        times.append((time.perf_counter() - t0) / steps)
    return statistics.median(times)


def run_benchmarks(repeats: int = 5, echo: Callable[[str], None] | None = None,
                   scaling: tuple[int, ...] = (60, 200, 1000, 10_000), paths: tuple[str, ...] = PATHS) -> dict:
    """Agent-steps per second of SM on case 3 (100 x 60 robots) for each path, and the cost of one
    replication of N robots per step (``scaling``), with the paper's metrics and with every metric."""
    say = echo or (lambda _msg: None)
    res: dict = {}
    for extra in (False, True):
        what = "every metric" if extra else "the paper's metrics"
        for path in paths:
            rate = 100 * 60 / time_steps("sm", 3, 100, 30, 100, repeats, extra=extra, path=path)
            key = "agent_steps_per_s" + ("_all_metrics" if extra else "") + ("" if path == "block" else f"_{path}")
            res[key] = rate
            say(f"SM, case 3, 100 reps x 60 robots, {what}, path {path!r}: {rate / 1e6:.2f} M agent-steps/s")
    rows = []
    for n in scaling:
        row: dict = {"robots": n}
        for extra in (False, True):
            for path in paths:
                # few steps for large N keep the default run short (N = 10,000: 10 steps per timed run)
                dt = time_steps("sm", 3, 1, n // 2, max(10, 20000 // n), repeats, extra=extra, path=path)
                tag = ("" if extra else "_paper") + ("" if path == "block" else f"_{path}")
                row[f"steps_per_s{tag}"] = 1.0 / dt
                row[f"ms_per_step{tag}"] = dt * 1e3
        rows.append(row)
        say(f"  one replication, N = {n:>6}: {row['steps_per_s_paper']:9.0f} steps/s paper metrics, "
            f"{row['steps_per_s']:9.0f} every metric (multi-step kernel)")
    return res | {
        "scaling": rows,
        "threads": numba.get_num_threads(),
        "cpus": os.cpu_count(),
        "machine": platform.processor() or platform.machine(),
        "load_average": os.getloadavg(),
    }
