"""``swarmwall evaluate``: a trained RL policy against the SM controller on the same seeds."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from swarmwall.commands.common import (
    CaseOpt,
    ConfigOpt,
    PolicyOpt,
    PrecisionOpt,
    SetOpt,
    UserError,
    build_config,
    case_number,
    claim_output_dir,
    guarded,
    option_list,
)
from swarmwall.commands.progress import progress_bar, status_console
from swarmwall.config import Config
from swarmwall.kernel.columns import hull_metric_names, metric_label

REPORT_STEPS = (100, 300, 1000, 5000)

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
        for col in hull_metric_names(cfg.n_swarms):
            label = metric_label(col)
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


def _row(controller, metric, stat, step, value, lo, hi) -> dict:
    return {"controller": controller, "metric": metric, "statistic": stat, "step": step,
            "value": float(value), "lo": float(lo), "hi": float(hi)}


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def evaluate(
        policy: PolicyOpt = None,
        case: CaseOpt = None,
        timer: Annotated[float | None, typer.Option(help="walling timer, seconds")] = None,
        reps: Annotated[int | None, typer.Option(help="replications")] = None,
        steps: Annotated[int | None, typer.Option(help="steps per replication")] = None,
        seed: Annotated[int | None, typer.Option(help="master seed")] = None,
        precision: PrecisionOpt = None,
        cases: Annotated[str | None, typer.Option(
            help="multi-seed --policy DIR: layouts by number or name (default 1,2,3,4,5)")] = None,
        rep_start: Annotated[int, typer.Option(help="first replication id (ids rep_start .. rep_start+reps-1)")] = 0,
        out: Annotated[Path | None, typer.Option("--out", "-o", help="also write evaluate.json / .csv here")] = None,
        force: Annotated[bool, typer.Option("--force", help="write into a non-empty directory that holds "
                                            "something else")] = False,
        config: ConfigOpt = None,
        set_: SetOpt = None,
    ) -> None:
        """RL (the trained policy) vs SM on the same seeds: coverage, mixing and settling time, 95% CIs.
        With a multi-seed training directory (``train --seeds``): every seed on the same evaluation
        replications, per-seed scores and across-seed aggregates (IQM, stratified bootstrap CIs,
        probability of improvement over the SM)."""
        from swarmwall.rl import require_torch

        require_torch()
        from rich.console import Console
        from rich.progress import BarColumn, TextColumn, TimeRemainingColumn
        from rich.table import Table

        from swarmwall.io import git_commit, versions, write_csv, write_json
        from swarmwall.rl.policy import load_policy
        from swarmwall.simulation import run

        cfg = build_config(config, set_, run__case=case, controller__timer_s=timer, run__reps=reps,
                           run__steps=steps, run__seed=seed, controller__policy=policy,
                           controller__precision=precision)
        from swarmwall import budget
        from swarmwall.experiments.seed_runs import seed_dirs

        budget.check_replications(rep_start, cfg.run.reps)
        runs = seed_dirs(Path(policy)) if policy is not None else {}
        if runs:
            if case is not None:
                raise UserError("a multi-seed --policy DIR is evaluated on --cases (default 1,2,3,4,5), not --case")
            chosen = option_list(cases, case_number, "cases") or (1, 2, 3, 4, 5)
            budget.check("this evaluation (every seed and the SM)", budget.run_bytes(cfg, cfg.run.reps),
                         (len(runs) + 1.0) * len(chosen) * cfg.run.reps * cfg.run.steps * cfg.n_robots)
            if out is not None:
                claim_output_dir(out, "evaluate", force)
            _evaluate_seeds(cfg, runs, chosen, np.arange(rep_start, rep_start + cfg.run.reps), out)
            return
        if cases is not None:
            raise UserError("--cases needs a multi-seed --policy DIR (seed-N subdirectories); use --case")
        pol = load_policy(cfg.controller.policy, precision=cfg.controller.precision)
        acting = budget.network_bytes(pol.net.hidden, pol.net.heads, cfg.sensing.k, cfg.run.reps * cfg.n_robots,
                                      training=False)
        budget.check("this evaluation (RL and SM)", 2 * budget.run_bytes(cfg, cfg.run.reps) + acting,
                     2.0 * cfg.run.reps * cfg.run.steps * cfg.n_robots)
        if out is not None:
            claim_output_dir(out, "evaluate", force)
        console = status_console()
        rolls = {}
        walls = {}
        with progress_bar(TextColumn("[bold]{task.description}"), BarColumn(),
                          TextColumn("{task.completed}/{task.total}"), TimeRemainingColumn(), console=console,
                          transient=True) as bar:
            for name in ("rl", "sm"):  # "rl": the RL controller rl.controller (rl, or rl_seek's five modes)
                c = cfg.replace(**{"controller.name": cfg.rl.controller if name == "rl" else name})
                task = bar.add_task(f"{name} case {cfg.run.case}", total=cfg.run.steps)
                t0 = time.perf_counter()
                rolls[name] = run(c, reps=np.arange(rep_start, rep_start + cfg.run.reps),
                                  policy=pol if name == "rl" else None, progress=lambda k, t=task: bar.advance(t, k))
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
                "config": cfg.to_dict(), "reps": np.arange(rep_start, rep_start + cfg.run.reps), "rows": rows,
                "wall_time_s": walls, "git_commit": git_commit(), "versions": versions()})
            console.print(f"table in {out / 'evaluate.csv'} and {out / 'evaluate.json'}")


def _evaluate_seeds(cfg: Config, runs: dict, cases: tuple[int, ...], rep_ids: np.ndarray, out: Path | None) -> None:
    """Every seed of a ``train --seeds`` directory against the SM on the same replications."""
    from rich.console import Console

    from swarmwall.experiments.seed_eval import evaluate_seeds, score_rows
    from swarmwall.io import git_commit, versions, write_csv, write_json

    console = status_console()
    t0 = time.perf_counter()
    res = evaluate_seeds(cfg, runs, cases, rep_ids, progress=lambda s: console.print(s, highlight=False))
    typer.echo("")
    Console().print(seeds_table(res))
    steps = res["training_steps"]
    if len(set(steps.values())) > 1:  # say so: a half-trained seed pulls the aggregates down unseen
        console.print("warning: the seeds' policies were trained for different numbers of steps ("
                      + ", ".join(f"seed {s}: {_steps(n)} steps" for s, n in sorted(steps.items()))
                      + "); the across-seed aggregates mix them", highlight=False)
    console.print(f"{len(runs)} seeds x {len(cases)} cases in {time.perf_counter() - t0:.0f} s")
    if out is not None:
        write_csv(out / "evaluate_seeds.csv", score_rows(res), ["controller", "seed", "case", "score", "value"])
        write_json(out / "evaluate_seeds.json", {
            "command": "evaluate", "policy_dirs": {s: str(p) for s, p in runs.items()}, **res,
            "config": cfg.to_dict(), "git_commit": git_commit(), "versions": versions()})
        console.print(f"results in {out / 'evaluate_seeds.json'} and {out / 'evaluate_seeds.csv'}")


AGGREGATE_LABELS = {
    "settling_case1": ("case-1 settling time (steps)", 1.0, 0),
    "mixing_reduction_case3": ("case-3 mixing reduction vs SM, steps 1-300 (%)", 100.0, 1),
    "mixing_early_case3": ("case-3 mixing, steps 1-300 (%)", 100.0, 1),
    "coverage": ("coverage, all cases (%)", 100.0, 1),
    "mixing": ("mixing, all cases (%)", 100.0, 1),
}


def _steps(n: int | None) -> str:
    return "?" if n is None else f"{n:,}"


def seeds_table(res: dict):
    """The console table of ``evaluate_seeds``: one column per seed, then the IQM [95% CI], the
    SM and the probability that RL improves on it."""
    from rich.table import Table

    p = res["protocol"]
    seeds = sorted(res["seeds"])
    table = Table(title=f"RL seeds vs SM: cases {p['cases']}, timer {p['timer_s']:g} s, replications "
                        f"{p['rep_ids'][0]}-{p['rep_ids'][-1]}, {p['steps']} steps, world seed {p['world_seed']} "
                        "(IQM over seeds x cases, stratified bootstrap 95% CI)")
    table.add_column("score")
    for s in seeds:
        table.add_column(f"seed {s}", justify="right")
    for col in ("IQM [95% CI]", "SM", "P(RL better)"):
        table.add_column(col, justify="right")
    table.add_row("training steps", *[_steps(res["training_steps"][s]) for s in seeds], "", "", "")
    for name, agg in res["aggregates"].items():
        label, scale, nd = AGGREGATE_LABELS[name]
        score = {"settling_case1": "settling", "mixing_reduction_case3": "mixing_reduction",
                 "mixing_early_case3": "mixing_early"}.get(name, name)
        per = [np.mean([res["seeds"][s][c][score] for c in agg["cases"]]) * scale for s in seeds]
        lo, hi = agg["iqm_ci"]
        sm = f"{agg['sm'] * scale:.{nd}f}" if "sm" in agg else "0"
        table.add_row(label, *[f"{v:.{nd}f}" for v in per],
                      f"{agg['iqm'] * scale:.{nd}f} [{lo * scale:.{nd}f}, {hi * scale:.{nd}f}]", sm,
                      f"{agg['probability_of_improvement']:.2f}")
    return table
