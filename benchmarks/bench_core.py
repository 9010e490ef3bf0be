"""Simulator throughput: ``python benchmarks/bench_core.py [repeats]`` (``swarmwall bench``'s figures,
plus the plain-Python reference loop).

Prints agent-steps per second of the SM controller on case 3 (100 replications x 60 robots,
metrics every step, after JIT warm-up; median of repeats) for each way of stepping
(``swarmwall.benchmark.PATHS``), the per-step cost of one replication for growing N (the arena
grown to keep the density), then the same model stepped by the per-robot Python loop of
``python_loop.py`` against the multi-step kernel on the same replications, in the same run.
"""

import json
import sys

import python_loop

from swarmwall.benchmark import run_benchmarks

if __name__ == "__main__":
    res = run_benchmarks(repeats=int(sys.argv[1]) if len(sys.argv) > 1 else 5, echo=print)
    loop = python_loop.compare()
    print(f"plain Python loop: {loop['python_loop_agent_steps_per_s']:,.0f} agent-steps/s, multi-step kernel "
          f"{loop['numba_agent_steps_per_s']:,.0f} on the same {loop['reps']} x 60 robots: {loop['speedup']:.0f}x")
    print(json.dumps(res | {"python_loop": loop}))
