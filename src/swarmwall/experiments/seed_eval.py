"""Evaluation of a multi-seed training directory (``swarmwall evaluate --policy DIR``).

Every seed's policy (DIR/seed-N, see ``rl.seeds``) runs on the same evaluation replications
0..R-1 of ``cfg.run.seed`` in every case, the SM once per case on the same replications. A
seed's score in a case is a metric's mean over steps 1..T and the replications; the across-seed
aggregates (``experiments.aggregate``) treat seeds as runs and cases as tasks (strata).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from swarmwall.config import Config
from swarmwall.experiments.aggregate import summarize
from swarmwall.simulation import run

# metric name -> (how a score is read off a rollout, higher is better)
SCORES: dict[str, tuple[Callable, bool]] = {
    "mixing": (lambda roll: float(roll.metric("mixing")[:, 1:].mean()), False),
    "coverage": (lambda roll: float(0.5 * (roll.metric("coverage_a") + roll.metric("coverage_b"))[:, 1:].mean()),
                 True),
}


def evaluate_seeds(cfg: Config, directory: Path, cases: list[int], reps_boot: int = 2000,
                   progress: Callable[[str], None] = lambda s: None) -> dict:
    """Per-seed scores and aggregates. Returns {"seeds", "cases", "sm": {metric: [per case]},
    "rl": {metric: [[per case] per seed]}, "aggregate": {metric: summarize(...)}} with scores as
    fractions in [0, 1]."""
    from swarmwall.rl.policy import load_policy
    from swarmwall.rl.seeds import seed_runs

    runs = seed_runs(directory)
    rl = {m: np.empty((len(runs), len(cases))) for m in SCORES}
    sm = {m: np.empty(len(cases)) for m in SCORES}
    precision = None
    for j, case in enumerate(cases):
        c = cfg.replace(**{"run.case": case, "controller.name": "sm"})
        roll = run(c)
        for m, (score, _) in SCORES.items():
            sm[m][j] = score(roll)
        progress(f"SM case {case}")
    for i, (seed, d) in enumerate(runs.items()):
        pol = load_policy(d, precision=cfg.controller.precision)
        precision = pol.precision, pol.backend
        for j, case in enumerate(cases):
            roll = run(cfg.replace(**{"run.case": case, "controller.name": "rl"}), policy=pol)
            for m, (score, _) in SCORES.items():
                rl[m][i, j] = score(roll)
            progress(f"seed {seed} case {case}")
    agg = {m: summarize(rl[m], sm[m][None, :], higher_is_better=hib, reps=reps_boot, seed=cfg.run.seed)
           for m, (_, hib) in SCORES.items()}
    return {"seeds": list(runs), "cases": list(cases), "reps": cfg.run.reps, "steps": cfg.run.steps,
            "eval_seed": cfg.run.seed, "precision": precision[0] if precision else None,
            "backend": precision[1] if precision else None,
            "sm": {m: v.tolist() for m, v in sm.items()}, "rl": {m: v.tolist() for m, v in rl.items()},
            "aggregate": agg}
