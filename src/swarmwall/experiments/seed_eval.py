"""Multi-seed evaluation: every seed's policy of a ``train --seeds`` directory against the SM on the
same evaluation replications, with across-seed aggregates (``experiments.aggregate``).

The replications are fixed by the caller and recorded: layout cases, walling timer, world seed
(``run.seed``), replication ids ``rep_start .. rep_start + reps - 1`` and steps; every seed and the
SM run on exactly these. Per seed and case (means over the replications; fractions):

- ``coverage``: mean of (coverage A + coverage B) / 2 over steps 1..T;
- ``mixing``: mean mixing ratio over steps 1..T;
- ``mixing_early``: mean mixing ratio over steps 1..min(300, T);
- ``settling``: the later of the settling times (steps) of the replication-mean coverage A and
  coverage B curves (MODEL.md's settling time; the swarms are settled when both are);
- ``share_<state>`` and ``share_early_<state>``: the mean fraction of the robots in each state (for
  the RL controllers: each mode) over steps 1..T and over steps 1..min(300, T) (the mode usage).

The RL side runs the controller ``rl.controller`` (the paper's four modes, or ``rl_seek``'s five).

Across seeds: ``settling`` of case 1, ``mixing_reduction`` of case 3 = 1 - RL mixing_early / SM
mixing_early (the paper's "40-50% lower within the first 300 steps"), and ``coverage`` and
``mixing`` over all cases, each as the IQM over seeds x cases with a stratified (by case) bootstrap
95% CI, and the probability that RL improves on the SM (the SM is one deterministic run on the same
replications, so it is a single "run" per case: the probability is the share of seeds that beat
it, averaged over cases).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from swarmwall.config import MAX_REPS, Config
from swarmwall.errors import ConfigError
from swarmwall.experiments.aggregate import summarize

EARLY_STEPS = 300
# aggregate name -> (per-case score, cases it uses (None: all), higher is better)
AGGREGATES = {
    "settling_case1": ("settling", (1,), False),
    "mixing_reduction_case3": ("mixing_reduction", (3,), True),
    "mixing_early_case3": ("mixing_early", (3,), False),
    "coverage": ("coverage", None, True),
    "mixing": ("mixing", None, False),
}


def rollout_scores(cfg: Config, roll) -> dict[str, float]:
    """The per-case scores of one rollout (see the module docstring)."""
    from swarmwall.controllers import get_controller
    from swarmwall.metrics.settling import settling_time

    a, b, mix = roll.metric("coverage_a"), roll.metric("coverage_b"), roll.metric("mixing")
    t = mix.shape[1] - 1
    m = cfg.metrics
    settle = max(settling_time(a.mean(axis=0), m.settle_tol, m.settle_tail),
                 settling_time(b.mean(axis=0), m.settle_tol, m.settle_tail))
    out = {"coverage": float(((a[:, 1:] + b[:, 1:]) / 2).mean()), "mixing": float(mix[:, 1:].mean()),
           "mixing_early": float(mix[:, 1:min(EARLY_STEPS, t) + 1].mean()), "settling": float(settle)}
    names = set(getattr(roll, "names", ()))
    for state in get_controller(cfg.controller.name).states:  # the robots in each state: the mode usage
        if f"n_{state}" in names:  # (not the extra metrics n_clusters, n_contacts)
            share = roll.metric(f"n_{state}") / cfg.n_robots
            out[f"share_{state}"] = float(share[:, 1:].mean())
            out[f"share_early_{state}"] = float(share[:, 1:min(EARLY_STEPS, t) + 1].mean())
    return out


def protocol(cfg: Config, cases: tuple[int, ...], rep_ids: np.ndarray) -> dict:
    return {"cases": list(cases), "timer_s": cfg.controller.timer_s, "world_seed": cfg.run.seed,
            "rep_ids": [int(r) for r in rep_ids], "steps": cfg.run.steps, "early_steps": EARLY_STEPS,
            "precision": cfg.controller.precision}


def evaluate_seeds(cfg: Config, policies: dict[int, Path], cases: tuple[int, ...], rep_ids: np.ndarray,
                   progress: Callable[[str], None] = lambda s: None, n_boot: int = 2000) -> dict:
    """Per-seed scores and across-seed aggregates of the policies ``policies`` (seed -> run dir or
    policy file) on the replications ``rep_ids`` of ``cases`` (config: timer, world seed, steps,
    precision). Returns {"protocol", "sm": case -> scores, "seeds": seed -> case -> scores,
    "training_steps": seed -> steps its policy was trained, "aggregates": name -> summary}."""
    from swarmwall import budget, runtime
    from swarmwall.rl.policy import load_network, make_policy
    from swarmwall.simulation import Session

    rep_ids = np.asarray(rep_ids, np.int64)
    if rep_ids.ndim != 1 or not rep_ids.size or rep_ids.min() < 0 or rep_ids.max() >= MAX_REPS:
        raise ConfigError(f"replication ids must be a non-empty list in 0 .. {MAX_REPS - 1:,}")
    sm, per_seed = {}, {s: {} for s in policies}
    nets = {s: load_network(p) for s, p in policies.items()}
    robots = len(rep_ids) * cfg.n_robots  # one policy pass over every robot of the replications
    budget.check("this evaluation's policies", max(
        (budget.network_bytes(net.hidden, net.heads, cfg.sensing.k, robots, False) for net, _ in nets.values()),
        default=0.0))
    loaded = {s: make_policy(net, cfg.controller.precision) for s, (net, _) in nets.items()}
    for case in cases:
        c = cfg.replace(**{"run.case": case, "controller.name": "sm"})
        sm[case] = rollout_scores(c, Session(c, rep_ids, extra=False).run())
        progress(f"case {case}: SM")
        for s, pol in loaded.items():
            c = cfg.replace(**{"run.case": case, "controller.name": cfg.rl.controller})
            with runtime.torch_threads(1):
                per_seed[s][case] = rollout_scores(c, Session(c, rep_ids, pol, extra=False).run())
            progress(f"case {case}: RL seed {s}")
    for s in per_seed:
        for case in cases:
            sc = per_seed[s][case]
            base = sm[case]["mixing_early"]
            sc["mixing_reduction"] = float(1.0 - sc["mixing_early"] / base) if base > 0 else float("nan")
    pol = next(iter(loaded.values()), None)
    backend = {"precision_used": getattr(pol, "precision", None), "backend": getattr(pol, "backend", None)}
    return {"protocol": {**protocol(cfg, cases, rep_ids), **backend}, "sm": sm, "seeds": per_seed,
            "training_steps": {s: meta.get("steps") for s, (_, meta) in nets.items()},
            "aggregates": aggregates(sm, per_seed, cases, n_boot, cfg.run.seed)}


def aggregates(sm: dict, per_seed: dict, cases: tuple[int, ...], n_boot: int, seed: int) -> dict:
    """Across-seed summaries (``aggregate.summarize``) of AGGREGATES whose cases were evaluated."""
    seeds = sorted(per_seed)
    out = {}
    for name, (score, which, higher) in AGGREGATES.items():
        cols = [c for c in (which or cases) if c in cases]
        if not cols or not seeds:
            continue
        x = np.array([[per_seed[s][c][score] for c in cols] for s in seeds])
        if not np.isfinite(x).all():
            continue
        baseline = None if score == "mixing_reduction" else np.array([[sm[c][score] for c in cols]])
        summ = summarize(x, baseline, higher_is_better=higher, reps=n_boot, seed=seed)
        if score == "mixing_reduction":  # improving on the SM = a reduction above 0
            summ["probability_of_improvement"] = float(((x > 0) + 0.5 * (x == 0)).mean())
        else:
            summ["sm"] = float(baseline.mean())
        out[name] = {**summ, "cases": cols, "higher_is_better": higher}
    return out


def score_rows(result: dict) -> list[dict]:
    """Long-format rows (controller, seed, case, score, value) of a result of ``evaluate_seeds``."""
    rows = [{"controller": "sm", "seed": "", "case": c, "score": k, "value": v}
            for c, d in result["sm"].items() for k, v in d.items()]
    rows += [{"controller": "rl", "seed": s, "case": c, "score": k, "value": v}
             for s, by_case in result["seeds"].items() for c, d in by_case.items() for k, v in d.items()]
    return rows
