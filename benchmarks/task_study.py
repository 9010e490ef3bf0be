"""The task study of docs/tasks.md: every controller on the three trail layouts with the forage task,
one ``swarmwall simulate`` run per cell, then per-replication scores with bootstrap 95% CIs.

    python benchmarks/task_study.py [OUT] [--reps 20] [--steps 5000] [--controllers crw,sm0,sm3,potential,rl]
                                    [--rl-seeds DIR]

Resumable: a cell whose ``manifest.json`` exists is not run again. Writes ``OUT/study.md`` (the
table docs/tasks.md quotes) and ``OUT/study.json``. RL uses the shipped ``crossing-trails`` policy
on every layout (it was trained on crossing-trails only); ``rl_paper`` is the shipped paper policy,
trained without a task, for reference. ``--rl-seeds DIR`` (a ``swarmwall train --seeds`` directory
of the task config) adds a row per seed's policy and, per layout and over all three, the
across-seed interquartile mean of the per-seed means with its stratified bootstrap 95% CI.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from swarmwall.experiments.aggregate import iqm, stratified_bootstrap_ci
from swarmwall.metrics.task import task_summary

ROOT = Path(__file__).resolve().parents[1]
LAYOUTS = {11: "crossing-trails", 12: "parallel-trails", 13: "head-on"}
# label -> (controller, timer_s, extra simulate arguments)
CELLS = {
    "crw": ("crw", 3.0, [], "CRW + task (no walling)"),
    "sm0": ("sm", 0.0, [], "SM, timer 0 s"),
    "sm3": ("sm", 3.0, [], "SM, timer 3 s"),
    "sm0_nr": ("sm", 0.0, ["--set", "controller.nestmate_reset=false"], "SM without the nestmate reset, timer 0 s"),
    "sm3_nr": ("sm", 3.0, ["--set", "controller.nestmate_reset=false"], "SM without the nestmate reset, timer 3 s"),
    "potential": ("potential", 3.0, [], "potential"),
    "rl": ("rl", 3.0, ["--policy", "crossing-trails"], "RL (crossing-trails policy), timer 3 s"),
    "rl_paper": ("rl", 3.0, ["--policy", "paper"], "RL (the paper's policy, trained without a task), timer 3 s"),
}
SCORES = ("trips_a", "trips_b", "trips", "mixing", "stopped_early", "stopped_late", "wall_lifetime")


def seed_cells(seeds_dir: Path) -> dict[str, tuple]:
    """A cell per seed-N/policy.pt of a multi-seed training directory, labelled rl_sN."""
    cells = {}
    for d in sorted(seeds_dir.glob("seed-*"), key=lambda d: int(d.name.split("-")[1])):
        if (d / "policy.pt").is_file():
            n = d.name.split("-")[1]
            cells[f"rl_s{n}"] = ("rl", 3.0, ["--policy", str(d / "policy.pt")],
                                 f"RL (task policy, seed {n}), timer 3 s")
    if not cells:
        raise SystemExit(f"{seeds_dir} holds no seed-N/policy.pt")
    return cells


def simulate(out: Path, case: int, label: str, spec: tuple, reps: int, steps: int) -> Path:
    cell = out / f"{LAYOUTS[case]}-{label}"
    if (cell / "manifest.json").is_file():
        return cell
    controller, timer, extra, _ = spec
    cmd = [sys.executable, "-m", "swarmwall.cli", "simulate", "--out", str(cell), "--controller", controller,
           "--case", str(case), "--timer", str(timer), "--reps", str(reps), "--steps", str(steps),
           "--set", 'task.kind="forage"', "--force", *extra]
    # one kernel thread: on a shared 2-core machine a second one mostly waits for a core
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    res = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{res.stderr}")
    return cell


def scores(cell: Path) -> dict[str, np.ndarray]:
    """Per-replication task scores of one simulate run."""
    manifest = json.loads((cell / "manifest.json").read_text())
    cfg = manifest["config"]
    table = pq.read_table(cell / "metrics.parquet").sort_by([("rep", "ascending"), ("step", "ascending")])
    n_reps = len(manifest["reps"])

    def metric(name: str) -> np.ndarray:
        return table.column(name).to_numpy().astype(np.float64).reshape(n_reps, -1)

    sizes = [cfg["world"]["robots_a"], cfg["world"]["robots_b"]]
    return task_summary(metric, sizes, cfg["task"]["window"])


def ci(values: np.ndarray) -> tuple[float, float, float]:
    """Mean and bootstrap 95% CI (of the mean over replications) of the finite values."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return float("nan"), float("nan"), float("nan")
    lo, hi = stratified_bootstrap_ci(v, np.mean, reps=2000, seed=0)
    return float(v.mean()), lo, hi


def across_seeds(per_seed: np.ndarray) -> tuple[float, float, float]:
    """IQM over (seeds, layouts) of per-seed means, and its stratified bootstrap 95% CI, over the
    seeds whose every mean is defined (a wall lifetime is not where nothing stood still); nan
    with fewer than two."""
    a = per_seed[np.isfinite(per_seed).all(axis=1)]
    if a.shape[0] < 2:
        return float("nan"), float("nan"), float("nan")
    lo, hi = stratified_bootstrap_ci(a, iqm, reps=2000, seed=0)
    return iqm(a), lo, hi


def _row(where: str, what: str, sc: dict) -> str:
    return (f"| {where} | {what} | {_fmt(sc['trips_a'])} | {_fmt(sc['trips_b'])} | {_fmt(sc['mixing'], 100, 1)} | "
            f"{_fmt(sc['stopped_early'], 100, 1)} | {_fmt(sc['stopped_late'], 100, 1)} | "
            f"{_fmt(sc['wall_lifetime'], 1, 1)} |")


def _fmt(m: tuple[float, float, float], scale: float = 1.0, nd: int = 2) -> str:
    if not np.isfinite(m[0]):
        return "-"
    return f"{scale * m[0]:.{nd}f} [{scale * m[1]:.{nd}f}, {scale * m[2]:.{nd}f}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", nargs="?", type=Path, default=ROOT / "results" / "task-study")
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--controllers", default=",".join(CELLS))
    ap.add_argument("--layouts", default=",".join(map(str, LAYOUTS)))
    ap.add_argument("--rl-seeds", type=Path, help="a train --seeds directory of the task config: a row per seed "
                    "and across-seed rows")
    args = ap.parse_args()
    labels = [c for c in args.controllers.split(",") if c]
    seeded = seed_cells(args.rl_seeds) if args.rl_seeds else {}
    cells = {**CELLS, **seeded}
    labels += list(seeded)
    row_of = {label: r for r, label in enumerate(seeded)}  # the seeds' rows of ``means``
    cases = [int(c) for c in args.layouts.split(",") if c]
    results: dict[str, dict] = {}
    means: dict[str, np.ndarray] = {k: np.full((len(seeded), len(cases)), np.nan) for k in SCORES}
    lines = ["| layout | controller | round trips per robot A | B | mixing % | standing still % first 10% | "
             "last 10% | wall lifetime, steps |", "|---|---|---|---|---|---|---|---|"]
    what = f"RL (task policy), IQM over seeds {', '.join(lab.removeprefix('rl_s') for lab in seeded)}"
    for c, case in enumerate(cases):
        for label in labels:
            cell = simulate(args.out, case, label, cells[label], args.reps, args.steps)
            sc = {k: ci(v) for k, v in scores(cell).items() if k in SCORES}
            results[f"{LAYOUTS[case]}/{label}"] = sc
            if label in row_of:
                for k in SCORES:
                    means[k][row_of[label], c] = sc[k][0]
            lines.append(_row(LAYOUTS[case], cells[label][3], sc))
            print(lines[-1], flush=True)
        if seeded:
            agg = {k: across_seeds(means[k][:, c:c + 1]) for k in SCORES}
            results[f"{LAYOUTS[case]}/rl_seeds"] = agg
            lines.append(_row(LAYOUTS[case], f"**{what}**", agg))
    if seeded and len(cases) > 1:
        agg = {k: across_seeds(means[k]) for k in SCORES}
        results["all/rl_seeds"] = agg
        lines.append(_row("all three (stratified by layout)", f"**{what}**", agg))
    seeds_arg = f" --rl-seeds {args.rl_seeds}" if seeded else ""
    head = (f"Task study: {args.reps} replications x {args.steps} steps per cell, mean [bootstrap 95% CI of "
            f"the mean over replications]; across-seed rows: IQM of the seeds' means [stratified bootstrap 95% "
            f"CI over seeds]; `python benchmarks/task_study.py {args.out}{seeds_arg}`.\n\n")
    (args.out / "study.md").write_text(head + "\n".join(lines) + "\n")
    (args.out / "study.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
