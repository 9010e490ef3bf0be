"""The task study of docs/tasks.md: every controller on the three trail layouts with the forage task,
one ``swarmwall simulate`` run per cell, then per-replication scores with bootstrap 95% CIs.

    python benchmarks/task_study.py [OUT] [--reps 20] [--steps 5000] [--controllers crw,sm0,sm3,potential,rl]

Resumable: a cell whose ``manifest.json`` exists is not run again. Writes ``OUT/study.md`` (the
table docs/tasks.md quotes) and ``OUT/study.json``. RL uses the shipped ``crossing-trails`` policy
on every layout (it was trained on crossing-trails only); ``rl_paper`` is the shipped paper policy,
trained without a task, for reference.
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

from swarmwall.experiments.aggregate import stratified_bootstrap_ci
from swarmwall.metrics.task import task_summary

ROOT = Path(__file__).resolve().parents[1]
LAYOUTS = {11: "crossing-trails", 12: "parallel-trails", 13: "head-on"}
# label -> (controller, timer_s, extra simulate arguments)
CELLS = {
    "crw": ("crw", 3.0, [], "CRW + task (no walling)"),
    "sm0": ("sm", 0.0, [], "SM, timer 0 s"),
    "sm3": ("sm", 3.0, [], "SM, timer 3 s"),
    "potential": ("potential", 3.0, [], "potential"),
    "rl": ("rl", 3.0, ["--policy", "crossing-trails"], "RL (crossing-trails policy), timer 3 s"),
    "rl_paper": ("rl", 3.0, ["--policy", "paper"], "RL (the paper's policy, trained without a task), timer 3 s"),
}
SCORES = ("trips_a", "trips_b", "trips", "mixing", "stopped_early", "stopped_late", "wall_lifetime")


def simulate(out: Path, case: int, label: str, reps: int, steps: int) -> Path:
    cell = out / f"{LAYOUTS[case]}-{label}"
    if (cell / "manifest.json").is_file():
        return cell
    controller, timer, extra, _ = CELLS[label]
    cmd = [sys.executable, "-m", "swarmwall.cli", "simulate", "--out", str(cell), "--controller", controller,
           "--case", str(case), "--timer", str(timer), "--reps", str(reps), "--steps", str(steps),
           "--set", 'task.kind="forage"', "--force", *extra]
    # one kernel thread: on a shared 2-core machine a second one mostly waits for a core
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, env=env)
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
    args = ap.parse_args()
    labels = [c for c in args.controllers.split(",") if c]
    cases = [int(c) for c in args.layouts.split(",") if c]
    results: dict[str, dict] = {}
    lines = ["| layout | controller | round trips per robot A | B | mixing % | standing still % first 10% | "
             "last 10% | wall lifetime, steps |", "|---|---|---|---|---|---|---|---|"]
    for case in cases:
        for label in labels:
            cell = simulate(args.out, case, label, args.reps, args.steps)
            sc = {k: ci(v) for k, v in scores(cell).items() if k in SCORES}
            results[f"{LAYOUTS[case]}/{label}"] = sc
            lines.append(f"| {LAYOUTS[case]} | {CELLS[label][3]} | {_fmt(sc['trips_a'])} | {_fmt(sc['trips_b'])} | "
                         f"{_fmt(sc['mixing'], 100, 1)} | {_fmt(sc['stopped_early'], 100, 1)} | "
                         f"{_fmt(sc['stopped_late'], 100, 1)} | {_fmt(sc['wall_lifetime'], 1, 1)} |")
            print(lines[-1], flush=True)
    head = (f"Task study: {args.reps} replications x {args.steps} steps per cell, mean [bootstrap 95% CI of "
            f"the mean]; `python benchmarks/task_study.py {args.out}`.\n\n")
    (args.out / "study.md").write_text(head + "\n".join(lines) + "\n")
    (args.out / "study.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
