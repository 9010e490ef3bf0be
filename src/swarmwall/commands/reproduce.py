"""``swarmwall reproduce``: the paper's whole evaluation -> Parquet, figures, claims report."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, TaskID, TextColumn, TimeElapsedColumn

from swarmwall.commands.common import (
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
from swarmwall.commands.progress import hms, progress_bar, status_console
from swarmwall.experiments import cost
from swarmwall.experiments import runner as _runner
from swarmwall.experiments.plan import (
    DEFAULT_CONTROLLERS,
    PAPER_CASES,
    PAPER_TIMERS,
    Chunk,
    Plan,
    build_plan,
    sweep_sizes,
)

QUICK_REPS = 10
QUICK_STEPS = 1000
QUICK_SWEEP_STEP = 30
MAX_THREADS = 4096


class RichProgress(_runner.ChunkProgress):
    """Two bars: the whole plan weighted by expected cost (``experiments.cost``), with cells done,
    the current part, elapsed time and an ETA corrected by what this run has measured; and the
    running chunk in steps."""

    def __init__(self, console: Console):
        self.bar = progress_bar(TextColumn("[bold]{task.description}"), BarColumn(bar_width=24),
                                TextColumn("{task.percentage:>3.0f}%"), TextColumn("{task.fields[extra]}"),
                                TimeElapsedColumn(), TextColumn("{task.fields[eta]}"),
                                console=console, transient=True)
        self.total: TaskID | None = None
        self.current: TaskID | None = None
        self.cells_left: dict[str, int] = {}
        self.rates = cost.RateTracker()
        self.left: dict[str, float] = {}
        self.done_units = 0.0
        self._shown: Chunk | None = None
        self._running: tuple[Chunk, float] | None = None  # chunk, perf_counter at its start
        self._steps_done = 0
        self._t0 = time.perf_counter()
        self._busy = 0.0  # summed chunk wall times (> elapsed when an executor runs chunks concurrently)

    def __enter__(self) -> RichProgress:
        self.bar.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.bar.__exit__(*exc)

    def _fields(self, part: str) -> dict[str, str]:
        done = sum(1 for v in self.cells_left.values() if v == 0)
        running = None
        if self._running is not None and self._steps_done:
            ch, t = self._running
            running = (cost.part(ch), cost.units(ch) * self._steps_done / ch.cell.steps, time.perf_counter() - t)
        left = dict(self.left)
        if running is not None:
            left[running[0]] -= running[1]
        eta = self.rates.remaining_s(left, running)
        elapsed = time.perf_counter() - self._t0
        concurrency = max(1.0, self._busy / elapsed) if elapsed > 0 else 1.0
        eta_text = "ETA -:--:--" if eta is None else f"ETA {hms(eta / concurrency)}"
        return {"extra": f"cells {done}/{len(self.cells_left)}  {part}", "eta": eta_text}

    def rejected(self, items: list[str]) -> None:
        self.bar.console.print(f"redoing {len(items)} stored chunk{'s' if len(items) > 1 else ''} that failed "
                               "verification:", highlight=False)
        for item in items:
            self.bar.console.print(f"  {item}", highlight=False)

    def start(self, plan: Plan, done: list[Chunk], pending: list[Chunk]) -> None:
        self.cells_left = {c.id: 0 for c in plan.cells}
        for ch in pending:
            self.cells_left[ch.cell.id] += 1
        self.left = cost.units_by_part(pending)
        self.done_units = sum(cost.units(ch) for ch in done)
        total = self.done_units + sum(self.left.values())
        self.unit = max(1.0, total / 10_000)  # the bar counts in short numbers
        first = cost.part(pending[0]) if pending else "done"
        self.total = self.bar.add_task("all cells", total=total / self.unit, completed=self.done_units / self.unit,
                                       show_count=False, **self._fields(first))

    def chunk_started(self, chunk: Chunk) -> None:
        self._running = (chunk, time.perf_counter())
        self._steps_done = 0

    def steps(self, chunk: Chunk, k: int) -> None:
        # The chunk bar appears with the first step report (Ray tasks report none, only completion).
        if self._shown is not chunk:
            if self.current is not None:
                self.bar.remove_task(self.current)
            reps = f"reps {chunk.start}-{chunk.stop - 1}"
            self.current = self.bar.add_task(f"{chunk.cell.id} {reps}", total=chunk.cell.steps,
                                             extra=f"of {chunk.cell.steps} steps", eta="", log=False)
            self._shown = chunk
            if self._running is None or self._running[0] is not chunk:
                self.chunk_started(chunk)
        self._steps_done += k
        self.bar.advance(self.current, k)
        frac = self._steps_done / chunk.cell.steps
        self.bar.update(self.total, completed=(self.done_units + frac * cost.units(chunk)) / self.unit,
                        **self._fields(cost.part(chunk)))

    def chunk_done(self, chunk: Chunk, wall_s: float) -> None:
        # Set, not advance: executors without step callbacks (Ray) move the overall bar only here.
        u = cost.units(chunk)
        self.rates.add(cost.part(chunk), u, wall_s)
        self._busy += wall_s
        self.left[cost.part(chunk)] -= u
        self.done_units += u
        self.cells_left[chunk.cell.id] -= 1
        if self._running is not None and self._running[0] is chunk:
            self._running = None
        self.bar.update(self.total, completed=self.done_units / self.unit, **self._fields(cost.part(chunk)))


def make_executor(executor: str, address: str | None, threads: int | None, cpus_per_task: int):
    from swarmwall.experiments.executors import LocalExecutor, RayExecutor, import_ray

    if threads is not None and not 1 <= threads <= MAX_THREADS:
        raise UserError(f"--threads must be in 1..{MAX_THREADS}")
    if not 1 <= cpus_per_task <= MAX_THREADS:
        raise UserError(f"--cpus-per-task must be in 1..{MAX_THREADS}")
    if executor == "local":
        if address is not None:
            raise UserError("--address is for --executor ray")
        return LocalExecutor(threads)
    if executor == "ray":
        import_ray()
        return RayExecutor(address, cpus_per_task)
    raise UserError(f"unknown executor {executor!r} (known: local, ray)")


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def reproduce(
        out: Annotated[Path, typer.Option("--out", "-o", help="output directory")],
        reps: Annotated[int | None, typer.Option(help="replications per grid cell (default 100)")] = None,
        steps: Annotated[int | None, typer.Option(help="steps per replication (default 5000)")] = None,
        quick: Annotated[bool, typer.Option("--quick", help=f"{QUICK_REPS} reps, {QUICK_STEPS} steps, "
                                            f"sweep step {QUICK_SWEEP_STEP}")] = False,
        executor: Annotated[str, typer.Option(help="local or ray")] = "local",
        address: Annotated[str | None, typer.Option(help="Ray cluster address (default: start one)")] = None,
        controllers: Annotated[str | None, typer.Option(help="subset of sm,rl,crw")] = None,
        cases: Annotated[str | None, typer.Option(help="subset of the layouts 1,2,3,4,5 (numbers or names)")] = None,
        timers: Annotated[str | None, typer.Option(help="walling timers, s (default 0,3)")] = None,
        sweep_step: Annotated[int | None, typer.Option(help="sweep robots 10..100 in this step; 0 = no sweep "
                                                       "(default 10)")] = None,
        chunk_reps: Annotated[int, typer.Option(help="replications per chunk (the unit of resume / Ray "
                                                "tasks)")] = 25,
        policy: PolicyOpt = None,
        precision: PrecisionOpt = None,
        seed: Annotated[int | None, typer.Option(help="master seed")] = None,
        threads: Annotated[int | None, typer.Option(help="numba + torch threads, local executor "
                                                           "(default: all cores)")] = None,
        cpus_per_task: Annotated[int, typer.Option(help="CPUs per Ray task")] = 1,
        band: Annotated[str, typer.Option(help="figure band: minmax or p5-95")] = "minmax",
        force: Annotated[bool, typer.Option("--force", help="replace results of another config in OUT")] = False,
        figures: Annotated[bool, typer.Option("--figures/--no-figures", help="draw figures and report")] = True,
        publish: Annotated[str | None, typer.Option(help="then copy the report, figures (PNG) and manifest of "
                                                     "the finished run into this directory, e.g. "
                                                     "docs/results/paper")] = None,
        config: ConfigOpt = None,
        set_: SetOpt = None,
    ) -> None:
        """Run the paper's grid (cases 1-5 x sm/rl x timer 0/3 s + crw) and swarm-size sweep into OUT,
        resumably; then draw the figures and write report.md / report.html."""
        base = build_config(config, set_, run__seed=seed, controller__policy=policy, controller__precision=precision)
        if quick:
            reps = QUICK_REPS if reps is None else reps
            steps = QUICK_STEPS if steps is None else steps
            sweep_step = QUICK_SWEEP_STEP if sweep_step is None else sweep_step
        sweep_step = 10 if sweep_step is None else sweep_step
        if sweep_step < 0:
            raise UserError("--sweep-step must be >= 0")
        if band not in ("minmax", "p5-95"):
            raise UserError("--band must be minmax or p5-95")
        if publish is not None and not figures:
            raise UserError("--publish needs the figures and the report: drop --no-figures")
        if publish is not None:
            if not publish.strip():
                raise UserError("--publish is empty; name the directory to publish into")
            publish_dir = Path(publish)
            if publish_dir.resolve() == out.resolve():
                raise UserError("--publish must name another directory than --out")
            from swarmwall.experiments.publish import check_destination

            check_destination(publish_dir)  # refused now, not after the run
        plan = build_plan(
            base, controllers=option_list(controllers, str, "controllers") or DEFAULT_CONTROLLERS,
            cases=option_list(cases, case_number, "cases") or PAPER_CASES,
            timers=option_list(timers, float, "timers") or PAPER_TIMERS,
            n_reps=reps, steps=steps, sweep=sweep_sizes(sweep_step) if sweep_step else None,
            chunk_reps=chunk_reps)
        ex = make_executor(executor, address, threads, cpus_per_task)
        claim_output_dir(out, "reproduce", force)
        console = status_console()
        runner = _runner.Runner(out, plan, force=force)
        t0 = time.perf_counter()
        with RichProgress(console) as prog:
            manifest = runner.run(ex, prog)
        wall = time.perf_counter() - t0
        console.print(f"simulated in {wall:.1f} s; results in {out}")
        for key, secs in sorted(manifest["wall_time_by_kind_controller_s"].items()):
            console.print(f"  {key:<12} {secs:8.1f} s")
        if figures:
            from swarmwall.experiments.report import write_report
            from swarmwall.viz.figures import FORMATS, make_figures

            t1 = time.perf_counter()
            # --quick is a first look: PNG only (the report embeds PNGs); PDFs are for print.
            paths = make_figures(out, band=band, formats=("png",) if quick else FORMATS)
            rep = write_report(out)
            console.print(f"{len(paths)} figure files in {out / 'figures'}; report: {rep} "
                          f"({time.perf_counter() - t1:.1f} s)")
        if publish is not None:
            from swarmwall.experiments.publish import publish as publish_run

            written = publish_run(out, publish_dir)
            console.print(f"published {len(written)} files into {publish_dir}")
