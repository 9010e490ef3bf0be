"""One training run directory: train (fresh or resumed), then its learning-curve figure and manifest.

``train_run`` is the single-run trainer that both ``swarmwall train --out DIR`` and the multi-seed
``train --seeds`` (``experiments.seed_runs``) call, so a seed's directory is exactly what a single
run writes: checkpoint.pt, policy.pt, learning_curve.csv/.png, eval.csv and manifest.json.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pydantic import Field, StrictBool, StrictInt, model_validator

from swarmwall import records
from swarmwall.config import Config, ConfigError, validate
from swarmwall.errors import ExperimentError, RecordError, UserError
from swarmwall.io import atomic_write_bytes, git_commit, versions, write_json
from swarmwall.records import Record
from swarmwall.rl.checkpoint import CHECKPOINT_FORMAT, CHECKPOINT_NAME, load, stored_config, stored_count, valid_config
from swarmwall.rl.train import TrainingProgress, train

MANIFEST_NAME = "manifest.json"


def curve_figure(curve: list[dict], evals: list[dict], path: Path) -> None:
    """Learning curve: episode return, coverage and mixing (training episodes, epsilon-greedy) and
    the greedy evaluations against the SM."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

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
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def load_resume(run: Path, steps: int | None = None) -> tuple[Config, dict]:
    """The config (``steps``, if given, extends rl.total_steps) and checkpoint of the run in ``run``
    (a directory or its checkpoint file). A checkpoint from before ``rl.update`` existed was
    trained with torch autograd and continues with it, so that its run stays exact; one from before
    ``rl.eval_precision`` evaluated with the fp32 torch network and goes on doing so."""
    path = run / CHECKPOINT_NAME if run.is_dir() else run
    ckpt = load(path, CHECKPOINT_FORMAT)
    cfg = valid_config(stored_config(ckpt, path), path, {"rl": {"update": "autograd", "eval_precision": "fp32"}})
    if steps is not None:
        try:
            cfg = cfg.replace(**{"rl.total_steps": steps})
        except ConfigError as err:
            raise UserError(f"--steps {steps}: {err}") from None
    at = stored_count(ckpt, "step", path, section="counters")
    if at > cfg.rl.total_steps:
        raise UserError(f"the checkpoint is at step {at}, past --steps {cfg.rl.total_steps}")
    return cfg, ckpt


class RunManifest(Record):
    """What a reader of a run directory's ``manifest.json`` relies on (other keys are kept as stored)."""

    config: dict[str, Any]
    finished: StrictBool
    steps: StrictInt = Field(ge=0)
    total_steps: StrictInt = Field(ge=1)
    wall_time_s: float | None = Field(None, ge=0)

    @model_validator(mode="after")
    def _consistent(self) -> RunManifest:
        if self.steps > self.total_steps:
            raise ValueError(f"steps {self.steps} is past total_steps {self.total_steps}")
        if self.finished and self.wall_time_s is None:
            raise ValueError("a finished run without wall_time_s")
        return self


def read_manifest(path: Path) -> dict:
    """The manifest.json of a run directory (``manifest`` or ``in_progress_manifest``), read through
    the typed reader (``swarmwall.records``, :class:`RunManifest`), its ``config`` validated (a
    ``Config`` in the result). Anything else is an ExperimentError naming the file."""
    hint = " (damaged or foreign manifest; remove it to continue the run from its checkpoint, or choose another --out)"
    try:
        data = records.load_json(path)
        if data is None:
            raise RecordError(f"{path}: missing")
        records.parse(RunManifest, data, str(path))
        return {**data, "config": validate(data["config"])}
    except RecordError as err:
        raise ExperimentError(f"{err}{hint}") from None
    except ConfigError as err:
        raise ExperimentError(f"{path}: its config is not valid: {err}{hint}") from None


def _identity(cfg: Config, steps: int) -> dict:
    """What every manifest of a run says first: the run, the code, and how far it is."""
    return {"command": "train", "config": cfg.to_dict(), "seed": cfg.run.seed, "git_commit": git_commit(),
            "versions": versions(), "steps": steps, "total_steps": cfg.rl.total_steps}


def manifest(cfg: Config, res: dict) -> dict:
    """manifest.json of a run: config, seed, commit, steps, wall time, both curves, final evaluation
    and the reproduction check."""
    return {
        **_identity(cfg, res["step"]), "finished": res["finished"], "wall_time_s": round(res["wall_s"], 1),
        "steps_per_s": round(res["step"] / max(res["wall_s"], 1e-9), 1),
        "steps_per_s_note": "training steps per second of training wall time (periodic evaluations included)",
        "learning_curve_file": "learning_curve.csv", "eval_curve_file": "eval.csv",
        "learning_curve": res["curve"], "eval_curve": res["evals"],
        "eval_protocol": {"cases": cfg.rl.cases, "reps": list(range(cfg.rl.eval_reps)), "seed": cfg.run.seed,
                          "steps": cfg.rl.eval_steps, "timer_s": cfg.controller.timer_s,
                          "policy": f"greedy, load_policy precision={cfg.rl.eval_precision!r}",
                          "metric": "mean over steps 1..T and reps"},
        "final_eval": {"rl": res.get("final_eval"), "sm": res["sm_eval"]},
        "check": res.get("check"),
    }


def in_progress_manifest(cfg: Config, start: int) -> dict:
    """manifest.json of a run while it trains (rewritten by ``manifest`` when training stops): its
    config, and that policy.pt and the curves are those of its latest checkpoint."""
    return {
        **_identity(cfg, start), "finished": False, "in_progress": True,
        "note": f"training from step {start} to {cfg.rl.total_steps}: policy.pt, learning_curve.csv and eval.csv "
                "are those of the latest checkpoint; this manifest is rewritten when training stops",
    }


def train_run(cfg: Config, out: Path, resume: dict | None = None, stop_after: int | None = None,
              on_progress: Callable[[TrainingProgress], None] | None = None,
              log: Callable[[str], None] = lambda s: None) -> dict:
    """Train ``cfg`` into ``out`` (continuing ``resume``, a loaded checkpoint, if given) for at most
    ``stop_after`` steps, then write learning_curve.png (not after a signal) and manifest.json.
    Returns the manifest with ``interrupted`` (stopped by a signal) and ``session_steps_per_s``
    (training steps per second of this call's training time, the final evaluation excluded) added
    (not stored)."""
    start = int(resume["counters"]["step"]) if resume is not None else 0
    start_wall = float(resume["counters"]["wall_s"]) if resume is not None else 0.0
    if start < cfg.rl.total_steps and stop_after != 0:
        # From the first checkpoint on, policy.pt and the curves move past what an earlier manifest (say, of
        # the finished shorter run being extended) describes, and a reader must not take them for it.
        write_json(out / MANIFEST_NAME, in_progress_manifest(cfg, start))
    res = train(cfg, out, resume=resume, stop_after=stop_after, on_progress=on_progress, log=log)
    if res["curve"] and not res["interrupted"]:  # a signal means stop now: the figure waits for the rerun
        curve_figure(res["curve"], res["evals"], out / "learning_curve.png")
    m = manifest(cfg, res)
    write_json(out / MANIFEST_NAME, m)
    return {**m, "interrupted": res["interrupted"],
            "session_steps_per_s": (res["step"] - start) / max(res["wall_s"] - start_wall, 1e-9)}
