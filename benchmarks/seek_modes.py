"""The tables of docs/seek-modes.md from the stored evaluations (``swarmwall evaluate --policy DIR --out``).

Usage: python benchmarks/seek_modes.py docs/results/seek
reads DIR/eval-{rl,rl_seek}-{default,calibrated}/evaluate_seeds.json and prints, per world: the
across-seed table (IQM [95% CI]) of the control (rl) and the variant (rl_seek) beside the SM, the
per-seed scores, the mode usage, and the verdict rule's comparison (docs/seek-modes.md).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ARMS = (("rl", "four modes (control)"), ("rl_seek", "five modes (variant)"))
WORLDS = (("default", "today's world"), ("calibrated", "the calibrated world"))
AGG = (("settling_case1", "case-1 settling (steps)", 1.0, 0),
       ("mixing_reduction_case3", "case-3 mixing reduction, steps 1-300 (%)", 100.0, 1),
       ("coverage", "coverage, 5 cases (%)", 100.0, 1), ("mixing", "mixing, 5 cases (%)", 100.0, 1))
MODES = ("avoid_nestmate", "avoid_non_nestmate", "standstill", "random_walk", "seek_nestmate")


def load(root: Path, arm: str, world: str) -> dict:
    return json.loads((root / f"eval-{arm}-{world}" / "evaluate_seeds.json").read_text())


def ci(a: dict, scale: float, nd: int) -> str:
    lo, hi = a["iqm_ci"]
    return f"{a['iqm'] * scale:.{nd}f} [{lo * scale:.{nd}f}, {hi * scale:.{nd}f}]"


def world_tables(root: Path, world: str, title: str) -> list[str]:
    res = {arm: load(root, arm, world) for arm, _ in ARMS}
    out = [f"### {title}", ""]
    steps = sorted({v for r in res.values() for v in r["training_steps"].values()})
    p = res["rl"]["protocol"]
    out.append(f"Evaluation: cases {p['cases']}, timer {p['timer_s']:g} s, world seed {p['world_seed']}, replications "
               f"{p['rep_ids'][0]}-{p['rep_ids'][-1]}, {p['steps']} steps, precision {p['precision_used']}; "
               f"policies trained {', '.join(f'{s:,}' for s in steps)} steps.")
    head = " | ".join(label for _, label, _, _ in AGG)
    out += ["", f"| | seeds | {head} | P(better than SM): settling / reduction |",
            "|---|---|" + "---|" * len(AGG) + "---|"]
    sm = res["rl"]["aggregates"]
    out.append("| SM | - | " + " | ".join(
        "0" if name == "mixing_reduction_case3" else f"{sm[name]['sm'] * scale:.{nd}f}" for name, _, scale, nd in AGG)
        + " | - |")
    for arm, label in ARMS:
        a = res[arm]["aggregates"]
        cells = " | ".join(ci(a[name], scale, nd) for name, _, scale, nd in AGG)
        out.append(f"| {label} | {len(res[arm]['seeds'])} | {cells}"
                   + f" | {a['settling_case1']['probability_of_improvement']:.2f} / "
                   f"{a['mixing_reduction_case3']['probability_of_improvement']:.2f} |")
    out += ["", "Per seed (case-1 coverage beside its settling: settling early at a low coverage is freezing):", "",
            "| arm | seed | case-1 settling | case-1 coverage % | case-3 reduction % | coverage, 5 cases % "
            "| mixing, 5 cases % |",
            "|---|---|---|---|---|---|---|"]
    smc = res["rl"]["sm"]
    out.append(f"| SM | - | {smc['1']['settling']:.0f} | {100 * smc['1']['coverage']:.1f} | 0 | "
               f"{100 * sum(smc[c]['coverage'] for c in smc) / len(smc):.1f} | "
               f"{100 * sum(smc[c]['mixing'] for c in smc) / len(smc):.1f} |")
    for arm, _ in ARMS:
        for s, by in sorted(res[arm]["seeds"].items(), key=lambda kv: int(kv[0])):
            out.append(f"| {arm} | {s} | {by['1']['settling']:.0f} | {100 * by['1']['coverage']:.1f} | "
                       f"{100 * by['3']['mixing_reduction']:.1f} | "
                       f"{100 * sum(by[c]['coverage'] for c in by) / len(by):.1f} | "
                       f"{100 * sum(by[c]['mixing'] for c in by) / len(by):.1f} |")
    out += ["", "Mode usage: share of the robots in each mode (%), case 3 over steps 1-300 / all five cases over "
            "steps 1-1,000:", "", "| arm | seed | " + " | ".join(MODES) + " |", "|---|---|" + "---|" * len(MODES)]
    for arm, _ in ARMS:
        for s, by in sorted(res[arm]["seeds"].items(), key=lambda kv: int(kv[0])):
            cells = []
            for m in MODES:
                if f"share_{m}" not in by["3"]:
                    cells.append("-")
                    continue
                allc = sum(by[c][f"share_{m}"] for c in by) / len(by)
                cells.append(f"{100 * by['3'][f'share_early_{m}']:.1f} / {100 * allc:.1f}")
            out.append(f"| {arm} | {s} | " + " | ".join(cells) + " |")
    # the verdict rule's comparison (docs/seek-modes.md, "Verdict rule")
    red = {arm: res[arm]["aggregates"]["mixing_reduction_case3"]["iqm"] for arm, _ in ARMS}
    seeds = sorted(set(res["rl"]["seeds"]) & set(res["rl_seek"]["seeds"]), key=int)
    beats = sum(res["rl_seek"]["seeds"][s]["3"]["mixing_reduction"] > res["rl"]["seeds"][s]["3"]["mixing_reduction"]
                for s in seeds)
    diff = 100 * (red["rl_seek"] - red["rl"])
    verdict = ("helps" if diff > 2 and beats >= 2 else "hurts" if diff < -2 and beats <= len(seeds) - 2
               else "no difference claimed")
    claim2 = red["rl_seek"] >= 0.4 and res["rl_seek"]["aggregates"]["mixing_reduction_case3"]["iqm_ci"][0] > 0
    out += ["", f"Verdict rule: variant minus control IQM case-3 reduction {diff:+.1f} points; the variant beats its "
            f"control seed in {beats} of {len(seeds)} seeds: **{verdict}**. Claim 2 (IQM >= 40%, CI above 0): "
            f"{'holds' if claim2 else 'does not hold'} for the variant.", ""]
    return out


def main(argv: list[str]) -> None:
    root = Path(argv[0] if argv else "docs/results/seek")
    lines = []
    for world, title in WORLDS:
        if all((root / f"eval-{arm}-{world}" / "evaluate_seeds.json").is_file() for arm, _ in ARMS):
            lines += world_tables(root, world, title)
    print("\n".join(lines))


if __name__ == "__main__":
    main(sys.argv[1:])
