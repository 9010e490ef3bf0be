"""``swarmwall sweep``: one config value swept against controllers and layouts -> Parquet, table, figure."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from swarmwall.commands.common import (
    ConfigOpt,
    PolicyOpt,
    SetOpt,
    build_config,
    case_number,
    claim_output_dir,
    guarded,
    option_list,
)
from swarmwall.commands.progress import status_console
from swarmwall.commands.reproduce import RichProgress, make_executor
from swarmwall.experiments import runner as _runner
from swarmwall.experiments.param_sweep import (
    build_param_sweep_plan,
    param_sweep_figure,
    parse_values,
    summarize,
    summary_markdown,
)
from swarmwall.io import write_text

DEFAULT_CONTROLLERS = "sm,crw,potential,minimal"


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def sweep(
        param: Annotated[str, typer.Option(help="config value to sweep, e.g. sensing.sigma_d")],
        values: Annotated[str, typer.Option(help="comma-separated values (';'-separated if they hold commas)")],
        out: Annotated[Path, typer.Option("--out", "-o", help="output directory")],
        controllers: Annotated[str, typer.Option(help="controllers, e.g. sm,rl,crw,potential,minimal")] = (
            DEFAULT_CONTROLLERS),
        cases: Annotated[str, typer.Option(help="initial layouts by number or name, e.g. 1,3")] = "1",
        reps: Annotated[int, typer.Option(help="replications per cell")] = 10,
        steps: Annotated[int, typer.Option(help="steps per replication")] = 1000,
        chunk_reps: Annotated[int, typer.Option(help="replications per chunk (unit of resume / Ray tasks)")] = 25,
        executor: Annotated[str, typer.Option(help="local or ray")] = "local",
        address: Annotated[str | None, typer.Option(help="Ray cluster address (default: start one)")] = None,
        threads: Annotated[int | None, typer.Option(help="kernel threads, local executor (default: all)")] = None,
        cpus_per_task: Annotated[int, typer.Option(help="CPUs per Ray task")] = 1,
        policy: PolicyOpt = None,
        seed: Annotated[int | None, typer.Option(help="master seed")] = None,
        force: Annotated[bool, typer.Option("--force", help="replace results of another sweep in OUT")] = False,
        config: ConfigOpt = None,
        set_: SetOpt = None,
    ) -> None:
        """Sweep PARAM over VALUES for each controller and case into OUT, resumably (like reproduce);
        then write summary.parquet, summary.md and sweep.png (each metric against the value)."""
        base = build_config(config, set_, run__seed=seed, controller__policy=policy)
        plan = build_param_sweep_plan(base, param, parse_values(values),
                                      controllers=option_list(controllers, str, "controllers"),
                                      cases=option_list(cases, case_number, "cases"), n_reps=reps, steps=steps,
                                      chunk_reps=chunk_reps)
        ex = make_executor(executor, address, threads, cpus_per_task)
        claim_output_dir(out, "sweep", force)
        console = status_console()
        runner = _runner.Runner(out, plan, force=force, command="sweep")
        t0 = time.perf_counter()
        with RichProgress(console) as prog:
            manifest = runner.run(ex, prog)
        console.print(f"simulated in {time.perf_counter() - t0:.1f} s "
                      f"({sum(manifest['wall_time_by_kind_controller_s'].values()):.1f} s of cells)")
        table = summarize(out, plan)
        md = summary_markdown(table)
        write_text(out / "summary.md", f"# sweep of {param}\n\n{plan.cells[0].reps} replications x "
                                       f"{plan.cells[0].steps} steps per cell; mean ± std over "
                                       f"replications of each one's mean over the last "
                                       f"{base.metrics.settle_tail:.0%} of the run.\n\n{md}")
        fig = param_sweep_figure(table, out / "sweep.png")
        typer.echo(md)
        console.print(f"results in {out}: summary.parquet, summary.md, {fig.name}")
