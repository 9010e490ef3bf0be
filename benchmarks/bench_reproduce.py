"""Where the time of ``swarmwall reproduce`` goes: ``python benchmarks/bench_reproduce.py [--steps S]``.

Times one chunk of every kind of cell of the paper's plan for ``S`` steps (after a JIT warm-up) and
extrapolates linearly to the full plan (100 replications x 5,000 steps grid, 2 runs x 5,000 steps
sweep over 10..100 robots per swarm), by controller. The sweep is sampled at a few sizes and
interpolated in the number of robots. RL needs the shipped policy (``swarmwall.rl``); without it
the RL rows are reported as unavailable. A real run's per-cell wall times are in its
``manifest.json`` (``cells.*.wall_time_s``); docs/reproduction.md compares both.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from swarmwall.config import load_config
from swarmwall.experiments.chunks import simulate_chunk
from swarmwall.experiments.plan import Chunk, build_plan, sweep_sizes
from swarmwall.experiments.policy_id import ExperimentError, default_policy_loader


def time_chunk(plan, chunk, policy, steps: int) -> float:
    """Seconds for ``chunk`` at ``steps`` steps (its cell shortened), JIT already warm."""
    from dataclasses import replace

    short = replace(chunk.cell, steps=steps)
    ch = Chunk(short, chunk.start, chunk.stop)
    warm = Chunk(replace(short, steps=2), chunk.start, min(chunk.stop, chunk.start + 1))
    simulate_chunk(plan, warm, policy)
    t0 = time.perf_counter()
    simulate_chunk(plan, ch, policy)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200, help="steps timed per chunk (extrapolated to 5000)")
    ap.add_argument("--chunk-reps", type=int, default=25)
    ap.add_argument("--sweep-sample", default="10,50,100", help="robots per swarm timed in the sweep")
    args = ap.parse_args()
    base = load_config(None)
    full = build_plan(base, sweep=sweep_sizes(10), chunk_reps=args.chunk_reps)
    try:
        policy = default_policy_loader(base)
    except ExperimentError as err:
        print(f"RL: {err}")
        policy = None
    rows = []
    for ctrl in ("sm", "crw", "rl"):
        if ctrl == "rl" and policy is None:
            continue
        cell = next(c for c in full.cells if c.kind == "grid" and c.controller == ctrl and c.case == 3)
        ch = full.chunks(cell)[0]
        s = time_chunk(full, ch, policy, args.steps)
        n_cells = sum(1 for c in full.cells if c.kind == "grid" and c.controller == ctrl)
        per_cell = s * cell.steps / args.steps * cell.reps / (ch.stop - ch.start)
        rows.append({"part": f"grid/{ctrl}", "cells": n_cells, "timed_s": s, "per_cell_s": per_cell,
                     "total_s": per_cell * n_cells})
    sample = [int(x) for x in args.sweep_sample.split(",")]
    for ctrl in ("sm", "rl"):
        if ctrl == "rl" and policy is None:
            continue
        cells = [c for c in full.cells if c.kind == "sweep" and c.controller == ctrl]
        ts = []
        for n in sample:
            cell = next(c for c in cells if c.robots_a == n and c.robots_b == n)
            ts.append(time_chunk(full, full.chunks(cell)[0], policy, args.steps) * cell.steps / args.steps)
        # interpolate in the total robot count of each cell (cost grows with it)
        total = sum(float(np.interp(c.robots_a + c.robots_b, [2 * n for n in sample], ts)) for c in cells)
        rows.append({"part": f"sweep/{ctrl}", "cells": len(cells), "timed_s": float(sum(ts)),
                     "per_cell_s": total / len(cells), "total_s": total})
    print(f"{'part':<12}{'cells':>7}{'per cell (s)':>15}{'total (s)':>12}   (extrapolated from {args.steps} steps)")
    for r in rows:
        print(f"{r['part']:<12}{r['cells']:>7}{r['per_cell_s']:>15.1f}{r['total_s']:>12.0f}")
    print(f"{'all':<12}{sum(r['cells'] for r in rows):>7}{'':>15}{sum(r['total_s'] for r in rows):>12.0f}")
    print(json.dumps({"rows": rows, "steps_timed": args.steps, "cpus": os.cpu_count(),
                      "load_avg": os.getloadavg()}))


if __name__ == "__main__":
    main()
