"""The fused policy's GEMM paths with the Q/K projection and attention done per block of
``fused.BLOCK_ROBOTS`` robots (the default) against one GEMM over the whole batch, side by side in
one process (docs/benchmarks.md).

    python benchmarks/bench_fused_blocks.py [--rounds 3]

Per round and way: decisions/s of the policy alone on one 6,000-robot batch of rollout observations
(``rl.benchmark.decision_rate``), then robot-steps/s of ``simulate`` on the inference workload (100 x
60 robots, case 3, timer 0 s, 10 steps). The rounds alternate the two ways so that both see the same
load. Both give the same Q-values bit for bit (tests/test_rl_fused.py); that is checked here too.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

import swarmwall  # noqa: F401  (the package's thread policy before torch is imported)
from swarmwall.rl import fused
from swarmwall.rl.benchmark import decision_rate, simulate_rate
from swarmwall.rl.policy import load_policy

WAYS = {"blocks": fused.BLOCK_ROBOTS, "one_gemm": 10**9}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--precision", default="auto", help="auto, fp32 or bf16 (the GEMM paths)")
    args = ap.parse_args()
    pol = load_policy(None, args.precision)
    _, rec = simulate_rate(pol, 10, keep=10)
    tok, mask = rec.observations()
    batch = slice(-6000, None)
    out = {"precision": pol.precision, "block_robots": fused.BLOCK_ROBOTS, "rounds": {w: [] for w in WAYS}}
    values = {}
    for _ in range(args.rounds):
        for way, rows in WAYS.items():
            fused.BLOCK_ROBOTS = rows
            sim, _ = simulate_rate(pol, 10)
            out["rounds"][way].append({"decisions_per_s": round(decision_rate(pol, tok[batch], mask[batch])),
                                       "robot_steps_per_s": round(sim["robot_steps_per_s"]),
                                       "policy_share": round(sim["policy_share"], 2)})
            values[way] = pol.q_values(tok, mask)
    out["identical_q_values"] = bool(np.array_equal(values["blocks"], values["one_gemm"]))
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
