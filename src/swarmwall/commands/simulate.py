"""``swarmwall simulate``: one setting, many replications, metrics to Parquet."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.progress import BarColumn, TextColumn, TimeRemainingColumn
from rich.table import Table

from swarmwall import budget
from swarmwall.commands.common import (
    CaseOpt,
    ConfigOpt,
    PolicyOpt,
    PrecisionOpt,
    SetOpt,
    UserError,
    build_config,
    claim_output_dir,
    guarded,
    output_owner,
)
from swarmwall.commands.progress import progress_bar, status_console
from swarmwall.config import MAX_STEPS, Config
from swarmwall.controllers import get_controller
from swarmwall.experiments.store import metrics_table
from swarmwall.io import check_target, git_commit, remove_file, versions, write_json, write_npz, write_table
from swarmwall.kernel.columns import hull_metric_names, metric_label
from swarmwall.metrics.task import task_summary
from swarmwall.simulation import Rollout, run
from swarmwall.viz.draw import frames_figure
from swarmwall.world.layouts import obstacle_polygons

SUMMARY_STEPS = (0, 100, 300, 1000, 5000)
POSITIONS = "positions.npz"
OUTPUTS = ("metrics.parquet", POSITIONS, "manifest.json", "snapshot.png")


def summary_table(roll: Rollout, title: str, n_swarms: int = 2) -> Table:
    table = Table(title=title)
    names = hull_metric_names(n_swarms)
    for col in ("step", *(f"{metric_label(name)} %" for name in names)):
        table.add_column(col, justify="right")
    t_last = roll.metrics.shape[1] - 1
    for t in sorted({s for s in SUMMARY_STEPS if s <= t_last} | {t_last}):
        table.add_row(str(t), *(f"{100 * roll.metric(name)[:, t].mean():.1f}" for name in names))
    return table


def task_table(roll: Rollout, cfg: Config) -> Table:
    """The task's answers (docs/tasks.md), means over the replications."""
    sizes = list(cfg.swarm_sizes)
    sc = task_summary(roll.metric, sizes, cfg.task.window)
    table = Table(title=f"task {cfg.task.kind} (mean of {roll.metrics.shape[0]} reps)")
    letters = "abcd"[:len(sizes)]
    who = " / ".join(c.upper() for c in letters)
    rows = [(f"round trips per robot {who}", " / ".join(f"{sc[f'trips_{c}'].mean():.2f}" for c in letters)),
            (f"throughput {who} (trips per robot per 1,000 steps, last {cfg.task.window})",
             " / ".join(f"{sc[f'throughput_{c}'].mean():.3f}" for c in letters)),
            ("mixing % (mean over the run)", f"{100 * sc['mixing'].mean():.1f}"),
            ("standing still % first / last 10% of the run",
             f"{100 * sc['stopped_early'].mean():.1f} / {100 * sc['stopped_late'].mean():.1f}"),
            ("wall lifetime, steps (mean stretch stood still)", f"{np.nanmean(sc['wall_lifetime']):.1f}"
             if np.isfinite(sc["wall_lifetime"]).any() else "-")]
    table.add_column("task")
    table.add_column("value", justify="right")
    for row in rows:
        table.add_row(*row)
    return table


def write_rollout(out: Path, cfg: Config, roll: Rollout, wall: float, save_positions: bool,
                  policy_info: dict | None = None, rewrite: bool = False) -> None:
    """The run's files in ``out``; ``rewrite``: ``out`` holds an older ``simulate`` output, whose
    positions.npz goes first when this run writes none (never beside another run's metrics)."""
    if rewrite and not (save_positions and roll.positions is not None):
        remove_file(out / POSITIONS)
    labels = {"controller": cfg.controller.name, "timer_s": float(cfg.controller.timer_s), "case": cfg.run.case}
    write_table(out / "metrics.parquet", metrics_table(roll.metrics, roll.names, roll.reps, labels))
    if save_positions and roll.positions is not None:
        write_npz(out / POSITIONS, positions=roll.positions, steps=roll.frames, swarm=roll.swarm,
                  reps=roll.reps)
    write_json(out / "manifest.json", {
        "command": "simulate", "config": cfg.to_dict(), "seed": cfg.run.seed,
        "reps": roll.reps, "steps": cfg.run.steps, "metrics": roll.names, "wall_time_s": round(wall, 3),
        "versions": versions(), "git_commit": git_commit(), **({"policy": policy_info} if policy_info else {}),
    })


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def simulate(
        out: Annotated[Path, typer.Option("--out", "-o", help="output directory")],
        controller: Annotated[str | None, typer.Option(help="sm, crw, rl, ...")] = None,
        case: CaseOpt = None,
        timer: Annotated[float | None, typer.Option(help="walling timer, seconds")] = None,
        reps: Annotated[int | None, typer.Option(help="replications")] = None,
        steps: Annotated[int | None, typer.Option(help="steps per replication")] = None,
        seed: Annotated[int | None, typer.Option(help="master seed")] = None,
        policy: PolicyOpt = None,
        save_positions: Annotated[bool, typer.Option("--save-positions", help="write positions.npz")] = False,
        save_every: Annotated[int, typer.Option(help="keep positions every K steps")] = 10,
        force: Annotated[bool, typer.Option("--force", help="write into a non-empty directory that holds "
                                            "something else")] = False,
        precision: PrecisionOpt = None,
        config: ConfigOpt = None,
        set_: SetOpt = None,
    ) -> None:
        """Simulate one controller on one layout; write metrics.parquet, manifest.json, snapshot.png."""
        cfg = build_config(config, set_, controller__name=controller, run__case=case,
                           controller__timer_s=timer, run__reps=reps, run__steps=steps, run__seed=seed,
                           controller__policy=policy, controller__precision=precision)
        get_controller(cfg.controller.name)
        if not 1 <= save_every <= MAX_STEPS:
            raise UserError(f"--save-every must be in 1..{MAX_STEPS}")
        # positions are always kept for the snapshot (every save_every steps, plus the last)
        budget.check_run(cfg, frames=cfg.run.steps // save_every + 2)
        pol = _policy(cfg)  # a bad policy fails here, before the output directory is made
        rewrite = out.is_dir() and output_owner(out) == "simulate"
        claim_output_dir(out, "simulate", force)
        for name in OUTPUTS:  # a link, FIFO or device where a result goes: refused before the run
            check_target(out / name)
        console = status_console()
        t0 = time.perf_counter()
        columns = (TextColumn("[bold]{task.description}"), BarColumn(),
                   TextColumn("{task.completed}/{task.total} steps"), TimeRemainingColumn())
        with progress_bar(*columns, console=console, transient=True) as bar:
            task = bar.add_task(f"{cfg.controller.name} case {cfg.run.case}", total=cfg.run.steps)
            # positions are always kept for the snapshot; only written when asked
            roll = run(cfg, policy=pol, save_every=save_every, progress=lambda k: bar.advance(task, k))
        wall = time.perf_counter() - t0
        info = None if pol is None else {"precision": pol.precision, "backend": pol.backend}
        write_rollout(out, cfg, roll, wall, save_positions, info, rewrite)
        first = roll.positions[0, 0]
        last = roll.positions[0, -1]
        frames_figure([(f"step {int(roll.frames[0])}", first), (f"step {int(roll.frames[-1])}", last)],
                        roll.swarm, cfg.world.arena, cfg.world.radius, out / "snapshot.png",
                        obstacles=obstacle_polygons(cfg.run.case, cfg.world.arena, cfg.world.obstacles))
        agent_steps = roll.metrics.shape[0] * cfg.run.steps * cfg.n_robots
        title = (f"{cfg.controller.name}, case {cfg.run.case}, timer {cfg.controller.timer_s:g} s, "
                 f"{roll.metrics.shape[0]} reps (mean)")
        console.print(summary_table(roll, title, cfg.n_swarms))
        if cfg.task.kind != "crw":
            console.print(task_table(roll, cfg))
        console.print(f"{agent_steps / wall / 1e6:.2f} M agent-steps/s, {wall:.1f} s; results in {out}")


def _policy(cfg):
    """The RL policy when the controller needs one (torch is imported only then)."""
    if not get_controller(cfg.controller.name).needs_policy:
        return None
    from swarmwall.rl.policy import policy_for

    return policy_for(cfg)
