"""The fused policy's Q/K projection: the GEMM (``--precision auto``) against the table
(``--precision table``), side by side in one process, and their agreement with the exact fp32 torch
network (docs/benchmarks.md).

    python benchmarks/bench_table.py [--rounds 3]

Per round and path: decisions/s of the policy alone on one 6,000-robot batch of rollout observations
(``rl.benchmark.decision_rate``), then robot-steps/s of ``simulate`` on the inference workload (100 x
60 robots, case 3, timer 0 s, 10 steps) and the policy's share of it. The rounds alternate the paths
so that both see the same load. Then, on the 60,000 observations recorded in simulate, the share of
greedy actions equal to the exact fp32 torch network's, the exact network's Q-gap between its two
best modes wherever they differ (near-ties if small against the gaps' 5% quantile), and the largest
Q-value difference.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

import swarmwall  # noqa: F401  (the package's thread policy before torch is imported)
from swarmwall.rl.benchmark import decision_rate, simulate_rate
from swarmwall.rl.policy import load_policy

PATHS = ("auto", "table")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    pols = {p: load_policy(None, p) for p in (*PATHS, "fp32")}
    _, rec = simulate_rate(pols["auto"], 10, keep=10)
    tok, mask = rec.observations()
    batch = slice(-6000, None)
    out = {"auto_is": pols["auto"].precision, "rounds": {p: [] for p in PATHS}}
    for _ in range(args.rounds):
        for p in PATHS:
            sim, _ = simulate_rate(pols[p], 10)
            out["rounds"][p].append({"decisions_per_s": round(decision_rate(pols[p], tok[batch], mask[batch])),
                                     "robot_steps_per_s": round(sim["robot_steps_per_s"]),
                                     "policy_share": round(sim["policy_share"], 2)})
    q_exact = pols["fp32"].q_values(tok, mask)
    top2 = np.sort(q_exact, axis=1)[:, -2:]
    gap = top2[:, 1] - top2[:, 0]  # the exact network's margin between its two best modes
    out["observations"] = len(tok)
    out["gap_quantile_5pct"] = float(np.quantile(gap, 0.05))
    for p in PATHS:
        q = pols[p].q_values(tok, mask)
        differ = q.argmax(axis=1) != q_exact.argmax(axis=1)
        out[p] = {"agreement_with_fp32_torch": float(1.0 - differ.mean()), "gaps_where_they_differ":
                  [float(g) for g in gap[differ]], "max_abs_q_difference": float(np.abs(q - q_exact).max())}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
