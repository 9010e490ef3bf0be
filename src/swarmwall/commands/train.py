"""``swarmwall train``: CTDE DQN for the RL-FSM hybrid (see docs/rl.md); ``--seeds`` trains one run
per seed (``experiments.seed_runs``)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from swarmwall.commands.common import (
    ConfigOpt,
    SetOpt,
    UserError,
    build_config,
    claim_output_dir,
    ensure_writable_dir,
    guarded,
)
from swarmwall.commands.progress import progress_bar, status_console


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def train(
        out: Annotated[Path | None, typer.Option("--out", "-o", help="run directory (default: --resume's)")] = None,
        resume: Annotated[Path | None, typer.Option(help="continue the run in this directory")] = None,
        steps: Annotated[int | None, typer.Option(help="total training steps (rl.total_steps)")] = None,
        stop_after: Annotated[int | None, typer.Option(help="stop (checkpointed) after N steps; 0: export")] = None,
        seed: Annotated[int | None, typer.Option(help="master seed")] = None,
        seeds: Annotated[str | None, typer.Option(
            help="train one run per seed into --out/seed-N, e.g. 0-4 or 0,2,5; rerun to resume")] = None,
        executor: Annotated[str, typer.Option(help="--seeds: local (one process per core) or ray")] = "local",
        jobs: Annotated[int | None, typer.Option(help="--seeds, local: processes at once (default: cores)")] = None,
        address: Annotated[str | None, typer.Option(help="--seeds, ray: cluster address (default: local)")] = None,
        timer: Annotated[float | None, typer.Option(help="walling timer, seconds")] = None,
        quiet: Annotated[bool, typer.Option("--quiet", help="log lines instead of a progress bar")] = False,
        force: Annotated[bool, typer.Option("--force", help="write into a non-empty directory that holds "
                                            "something else")] = False,
        config: ConfigOpt = None,
        set_: SetOpt = None,
    ) -> None:
        """Train the shared Q-network (checkpoint.pt, policy.pt, learning curve, manifest.json in --out)."""
        from swarmwall.rl import require_torch

        require_torch()
        if stop_after is not None and stop_after < 0:
            raise UserError("--stop-after must be >= 0 (0: only export policy.pt and manifest.json)")
        if seeds is not None:
            if resume is not None or seed is not None:
                raise UserError("--seeds trains (and resumes) every seed in --out; drop --resume/--seed")
            if out is None:
                raise UserError("--seeds needs --out DIR")
            if jobs is not None and jobs < 1:
                raise UserError("--jobs must be >= 1")
            cfg = build_config(config, set_, rl__total_steps=steps, controller__timer_s=timer)
            _train_seeds(cfg, seeds, out, executor, jobs, stop_after, address, force)
            return
        _train_one(out, resume, steps, stop_after, seed, timer, quiet, force, config, set_)


def _train_seeds(cfg, seeds: str, out: Path, executor: str, jobs, stop_after, address, force: bool) -> None:
    import os

    from swarmwall import budget
    from swarmwall.experiments.seed_runs import LOG_NAME, SEED_DIR_RE, parse_seeds, seed_dir, train_seeds
    from swarmwall.io import LOCK_NAME
    from swarmwall.rl.checkpoint import CHECKPOINT_NAME

    chosen = parse_seeds(seeds)
    parallel = 1 if executor != "local" else (jobs or os.cpu_count() or 1)
    budget.check_training(cfg, runs=len(chosen), parallel=parallel)
    # the root holds seed-N directories only; anything else there is judged as any train --out
    if out.is_dir() and any(p.name != LOCK_NAME and not (SEED_DIR_RE.match(p.name) and p.is_dir())
                            for p in out.iterdir()):
        claim_output_dir(out, "train --seeds", force)
    ensure_writable_dir(out)
    for s in chosen:  # a seed directory with a checkpoint is a run of its own, checked against the config
        if not (seed_dir(out, s) / CHECKPOINT_NAME).is_file():
            claim_output_dir(seed_dir(out, s), "train", force)
    typer.echo(f"training seeds {', '.join(map(str, chosen))} into {out}/seed-N ({executor}); progress in "
               f"{out}/seed-N/{LOG_NAME}", err=True)

    def done(s: dict) -> None:
        what = "already finished" if s["status"] == "finished" else ("finished" if s["finished"] else "stopped")
        rate = "" if s["steps_per_s"] is None else f", {s['steps_per_s']:.1f} steps/s this session"
        typer.echo(f"seed {s['seed']}: {what} at step {s['steps']} ({s['wall_time_s']:.0f} s of training{rate})",
                   err=True)

    with _SeedsProgress([seed_dir(out, s) for s in chosen], cfg.rl.total_steps):
        results = train_seeds(cfg, chosen, out, executor, jobs, stop_after, address, on_done=done)
    if any(r.get("interrupted") for r in results):
        raise typer.Exit(130)


class _SeedsProgress:
    """The progress of ``train --seeds`` as a whole: a thread reads each seed's ``train.log`` every
    ``POLL_S`` seconds (``seed_runs.logged_step``) and shows the steps of all seeds together, as a
    live bar on a terminal or a plain line every 5% or minute in a log."""

    POLL_S = 2.0

    def __init__(self, dirs: list[Path], steps_per_seed: int):
        import threading

        from rich.progress import BarColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        self.dirs = dirs
        self.total = steps_per_seed * len(dirs)
        self.bar = progress_bar(TextColumn("[bold]{task.description}"), BarColumn(),
                                TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
                                TimeRemainingColumn(), console=status_console())
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._poll, name="train-seeds-progress", daemon=True)

    def _done(self) -> int:
        from swarmwall.experiments.seed_runs import logged_step

        return sum(logged_step(d) for d in self.dirs)

    def _poll(self) -> None:
        while not self.stop.wait(self.POLL_S):
            self.bar.update(self.task, completed=self._done())

    def __enter__(self) -> _SeedsProgress:
        self.bar.__enter__()
        self.task = self.bar.add_task(f"train --seeds ({len(self.dirs)} seeds)", total=self.total,
                                      completed=self._done())
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self.thread.join()
        self.bar.update(self.task, completed=self._done())
        self.bar.__exit__(*exc)


def _train_one(out, resume, steps, stop_after, seed, timer, quiet, force, config, set_) -> None:
    from swarmwall import budget
    from swarmwall.io import dir_lock

    if resume is None and out is None:
        raise UserError("give --out DIR (or --resume DIR)")
    if resume is not None and (config is not None or set_ or seed is not None or timer is not None):
        raise UserError("--resume continues with the checkpoint's config; drop --config/--set/--seed/--timer")
    if resume is not None and not resume.exists():
        raise UserError(f"--resume {resume}: no such file or directory")
    out = out or (resume if resume.is_dir() else resume.parent)
    cfg = None if resume is not None else build_config(config, set_, rl__total_steps=steps, run__seed=seed,
                                                       controller__timer_s=timer)
    if cfg is not None:  # a request that cannot fit creates nothing
        budget.check_training(cfg)
    claim_output_dir(out, "train", force or resume is not None)  # before the lock writes its file there
    # held from before the checkpoint is read until the manifest is written: a second trainer on the
    # same directory would overwrite this one's checkpoints with its own
    with dir_lock(out, "training"):
        _train_locked(out, cfg, resume, steps, stop_after, quiet)


def _train_locked(out, cfg, resume, steps, stop_after, quiet) -> None:
    """Train ``cfg`` into ``out``, or (``cfg`` None) continue the run of ``resume`` for ``steps``."""
    from rich.progress import BarColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from swarmwall import budget
    from swarmwall.rl.checkpoint import CHECKPOINT_NAME, CheckpointError
    from swarmwall.rl.run_dir import load_resume, train_run

    ckpt = None
    if resume is not None:
        cfg, ckpt = load_resume(resume, steps)
    elif (out / CHECKPOINT_NAME).exists():
        raise UserError(f"{out} already holds a training run; continue it with --resume {out}")
    budget.check_training(cfg)
    console = status_console()
    start = int(ckpt["counters"]["step"]) if ckpt is not None else 0
    with progress_bar(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                      TextColumn("{task.fields[extra]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                      console=console, disable=quiet) as bar:
        task = bar.add_task("train", total=cfg.rl.total_steps, completed=start, extra="")

        def show(pr) -> None:
            desc = (f"eps {pr.epsilon:.3f} loss {_f(pr.loss, 4)} return {_f(pr.ret, 1)} "
                    f"cov {_f(100 * pr.coverage, 1)}% mix {_f(100 * pr.mixing, 1)}% {pr.steps_per_s:.0f} st/s")
            bar.update(task, completed=pr.step, extra=desc)
            if quiet and pr.step % 5000 == 0:  # a plain log line for runs under nohup
                console.print(f"step {pr.step}/{cfg.rl.total_steps} {desc}", highlight=False)

        try:
            m = train_run(cfg, out, resume=ckpt, stop_after=stop_after, on_progress=show,
                          log=lambda s: console.print(s, highlight=False))
        except CheckpointError as err:
            if resume is None:
                raise
            raise CheckpointError(f"{resume / CHECKPOINT_NAME if resume.is_dir() else resume}: {err}") from None
    state = "finished" if m["finished"] else ("interrupted" if m["interrupted"] else "stopped")
    console.print(f"{state} at step {m['steps']}/{cfg.rl.total_steps} ({m['wall_time_s']:.0f} s of training in "
                  f"total, {m['session_steps_per_s']:.1f} steps/s this session); run in {out}")
    if m["interrupted"]:
        raise typer.Exit(130)


def _f(v: float, nd: int) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{nd}f}"
