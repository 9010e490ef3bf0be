"""The controllers without a policy on the RL study's evaluation replications (docs/rl-study.md).

    python benchmarks/baselines_study.py --out docs/results/rl-study/baselines.json

Every controller of the registry that needs no policy (SM, CRW, the differential potentials, the
minimal segregation) runs the study's EVALUATION protocol (cases 1-5, timer 3 s, world seed 0,
replications 0-19) and is scored exactly as the RL seeds are (``seed_eval.rollout_scores``,
``mixing_reduction`` = 1 - mixing_early / the SM's), at the study's 1,000 steps and at 3,000. This
is a reference for the case-3 claim: what a controller built to unmix (the potentials attract
nestmates) reaches within the first 300 steps, with the same robots, speed and sensing.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from rl_study import CASES, EVALUATION, ROOT  # noqa: E402

from swarmwall.config import load_config  # noqa: E402
from swarmwall.controllers import CONTROLLERS  # noqa: E402
from swarmwall.experiments.seed_eval import EARLY_STEPS, rollout_scores  # noqa: E402
from swarmwall.io import write_json  # noqa: E402
from swarmwall.simulation import Session  # noqa: E402

HORIZONS = (EVALUATION["steps"], 3000)


def scores(steps: int) -> dict:
    """controller -> case -> scores, with ``mixing_reduction`` against the SM of the same case."""
    cfg = load_config(ROOT / "configs" / "paper.toml").replace(**{
        "run.seed": EVALUATION["world_seed"], "run.steps": steps, "controller.timer_s": EVALUATION["timer_s"]})
    reps = np.arange(EVALUATION["rep_start"], EVALUATION["rep_start"] + EVALUATION["reps"])
    out = {}
    for name, spec in CONTROLLERS.items():
        if spec.needs_policy:
            continue
        out[name] = {}
        for case in CASES:
            c = cfg.replace(**{"run.case": case, "controller.name": name})
            out[name][case] = rollout_scores(c, Session(c, reps, extra=False).run())
            print(f"{steps} steps, {name}, case {case}: {out[name][case]}", flush=True)
    for per_case in out.values():
        for case, sc in per_case.items():
            base = out["sm"][case]["mixing_early"]
            sc["mixing_reduction"] = float(1.0 - sc["mixing_early"] / base)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="JSON file to write")
    args = ap.parse_args()
    result = {"protocol": {**EVALUATION, "cases": list(CASES), "early_steps": EARLY_STEPS, "horizons": list(HORIZONS)},
              "scores": {str(h): scores(h) for h in HORIZONS}}
    write_json(args.out, result)
    print(table(json.loads(args.out.read_text())))


def table(result: dict) -> str:
    """The markdown table of docs/rl-study.md from the written JSON: per controller and horizon, case 3's
    mixing (its reduction against the SM over steps 1-300, its mean then and over all steps), the mean
    coverage and mixing over the five cases, and case 1's settling time."""
    rows = ["| controller | steps | case-3 mixing reduction, steps 1-300 | case-3 mixing, steps 1-300 | "
            "case-3 mixing, all steps | coverage, 5 cases | mixing, 5 cases | case-1 settling (steps) |",
            "|---|---|---|---|---|---|---|---|"]
    for h, per in result["scores"].items():
        for name in sorted(per, key=lambda n: (n != "sm", n)):
            cases = per[name]
            c3, c1 = cases["3"], cases["1"]
            mean = {k: 100 * np.mean([sc[k] for sc in cases.values()]) for k in ("coverage", "mixing")}
            case3 = (f"{100 * c3[k]:.1f}%" for k in ("mixing_reduction", "mixing_early", "mixing"))
            cells = [name, f"{int(h):,}", *case3,
                     f"{mean['coverage']:.1f}%", f"{mean['mixing']:.1f}%", f"{c1['settling']:.0f}"]
            rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


if __name__ == "__main__":
    main()
