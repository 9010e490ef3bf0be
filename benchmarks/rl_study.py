"""The RL seed and reward study (docs/rl-study.md): train, validate, select, evaluate, report.

    python benchmarks/rl_study.py --out results/rl_study               # the whole study (hours)
    python benchmarks/rl_study.py --out results/rl_smoke --smoke       # the same pipeline, tiny

Resumable: every phase keeps its outputs under --out and a rerun of the same command skips what is
done (training through ``train --seeds``' resume, evaluations by their stored JSON, the selection
by selection.json, which is written once, from validation results only, before any evaluation on
the evaluation replications runs). ``--phase`` stops after a phase. ``--doc`` (default
docs/rl-study.md) gets its result sections rewritten between the ``study:`` markers; nothing else
in it is touched.

Phases:
1. train: every variant's seeds to its budget (the paper config first to BUDGET_SHORT, its
   policies copied to ``model-150k``, then extended to its full budget; an extended run equals an
   uninterrupted one, since nothing in a run depends on its planned length).
2. validate: every variant at the common budget BUDGET_SHORT on the VALIDATION replications.
3. select: SELECTION_RULE (below) on the validation results only.
4. evaluate: every variant (and the paper config at its full budget) on the EVALUATION replications.
5. report: figures per variant (seed FIGURE_SEED's policy) and the tables of docs/rl-study.md.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
from pathlib import Path

from swarmwall.config import Config, load_config
from swarmwall.experiments.seed_eval import evaluate_seeds
from swarmwall.experiments.seed_runs import parse_seeds, seed_config, seed_dir, seed_dirs, train_many
from swarmwall.io import write_json, write_text

ROOT = Path(__file__).resolve().parents[1]
BUDGET_SHORT = 150_000  # every variant's budget, and the paper config's at selection
BUDGET_FULL = 500_000  # the paper config's full run
# name -> (config overrides, seeds, steps). "model" is MODEL.md's reward (the paper config).
VARIANTS = {
    "model": ([], "0-4", BUDGET_FULL),
    "individual": (['rl.reward.kind="individual"'], "0-2", BUDGET_SHORT),
    "mixing_first": (['rl.reward.kind="mixing_first"'], "0-2", BUDGET_SHORT),
    "graded": (['rl.reward.kind="graded"'], "0-2", BUDGET_SHORT),
}
# Replications: the same world seed, disjoint replication ids; training worlds use ids >= 2^40.
# (20 and 50 replications until 2026-12-17: cut to 10 and 20 to fit the machine's time, before any
# validation or evaluation had run; docs/rl-study.md)
VALIDATION = {"world_seed": 1, "rep_start": 1000, "reps": 10, "steps": 1000, "timer_s": 3.0}
EVALUATION = {"world_seed": 0, "rep_start": 0, "reps": 20, "steps": 1000, "timer_s": 3.0}
CASES = (1, 2, 3, 4, 5)
PRECISION = "fp32"  # the exact torch path: evaluations reproduce on any CPU with the same BLAS order
COVERAGE_SLACK = 0.05  # a variant may cost at most 5 points of mean coverage against the SM
FIGURE_SEED = 0
SUMMARY = ROOT / "src" / "swarmwall" / "policies" / "seed_study.json"  # read by the reproduce report
SELECTION_RULE = (
    "Among the four rewards at the common budget of 150,000 steps (the paper config's seeds 0-4 at "
    "150,000 steps, each variant's seeds 0-2), on the VALIDATION replications: keep the variants whose "
    "IQM mean coverage over the five cases is at least the SM's minus 5 points; among them pick the "
    "highest IQM case-3 mixing reduction against the SM over steps 1-300; a difference below 0.5 points "
    "is a tie, broken by the lower IQM case-1 settling time, then by the name. If no variant keeps its "
    "coverage, pick the highest mixing reduction among all and say so.")

SMOKE = {  # the same pipeline on a tiny world, a few hundred steps: minutes, not hours
    "sets": ["world.robots_a=6", "world.robots_b=6", "rl.episode_steps=100", "rl.buffer_size=2000",
             "rl.learning_starts=100", "rl.batch_size=16", "rl.hidden=16", "rl.target_every=50",
             "rl.eps_steps=200", "rl.eval_every=1000000", "rl.eval_reps=1", "rl.eval_steps=20",
             "rl.checkpoint_every=1000000"],
    "variants": {"model": ([], "0-1", 300), "individual": (['rl.reward.kind="individual"'], "0-1", 200)},
    "short": 200,
    "validation": {**VALIDATION, "reps": 2, "steps": 60},
    "evaluation": {**EVALUATION, "reps": 2, "steps": 60},
    "figure": {"reps": 1, "steps": 40},
}


def study_plan(smoke: bool) -> dict:
    if smoke:
        return {"sets": SMOKE["sets"], "variants": SMOKE["variants"], "short": SMOKE["short"],
                "validation": SMOKE["validation"], "evaluation": SMOKE["evaluation"], "figure": SMOKE["figure"]}
    return {"sets": [], "variants": VARIANTS, "short": BUDGET_SHORT, "validation": VALIDATION,
            "evaluation": EVALUATION, "figure": {"reps": 8, "steps": 1000}}


def variant_config(plan: dict, name: str, steps: int) -> Config:
    sets, _, _ = plan["variants"][name]
    return load_config(ROOT / "configs" / "paper.toml", [*plan["sets"], *sets, f"rl.total_steps={steps}"])


def short_name(plan: dict, name: str) -> str:
    """The directory of a variant at the common budget: the variant's own, or a copy of the paper
    config's policies at that budget when its full run is longer."""
    return name if plan["variants"][name][2] == plan["short"] else f"{name}-{plan['short'] / 1000:g}k"


def variant_steps(plan: dict, name: str) -> int:
    """Training steps behind a result directory name: a variant's own budget, or the common one
    for a ``NAME-150k`` copy."""
    return plan["variants"][name][2] if name in plan["variants"] else plan["short"]


# --- 1. train ---------------------------------------------------------------------------------------

def phase_train(plan: dict, out: Path, executor: str, jobs: int | None, extend: bool) -> None:
    """Every run to the common budget (``extend=False``; the policies of runs with a longer budget
    are then copied aside), or those runs extended to their own budget (``extend=True``)."""
    if not extend:
        short = [(seed_config(variant_config(plan, name, plan["short"]), s), seed_dir(out / "train" / name, s))
                 for name, s in _names(plan) if not _snapshot_done(plan, out, name, s)]
        _train(short, executor, jobs)
    longer = [(name, s) for name, s in _names(plan) if plan["variants"][name][2] != plan["short"]]
    for name, s in longer:
        snap = seed_dir(out / "train" / short_name(plan, name), s)
        if not (snap / "policy.pt").is_file():
            snap.mkdir(parents=True, exist_ok=True)
            for f in ("manifest.json", "policy.pt"):  # policy last: its presence marks a complete copy
                shutil.copy2(seed_dir(out / "train" / name, s) / f, snap / f)
    if extend:
        _train([(seed_config(variant_config(plan, name, plan["variants"][name][2]), s),
                 seed_dir(out / "train" / name, s)) for name, s in longer], executor, jobs)


def _names(plan: dict) -> list[tuple[str, int]]:
    return [(name, s) for name, (_, seeds, _) in plan["variants"].items() for s in parse_seeds(seeds)]


def _snapshot_done(plan: dict, out: Path, name: str, seed: int) -> bool:
    """Whether a longer run's policy at the common budget is already copied aside (its run then
    continues past the common budget and must not be trained back to it)."""
    return short_name(plan, name) != name and (seed_dir(out / "train" / short_name(plan, name), seed)
                                                / "policy.pt").is_file()


def _train(runs: list[tuple[Config, Path]], executor: str, jobs: int | None) -> None:
    if not runs:
        return
    print(f"train {len(runs)} runs: " + ", ".join(f"{d.parent.name}/{d.name} to {c.rl.total_steps}" for c, d in runs),
          flush=True)
    res = train_many(runs, executor, jobs, on_done=lambda s: print(
        f"  {s['dir']}: {s['status']} -> step {s['steps']} ({s['wall_time_s']:.0f} s)", flush=True))
    if not all(r["finished"] for r in res):
        sys.exit("training stopped before the end; rerun the same command to continue")


# --- 2-4. validate, select, evaluate -----------------------------------------------------------------

def evaluation_config(plan: dict, reps: dict) -> Config:
    return load_config(ROOT / "configs" / "paper.toml", [
        *plan["sets"], f"run.seed={reps['world_seed']}", f"run.reps={reps['reps']}", f"run.steps={reps['steps']}",
        f"controller.timer_s={reps['timer_s']}", f'controller.precision="{PRECISION}"'])


def phase_evaluate(plan: dict, out: Path, which: str, dirs: list[str]) -> dict[str, dict]:
    """Results of ``dirs`` (train/NAME directories) on the ``which`` replications, computed once
    and kept in out/WHICH/NAME.json."""
    import numpy as np

    reps = plan[which]
    cfg = evaluation_config(plan, reps)
    rep_ids = np.arange(reps["rep_start"], reps["rep_start"] + reps["reps"])
    results = {}
    for name in dirs:
        path = out / which / f"{name}.json"
        if path.is_file():
            results[name] = json.loads(path.read_text())
            continue
        print(f"{which}: {name}", flush=True)
        path.parent.mkdir(parents=True, exist_ok=True)
        res = evaluate_seeds(cfg, seed_dirs(out / "train" / name), CASES, rep_ids)
        write_json(path, res)
        results[name] = json.loads(path.read_text())  # the stored form (string keys), as a rerun reads it
    return results


def select(validation: dict[str, dict]) -> dict:
    """SELECTION_RULE on validation results (name -> evaluate_seeds result)."""
    agg = {n: r["aggregates"] for n, r in validation.items()}
    keep = [n for n, a in agg.items() if a["coverage"]["iqm"] >= a["coverage"]["sm"] - COVERAGE_SLACK]
    pool = keep or list(agg)
    best = max(a["mixing_reduction_case3"]["iqm"] for n, a in agg.items() if n in pool)
    tied = [n for n in pool if agg[n]["mixing_reduction_case3"]["iqm"] >= best - 0.005]
    chosen = sorted(tied, key=lambda n: (agg[n]["settling_case1"]["iqm"], n))[0]
    return {"rule": SELECTION_RULE, "chosen": chosen, "coverage_kept": keep, "tied": tied,
            "note": "" if keep else "no variant kept its coverage; chosen by mixing reduction alone"}


# --- 5. report ---------------------------------------------------------------------------------------

def phase_figures(plan: dict, out: Path, dirs: list[str]) -> dict[str, Path]:
    from swarmwall.rl.analysis import behaviour_figure
    from swarmwall.rl.policy import load_policy

    cfg = evaluation_config(plan, plan["evaluation"])
    paths = {}
    for name in dirs:
        path = out / "figures" / f"rl_vs_sm_{name}.png"
        if not path.is_file():
            path.parent.mkdir(parents=True, exist_ok=True)
            pol = load_policy(seed_dir(out / "train" / name, FIGURE_SEED), PRECISION)
            behaviour_figure(cfg, pol, path, reps=plan["figure"]["reps"], steps=plan["figure"]["steps"])
        paths[name] = path
    return paths


def _ci(a: dict, scale: float, nd: int) -> str:
    lo, hi = a["iqm_ci"]
    return f"{a['iqm'] * scale:.{nd}f} [{lo * scale:.{nd}f}, {hi * scale:.{nd}f}]"


COLUMNS = (("settling_case1", "case-1 settling (steps)", 1.0, 0), ("mixing_reduction_case3",
           "case-3 mixing reduction, steps 1-300 (%)", 100.0, 1), ("coverage", "coverage, 5 cases (%)", 100.0, 1),
           ("mixing", "mixing, 5 cases (%)", 100.0, 1))


def aggregate_table(results: dict[str, dict], plan: dict) -> str:
    head = "| variant | seeds | steps | " + " | ".join(f"{label} IQM [95% CI]" for _, label, _, _ in COLUMNS)
    head += " | P(RL better): settling / reduction / coverage / mixing |"
    lines = [head, "|" + "---|" * (4 + len(COLUMNS))]
    sm = next(iter(results.values()))["aggregates"]
    lines.append("| SM | - | - | " + " | ".join(
        "0" if key == "mixing_reduction_case3" else f"{sm[key]['sm'] * s:.{nd}f}" for key, _, s, nd in COLUMNS)
        + " | - |")
    for name, res in results.items():
        agg = res["aggregates"]
        steps = variant_steps(plan, name)
        poi = " / ".join(f"{agg[k]['probability_of_improvement']:.2f}" for k, _, _, _ in COLUMNS)
        lines.append(f"| {name} | {len(res['seeds'])} | {steps:,} | "
                     + " | ".join(_ci(agg[k], s, nd) for k, _, s, nd in COLUMNS) + f" | {poi} |")
    return "\n".join(lines)


def seed_table(res: dict) -> str:
    """Per-seed scores of one variant (is seed 0 typical?)."""
    seeds = sorted(res["seeds"], key=int)
    lines = ["| seed | case-1 settling (steps) | case-3 mixing reduction (%) | coverage, 5 cases (%) | "
             "mixing, 5 cases (%) |", "|---|---|---|---|---|"]
    for s in seeds:
        d = res["seeds"][s]
        cov = sum(d[c]["coverage"] for c in d) / len(d)
        mix = sum(d[c]["mixing"] for c in d) / len(d)
        settle = d["1"]["settling"] if "1" in d else math.nan
        red = d["3"]["mixing_reduction"] if "3" in d else math.nan
        lines.append(f"| {s} | {settle:.0f} | {100 * red:.1f} | {100 * cov:.1f} | {100 * mix:.1f} |")
    return "\n".join(lines)


def protocol_line(res: dict) -> str:
    p = res["protocol"]
    return (f"cases {p['cases']}, timer {p['timer_s']:g} s, world seed {p['world_seed']}, replications "
            f"{p['rep_ids'][0]}-{p['rep_ids'][-1]}, {p['steps']} steps, precision {p['precision']}")


def replace_section(text: str, key: str, body: str) -> str:
    begin, end = f"<!-- study:{key}:begin -->", f"<!-- study:{key}:end -->"
    a, b = text.index(begin) + len(begin), text.index(end)
    return text[:a] + "\n" + body.strip() + "\n" + text[b:]


def validation_section(out: Path, plan: dict, validation: dict, selection: dict, command: str) -> str:
    v_any = next(iter(validation.values()))
    return (f"Produced by `{command}` (outputs in `{out}`). Validation replications: {protocol_line(v_any)}.\n\n"
            + aggregate_table(validation, plan)
            + f"\n\n**Selected: `{selection['chosen']}`** by the rule above (coverage kept: "
            f"{', '.join(selection['coverage_kept']) or 'none'}; tied: {', '.join(selection['tied'])})."
            + (f" {selection['note']}." if selection["note"] else ""))


def write_doc(doc: Path, out: Path, plan: dict, validation: dict, selection: dict, evaluation: dict,
              figures: dict[str, Path], command: str, pending: list[str]) -> None:
    text = replace_section(doc.read_text(), "validation", validation_section(out, plan, validation, selection, command))
    e_any = next(iter(evaluation.values()))
    seeds = "\n\n".join(f"`{name}`:\n\n{seed_table(res)}" for name, res in evaluation.items())
    figs = "\n".join(f"- `{name}`: ![{name}]({_rel(path, doc)})" for name, path in figures.items())
    text = replace_section(text, "evaluation", (
        f"Evaluation replications: {protocol_line(e_any)}. Every variant, never only the selected one.\n\n"
        + aggregate_table(evaluation, plan) + "\n\nPer seed (evaluation replications):\n\n" + seeds
        + f"\n\nFigures (seed {FIGURE_SEED} of each variant, like docs/figures/rl_vs_sm.png):\n\n" + figs
        + (f"\n\nNot trained to their budget yet (this table gains their rows when they are): {', '.join(pending)}."
           if pending else "")))
    write_text(doc, text)


def write_summary(path: Path, plan: dict, selection: dict, evaluation: dict, command: str) -> None:
    """The evaluation table in the compact form ``swarmwall reproduce``'s report reads (its section
    "RL across training seeds"): per variant the seeds, steps and the aggregates of COLUMNS."""
    keep = ("iqm", "iqm_ci", "sm", "probability_of_improvement")
    rows = {}
    for name, res in evaluation.items():
        rows[name] = {"seeds": sorted(int(s) for s in res["seeds"]), "steps": variant_steps(plan, name),
                      "aggregates": {k: {f: res["aggregates"][k].get(f) for f in keep} for k, _, _, _ in COLUMNS}}
    write_json(path, {"format": "swarmwall-seed-study", "version": 1, "document": "docs/rl-study.md",
                      "command": command, "protocol": next(iter(evaluation.values()))["protocol"],
                      "selected": selection["chosen"], "selection_rule": selection["rule"],
                      "columns": [[k, label] for k, label, _, _ in COLUMNS], "variants": rows})


def publish(out: Path, dst: Path) -> int:
    """Copy what the study has finished into ``dst`` (a directory in the repository): plan,
    selection, summary, the validation and evaluation JSON, figures, and each finished run's
    policy, manifest, learning curve and log, never a checkpoint. Returns how many runs."""
    from swarmwall.experiments.seed_runs import seed_dirs as runs_of
    from swarmwall.rl.checkpoint import POLICY_FORMAT, load

    dst.mkdir(parents=True, exist_ok=True)
    for f in ("plan.json", "selection.json", "seed_study.json"):
        if (out / f).is_file():
            shutil.copy2(out / f, dst / f)
    for sub in ("validation", "evaluation", "figures"):
        if (out / sub).is_dir():
            shutil.copytree(out / sub, dst / sub, dirs_exist_ok=True)
    n = 0
    for variant in sorted(d for d in (out / "train").iterdir() if d.is_dir()):
        for run in runs_of(variant).values():
            m = json.loads((run / "manifest.json").read_text()) if (run / "manifest.json").is_file() else {}
            if not (m.get("finished") and m.get("steps") == m.get("total_steps") and (run / "policy.pt").is_file()):
                continue
            # a finished run being extended keeps its old manifest while its checkpoints rewrite the
            # policy and curves: finished only if the policy is the manifest's
            if load(run / "policy.pt", POLICY_FORMAT)["steps"] != m["steps"]:
                continue
            to = dst / "train" / variant.name / run.name
            to.mkdir(parents=True, exist_ok=True)
            for f in ("policy.pt", "manifest.json", "learning_curve.csv", "train.log"):
                if (run / f).is_file():
                    shutil.copy2(run / f, to / f)
            n += 1
    return n


def _rel(path: Path, doc: Path) -> str:
    try:
        return str(path.resolve().relative_to(doc.resolve().parent))
    except ValueError:
        return str(path)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="study directory (resumable)")
    ap.add_argument("--smoke", action="store_true", help="the tiny configuration (minutes): checks the pipeline")
    ap.add_argument("--phase", choices=("train", "validate", "select", "evaluate", "report", "publish"),
                    default="report", help="stop after this phase (default: run all); publish = run nothing, "
                    "only copy what is finished to --publish")
    ap.add_argument("--publish", type=Path, default=None, help="copy the finished outputs here at the end "
                    "(docs/results/rl-study: everything but the checkpoints)")
    ap.add_argument("--executor", choices=("local", "ray"), default="local")
    ap.add_argument("--jobs", type=int, default=None, help="training processes at once (default: the cores)")
    ap.add_argument("--doc", type=Path, default=ROOT / "docs" / "rl-study.md", help="document whose result "
                    "sections are rewritten (give a copy with --smoke)")
    ap.add_argument("--summary", type=Path, default=None, help="the compact results the reproduce report "
                    "shows (default: the package's policies/seed_study.json; OUT/seed_study.json with --smoke)")
    args = ap.parse_args(argv)
    plan = study_plan(args.smoke)
    short = [short_name(plan, n) for n in plan["variants"]]
    if args.phase == "publish":
        if args.publish is None:
            sys.exit("error: --phase publish needs --publish DIR")
        print(f"published {publish(args.out, args.publish)} finished runs to {args.publish}")
        sel = args.out / "selection.json"
        if sel.is_file() and all((args.out / "validation" / f"{n}.json").is_file() for n in short):
            # the validation section as soon as the selection is fixed, before the evaluation ends
            validation = {n: json.loads((args.out / "validation" / f"{n}.json").read_text()) for n in short}
            body = validation_section(args.out, plan, validation, json.loads(sel.read_text()),
                                      f"python benchmarks/rl_study.py --out {args.out}")
            text = replace_section(args.doc.read_text(), "validation", body)
            write_text(args.doc, text)
            print(f"validation section written to {args.doc}")
        return
    order = ("train", "validate", "select", "evaluate", "report")
    stop = order.index(args.phase)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    summary = args.summary or (out / "seed_study.json" if args.smoke else SUMMARY)
    record = {"plan": plan, "selection_rule": SELECTION_RULE, "cases": CASES, "precision": PRECISION,
              "coverage_slack": COVERAGE_SLACK}
    if (out / "plan.json").is_file():
        if json.loads((out / "plan.json").read_text()) != json.loads(json.dumps(record)):
            sys.exit(f"error: {out} holds a study with another plan; use another --out")
    else:
        write_json(out / "plan.json", record)
    command = "python benchmarks/rl_study.py " + " ".join(sys.argv[1:] if argv is None else argv)
    full = [n for n in plan["variants"] if short_name(plan, n) != n]
    # The common budget first, to the end (report included), then the longer runs: a study cut
    # short still has its selection and its equal-budget table.
    for extend in (False, True):
        phase_train(plan, out, args.executor, args.jobs, extend)
        if stop < 1:
            continue
        validation = phase_evaluate(plan, out, "validation", short)
        if stop < 2:
            continue
        sel_path = out / "selection.json"
        if not sel_path.is_file():  # fixed once, from validation results only
            write_json(sel_path, select(validation))
        selection = json.loads(sel_path.read_text())
        print(f"selected: {selection['chosen']}", flush=True)
        if stop < 3:
            continue
        names = short + full if extend else short
        evaluation = phase_evaluate(plan, out, "evaluation", names)
        if stop < 4:
            continue
        figures = phase_figures(plan, out, names)
        if args.publish is not None:  # the document links the copies it publishes, not the scratch files
            figures = {n: args.publish / "figures" / p.name for n, p in figures.items()}
        pending = [] if extend else [f"{n} ({plan['variants'][n][2]:,} steps)" for n in full]
        write_doc(args.doc, out, plan, validation, selection, evaluation, figures, command, pending)
        write_summary(summary, plan, selection, evaluation, command)
        print(f"tables written to {args.doc}", flush=True)
    if args.publish is not None:
        print(f"published {publish(out, args.publish)} finished runs to {args.publish}", flush=True)

if __name__ == "__main__":
    main()
