"""``swarmwall train``: CTDE DQN for the RL-FSM hybrid (see docs/rl.md)."""

from __future__ import annotations

import math
import time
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
from swarmwall.config import ConfigError, validate

MANIFEST_NAME = "manifest.json"


def curve_figure(curve: list[dict], evals: list[dict], path: Path) -> None:
    """Learning curve: episode return, coverage and mixing (training episodes, epsilon-greedy) and
    the greedy evaluations against the SM."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from swarmwall.io import atomic_write_bytes

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    steps = np.array([r["step"] for r in curve])
    cases = np.array([str(r["case"]) for r in curve])
    for ax, key, label in zip(axes, ("return", "coverage", "mixing"),
                              ("episode return (mean per robot)", "coverage % ((A+B)/2)", "mixing %"), strict=True):
        vals = np.array([r[key] for r in curve], float) * (100 if key != "return" else 1)
        # The layout drawn for an episode dominates its numbers, so each case gets its own series.
        for j, case in enumerate(sorted(set(cases))):
            sel = cases == case
            ax.plot(steps[sel], vals[sel], ".", ms=2.5, alpha=0.35, color=f"C{j}")
            w = max(1, int(sel.sum()) // 15)
            if sel.sum() >= 2 * w and w > 1:
                ax.plot(steps[sel][w - 1:], np.convolve(vals[sel], np.ones(w) / w, "valid"), color=f"C{j}", lw=1.2,
                        label=f"case {case} (running mean of {w})")
            else:
                ax.plot(steps[sel], vals[sel], color=f"C{j}", lw=0.8, label=f"case {case}")
        if key != "return" and evals:
            es = [e["step"] for e in evals]
            ax.plot(es, [100 * e[f"rl_{key}"] for e in evals], "o-", color="k", label="RL greedy eval (5 cases)")
            if f"sm_{key}" in evals[0]:
                ax.axhline(100 * evals[0][f"sm_{key}"], color="k", ls="--", lw=1, label="SM eval (5 cases)")
        ax.set_xlabel("training step")
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=6)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def train(
        out: Annotated[Path | None, typer.Option("--out", "-o", help="run directory (default: --resume's)")] = None,
        resume: Annotated[Path | None, typer.Option(help="continue the run in this directory")] = None,
        steps: Annotated[int | None, typer.Option(help="total training steps (rl.total_steps)")] = None,
        stop_after: Annotated[int | None, typer.Option(help="stop (checkpointed) after N steps; 0: export")] = None,
        seed: Annotated[int | None, typer.Option(help="master seed")] = None,
        timer: Annotated[float | None, typer.Option(help="walling timer, seconds")] = None,
        quiet: Annotated[bool, typer.Option("--quiet", help="log lines instead of a progress bar")] = False,
        force: Annotated[bool, typer.Option("--force", help="write into a non-empty directory that holds "
                                            "something else")] = False,
        seeds: Annotated[str | None, typer.Option(help="train one run per seed in OUT/seed-N, e.g. 0-4 "
                                                  "(rerun to continue interrupted seeds)")] = None,
        executor: Annotated[str, typer.Option(help="with --seeds: local (one process per core) or ray")] = "local",
        jobs: Annotated[int | None, typer.Option(help="with --seeds, local: seeds at a time (default: cores)")] = None,
        address: Annotated[str | None, typer.Option(help="with --seeds, ray: cluster address")] = None,
        config: ConfigOpt = None,
        set_: SetOpt = None,
    ) -> None:
        """Train the shared Q-network (checkpoint.pt, policy.pt, learning curve, manifest.json in --out)."""
        from swarmwall.rl import require_torch

        require_torch()
        if seeds is not None:
            _train_seeds(out, resume, seed, seeds, executor, jobs, address, steps, stop_after, timer, config, set_)
            return
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        from swarmwall.io import git_commit, versions, write_json
        from swarmwall.rl.checkpoint import (
            CHECKPOINT_FORMAT,
            CHECKPOINT_NAME,
            CheckpointError,
            load,
            stored_config,
            stored_count,
        )
        from swarmwall.rl.train import train as run_training

        if stop_after is not None and stop_after < 0:
            raise UserError("--stop-after must be >= 0 (0: only export policy.pt and manifest.json)")
        if resume is None and out is None:
            raise UserError("give --out DIR (or --resume DIR)")
        ckpt = path = None
        if resume is not None:
            if config is not None or set_ or seed is not None or timer is not None:
                raise UserError("--resume continues with the checkpoint's config; drop --config/--set/--seed/--timer")
            path = resume / CHECKPOINT_NAME if resume.is_dir() else resume
            ckpt = load(path, CHECKPOINT_FORMAT)
            data = stored_config(ckpt, path)
            try:
                cfg = validate(data)
                if steps is not None:
                    cfg = cfg.replace(**{"rl.total_steps": steps})
            except ConfigError as err:
                raise CheckpointError(f"{path}: its stored config is not valid: {err}") from None
            at = stored_count(ckpt, "step", path, section="counters")
            if at > cfg.rl.total_steps:
                raise UserError(f"the checkpoint is at step {at}, past --steps {cfg.rl.total_steps}")
            out = out or (resume if resume.is_dir() else resume.parent)
        else:
            cfg = build_config(config, set_, rl__total_steps=steps, run__seed=seed, controller__timer_s=timer)
            if (out / CHECKPOINT_NAME).exists():
                raise UserError(f"{out} already holds a training run; continue it with --resume {out}")
        from swarmwall import budget

        budget.check_training(cfg)
        claim_output_dir(out, "train", force or resume is not None)
        console = Console(stderr=True)
        start = at if ckpt is not None else 0
        t0 = time.perf_counter()
        with Progress(TextColumn("[bold]train"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                      TextColumn("{task.description}"), TimeElapsedColumn(), TimeRemainingColumn(),
                      console=console, disable=quiet) as bar:
            task = bar.add_task("", total=cfg.rl.total_steps, completed=start)

            def show(pr) -> None:
                desc = (f"eps {pr.epsilon:.3f} loss {_f(pr.loss, 4)} return {_f(pr.ret, 1)} "
                        f"cov {_f(100 * pr.coverage, 1)}% mix {_f(100 * pr.mixing, 1)}% {pr.steps_per_s:.0f} st/s")
                bar.update(task, completed=pr.step, description=desc)
                if quiet and pr.step % 5000 == 0:  # a plain log line for runs under nohup
                    console.print(f"step {pr.step}/{cfg.rl.total_steps} {desc}", highlight=False)

            try:
                res = run_training(cfg, out, resume=ckpt, stop_after=stop_after, on_progress=show,
                                   log=lambda s: console.print(s, highlight=False))
            except CheckpointError as err:
                raise CheckpointError(f"{path}: {err}") from None
        session_wall = time.perf_counter() - t0
        curve_figure(res["curve"], res["evals"], out / "learning_curve.png") if res["curve"] else None
        manifest = {
            "command": "train", "config": cfg.to_dict(), "seed": cfg.run.seed, "git_commit": git_commit(),
            "versions": versions(), "steps": res["step"], "total_steps": cfg.rl.total_steps,
            "finished": res["finished"], "wall_time_s": round(res["wall_s"], 1),
            "steps_per_s": round(res["step"] / max(res["wall_s"], 1e-9), 1),
            "steps_per_s_note": "training steps per second of training wall time (periodic evaluations included)",
            "learning_curve_file": "learning_curve.csv", "eval_curve_file": "eval.csv",
            "learning_curve": res["curve"], "eval_curve": res["evals"],
            "eval_protocol": {"cases": cfg.rl.cases, "reps": list(range(cfg.rl.eval_reps)), "seed": cfg.run.seed,
                              "steps": cfg.rl.eval_steps, "timer_s": cfg.controller.timer_s,
                              "policy": "greedy, the folded fp32 torch network (load_policy precision=\"fp32\")",
                              "metric": "mean over steps 1..T and reps"},
            "final_eval": {"rl": res.get("final_eval"), "sm": res["sm_eval"]},
            "check": res.get("check"),
        }
        write_json(out / MANIFEST_NAME, manifest)
        state = "finished" if res["finished"] else ("interrupted" if res["interrupted"] else "stopped")
        rate = (res["step"] - start) / max(session_wall, 1e-9)
        console.print(f"{state} at step {res['step']}/{cfg.rl.total_steps} ({res['wall_s']:.0f} s of training in "
                      f"total, {rate:.1f} steps/s this session); run in {out}")
        if res["interrupted"]:
            raise typer.Exit(130)


def _train_seeds(out, resume, seed, seeds, executor, jobs, address, steps, stop_after, timer, config, set_) -> None:
    from swarmwall.rl.seeds import parse_seeds, seed_dir, train_seeds

    if out is None or resume is not None or seed is not None:
        raise UserError("--seeds trains OUT/seed-N for each seed: give --out DIR, not --resume or --seed")
    if jobs is not None and jobs < 1:
        raise UserError("--jobs must be >= 1")
    args = [*(["--config", str(config)] if config is not None else []),
            *(x for s in (set_ or []) for x in ("--set", s)),
            *(["--timer", str(timer)] if timer is not None else [])]
    chosen = parse_seeds(seeds)
    build_config(config, set_, controller__timer_s=timer)  # bad config: one line now, not once per seed
    ensure_writable_dir(out)
    codes = train_seeds(out, chosen, args, steps=steps, stop_after=stop_after, executor=executor, jobs=jobs,
                        address=address, log=typer.echo)
    failed = [s for s, c in codes.items() if c not in (0, 130)]
    for s, c in codes.items():
        typer.echo(f"seed {s}: {'ok' if c == 0 else ('interrupted' if c == 130 else f'failed (exit {c})')}"
                   f" -> {seed_dir(out, s)}")
    if failed:
        raise UserError(f"seed(s) {', '.join(map(str, failed))} failed; see their directories, rerun to continue")


def _f(v: float, nd: int) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{nd}f}"
