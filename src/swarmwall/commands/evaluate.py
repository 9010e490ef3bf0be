"""``swarmwall evaluate``: a trained RL policy against the SM controller on the same seeds."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from swarmwall.commands.common import (
    ConfigOpt,
    PolicyOpt,
    PrecisionOpt,
    SetOpt,
    UserError,
    build_config,
    claim_output_dir,
    guarded,
    option_list,
)
from swarmwall.config import Config

REPORT_STEPS = (100, 300, 1000, 5000)
METRICS = (("coverage_a", "coverage A"), ("coverage_b", "coverage B"), ("mixing", "mixing"))
N_BOOT = 1000


def compare(cfg: Config, rolls: dict, n_boot: int = N_BOOT) -> list[dict]:
    """Rows (controller, metric, statistic, step, value, lo, hi), percentages / steps, 95% CIs.

    ``rolls`` maps controller name -> Rollout (same seeds and replications). Statistics: the mean
    over replications at each of REPORT_STEPS (those the run reaches), the mean over the whole run
    (steps 1..T), and the settling time of the replication-mean curve (MODEL.md), all with bootstrap
    percentile intervals over replications.
    """
    from swarmwall.metrics.settling import bootstrap_mean_ci, settling_time_ci

    rows = []
    for name, roll in rolls.items():
        t_last = roll.metrics.shape[1] - 1
        for col, label in METRICS:
            curves = roll.metric(col)
            for t in [s for s in REPORT_STEPS if s <= t_last]:
                m, lo, hi = bootstrap_mean_ci(curves[:, t], n_boot=n_boot, seed=cfg.run.seed)
                rows.append(_row(name, label, f"at step {t}", t, 100 * m, 100 * lo, 100 * hi))
            m, lo, hi = bootstrap_mean_ci(curves[:, 1:].mean(axis=1), n_boot=n_boot, seed=cfg.run.seed)
            rows.append(_row(name, label, "mean over run", None, 100 * m, 100 * lo, 100 * hi))
            pt, lo, hi = settling_time_ci(curves, tol=cfg.metrics.settle_tol, tail=cfg.metrics.settle_tail,
                                          n_boot=n_boot, seed=cfg.run.seed)
            rows.append(_row(name, label, "settling time (steps)", None, float(pt), lo, hi))
    return rows


def _evaluate_seeds(cfg: Config, directory: Path, cases: tuple[int, ...], out: Path | None, force: bool) -> None:
    from rich.console import Console
    from rich.table import Table

    from swarmwall.experiments.seed_eval import SCORES, evaluate_seeds
    from swarmwall.io import git_commit, versions, write_json

    if out is not None:
        claim_output_dir(out, "evaluate", force)
    console = Console(stderr=True)
    res = evaluate_seeds(cfg, directory, list(cases), progress=lambda s: console.print(s, highlight=False))
    table = Table(title=f"{len(res['seeds'])} seeds of {directory}, timer {cfg.controller.timer_s:g} s, "
                        f"{cfg.run.reps} reps x {cfg.run.steps} steps (eval seed {cfg.run.seed}): mean over the "
                        "run, %")
    table.add_column("metric")
    table.add_column("run")
    for c in cases:
        table.add_column(f"case {c}", justify="right")
    for m in SCORES:
        table.add_row(m, "SM", *(f"{100 * v:.1f}" for v in res["sm"][m]))
        for s, row in zip(res["seeds"], res["rl"][m], strict=True):
            table.add_row(m, f"RL seed {s}", *(f"{100 * v:.1f}" for v in row))
    typer.echo("")
    Console().print(table)
    for m, (_, hib) in SCORES.items():
        a = res["aggregate"][m]
        typer.echo(f"{m}: RL IQM {100 * a['iqm']:.1f}% [95% CI {100 * a['iqm_ci'][0]:.1f}, {100 * a['iqm_ci'][1]:.1f}]"
                   f" (stratified bootstrap over seeds, strata = cases); P(RL {'>' if hib else '<'} SM) = "
                   f"{a['probability_of_improvement']:.2f} [{a['probability_of_improvement_ci'][0]:.2f}, "
                   f"{a['probability_of_improvement_ci'][1]:.2f}]")
    if out is not None:
        write_json(out / "evaluate_seeds.json", {"command": "evaluate", "policy": str(directory), **res,
                                                 "config": cfg.to_dict(), "git_commit": git_commit(),
                                                 "versions": versions()})
        console.print(f"results in {out / 'evaluate_seeds.json'}")


def _row(controller, metric, stat, step, value, lo, hi) -> dict:
    return {"controller": controller, "metric": metric, "statistic": stat, "step": step,
            "value": float(value), "lo": float(lo), "hi": float(hi)}


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def evaluate(
        policy: PolicyOpt = None,
        case: Annotated[int | None, typer.Option(help="initial layout 1..5")] = None,
        timer: Annotated[float | None, typer.Option(help="walling timer, seconds")] = None,
        reps: Annotated[int | None, typer.Option(help="replications")] = None,
        steps: Annotated[int | None, typer.Option(help="steps per replication")] = None,
        seed: Annotated[int | None, typer.Option(help="master seed")] = None,
        precision: PrecisionOpt = None,
        out: Annotated[Path | None, typer.Option("--out", "-o", help="also write evaluate.json / .csv here")] = None,
        force: Annotated[bool, typer.Option("--force", help="write into a non-empty directory that holds "
                                            "something else")] = False,
        cases: Annotated[str | None, typer.Option(help="with a multi-seed --policy DIR (DIR/seed-N): the layouts "
                                                  "(default 1,2,3,4,5)")] = None,
        config: ConfigOpt = None,
        set_: SetOpt = None,
    ) -> None:
        """RL (the trained policy) vs SM on the same seeds: coverage, mixing and settling time, 95% CIs.
        With a multi-seed training directory (``train --seeds``): every seed on the same evaluation
        replications, per-seed scores and across-seed aggregates (IQM, stratified bootstrap CIs,
        probability of improvement over the SM)."""
        from swarmwall.rl import require_torch

        require_torch()
        from swarmwall.rl.seeds import seed_runs

        if policy is not None and Path(policy).is_dir() and seed_runs(Path(policy)):
            cfg = build_config(config, set_, controller__timer_s=timer, run__reps=reps, run__steps=steps,
                               run__seed=seed, controller__precision=precision)
            _evaluate_seeds(cfg, Path(policy), option_list(cases, int, "cases") or (1, 2, 3, 4, 5), out,
                            force)
            return
        if cases is not None:
            raise UserError("--cases is for a multi-seed --policy DIR (DIR/seed-N); use --case")
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
        from rich.table import Table

        from swarmwall.io import git_commit, versions, write_csv, write_json
        from swarmwall.rl.policy import load_policy
        from swarmwall.simulation import run

        cfg = build_config(config, set_, run__case=case, controller__timer_s=timer, run__reps=reps,
                           run__steps=steps, run__seed=seed, controller__policy=policy,
                           controller__precision=precision)
        from swarmwall import budget

        budget.check("this evaluation (RL and SM)", 2 * budget.run_bytes(cfg, cfg.run.reps),
                     2.0 * cfg.run.reps * cfg.run.steps * cfg.n_robots)
        if out is not None:
            claim_output_dir(out, "evaluate", force)
        pol = load_policy(cfg.controller.policy, precision=cfg.controller.precision)
        console = Console(stderr=True)
        rolls = {}
        walls = {}
        with Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                      TimeRemainingColumn(), console=console, transient=True) as bar:
            for name in ("rl", "sm"):
                c = cfg.replace(**{"controller.name": name})
                task = bar.add_task(f"{name} case {cfg.run.case}", total=cfg.run.steps)
                t0 = time.perf_counter()
                rolls[name] = run(c, policy=pol if name == "rl" else None, progress=lambda k, t=task: bar.advance(t, k))
                walls[name] = time.perf_counter() - t0
        rows = compare(cfg, rolls)
        table = Table(title=f"RL vs SM, case {cfg.run.case}, timer {cfg.controller.timer_s:g} s, {cfg.run.reps} reps, "
                            f"{cfg.run.steps} steps, seed {cfg.run.seed} (95% bootstrap CIs; % or steps)")
        for col in ("metric", "statistic", "RL", "SM"):
            table.add_column(col, justify="right" if col in ("RL", "SM") else "left")
        by = {(r["controller"], r["metric"], r["statistic"]): r for r in rows}
        for r in rows:
            if r["controller"] != "rl":
                continue
            cells = []
            for name in ("rl", "sm"):
                x = by[(name, r["metric"], r["statistic"])]
                nd = 0 if "settling" in x["statistic"] else 1
                cells.append(f"{x['value']:.{nd}f} [{x['lo']:.{nd}f}, {x['hi']:.{nd}f}]")
            table.add_row(r["metric"], r["statistic"], *cells)
        typer.echo("")
        Console().print(table)
        decisions = cfg.run.reps * cfg.run.steps * cfg.n_robots
        console.print(f"RL {walls['rl']:.1f} s ({decisions / walls['rl'] / 1e3:.0f} k robot-steps/s incl. the "
                      f"network), SM {walls['sm']:.1f} s")
        if out is not None:
            cols = ["controller", "metric", "statistic", "step", "value", "lo", "hi"]
            write_csv(out / "evaluate.csv", rows, cols)
            write_json(out / "evaluate.json", {
                "command": "evaluate", "policy": cfg.controller.policy or "shipped", "precision": pol.precision,
                "backend": pol.backend,
                "config": cfg.to_dict(), "reps": np.arange(cfg.run.reps), "rows": rows,
                "wall_time_s": walls, "git_commit": git_commit(), "versions": versions()})
            console.print(f"table in {out / 'evaluate.csv'} and {out / 'evaluate.json'}")
