"""Multi-seed training: one run per seed in ROOT/seed-N, each the single-run trainer's directory.

``train_seeds`` trains every seed that is not finished yet: a seed directory without a checkpoint
starts fresh, one with a checkpoint resumes it exactly (``rl.run_dir.train_run``), and one whose
manifest says finished is skipped, so rerunning the same command continues where it stopped. A
seed's run depends only on its config (``run.seed`` = the seed), never on which process or
executor ran it, so the local pool and Ray give identical files.

Executors: ``local`` runs one process per seed at a time, at most ``jobs`` (default: the cores)
at once, each with one numba and one torch thread (a 60-robot world and a 64-sample update are far
too small to split, docs/rl.md); ``ray`` submits one task of one CPU per seed.

A seed directory is locked (``io.dir_lock``) while it trains, so a second command on the same
directory stops with an error instead of writing the same checkpoint; a local worker whose parent
dies (SIGTERM or SIGKILL to ``train --seeds``) stops its seed, checkpointed, rather than training on
unseen.
"""

from __future__ import annotations

import json
import os
import re
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

from swarmwall import runtime
from swarmwall.config import Config, validate
from swarmwall.errors import UserError
from swarmwall.io import dir_lock

SEED_DIR = "seed-{}"
_SEED_DIR_RE = re.compile(r"^seed-(\d+)$")
LOG_NAME = "train.log"
LOG_EVERY = 5000


def parse_seeds(text: str) -> tuple[int, ...]:
    """Seeds of ``--seeds``: ranges and lists, e.g. "0-4", "0,2,5", "0-2,7" (sorted, unique)."""
    seeds: set[int] = set()
    for part in (p.strip() for p in str(text).split(",")):
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not m:
            raise UserError(f"--seeds expects seeds like 0-4 or 0,2,5, got {text!r}")
        lo, hi = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
        if hi < lo:
            raise UserError(f"--seeds: empty range {part!r}")
        seeds.update(range(lo, hi + 1))
    return tuple(sorted(seeds))


def seed_dir(root: Path, seed: int) -> Path:
    return Path(root) / SEED_DIR.format(seed)


def seed_dirs(root: Path) -> dict[int, Path]:
    """The seed-N directories of ``root`` that hold a policy or checkpoint, by seed."""
    from swarmwall.rl.checkpoint import CHECKPOINT_NAME, POLICY_NAME

    root = Path(root)
    out = {}
    if root.is_dir():
        for d in root.iterdir():
            m = _SEED_DIR_RE.match(d.name)
            if m and d.is_dir() and ((d / POLICY_NAME).is_file() or (d / CHECKPOINT_NAME).is_file()):
                out[int(m.group(1))] = d
    return dict(sorted(out.items()))


def seed_config(cfg: Config, seed: int) -> Config:
    return cfg.replace(**{"run.seed": seed})


def _same_run(a: Config, b: Config) -> bool:
    """Whether two configs describe the same run, up to its length (``--steps`` may extend it)."""
    return a.replace(**{"rl.total_steps": 1}).digest() == b.replace(**{"rl.total_steps": 1}).digest()


def seed_status(cfg: Config, out: Path) -> str:
    """"new", "partial" or "finished" for the run of ``cfg`` in ``out``; a UserError if ``out``
    holds a run of another config."""
    from swarmwall.rl.checkpoint import CHECKPOINT_NAME, POLICY_NAME
    from swarmwall.rl.run_dir import MANIFEST_NAME

    has_checkpoint = (out / CHECKPOINT_NAME).is_file()
    # a finished run kept without its checkpoint (a published policy and its manifest) stays finished
    if not has_checkpoint and not (out / POLICY_NAME).is_file():
        return "new"
    m = json.loads((out / MANIFEST_NAME).read_text()) if (out / MANIFEST_NAME).is_file() else None
    if m is not None:
        if not _same_run(validate(m["config"]), cfg):
            raise UserError(f"{out} holds a run of another config; use another --out or delete it")
        if m["finished"] and m["total_steps"] == cfg.rl.total_steps:
            return "finished"
    return "partial" if has_checkpoint else "new"


def train_seed(cfg_data: dict, seed: int, out: str, stop_after: int | None = None, threads: int = 1) -> dict:
    """Train (or resume, or skip if finished) seed ``seed`` of the config ``cfg_data`` (a dict, so
    it crosses process boundaries as plain data) in ``out``; returns a summary: seed, status before,
    steps, finished, wall_time_s, steps_per_s (this session). The body of a worker process or task."""
    runtime.set_threads(numba=threads, torch=threads)
    cfg = seed_config(validate(cfg_data), seed)
    path = Path(out)
    with dir_lock(path, "training"):  # creates the directory
        return _train_locked(cfg, path, stop_after)


def _train_locked(cfg: Config, path: Path, stop_after: int | None) -> dict:
    from swarmwall.rl.run_dir import load_resume, train_run

    status = seed_status(cfg, path)
    summary = {"seed": cfg.run.seed, "dir": str(path), "status": status}
    if status == "finished":
        m = json.loads((path / "manifest.json").read_text())
        return {**summary, "steps": m["steps"], "finished": True, "wall_time_s": m["wall_time_s"],
                "steps_per_s": None}
    resume = None
    if status == "partial":
        ckpt_cfg, resume = load_resume(path, cfg.rl.total_steps)
        if not _same_run(ckpt_cfg, cfg):
            raise UserError(f"{path} holds a run of another config; use another --out or delete it")
    with open(path / LOG_NAME, "a") as logf:
        def log(line: str) -> None:
            logf.write(line + "\n")
            logf.flush()

        def progress(pr) -> None:
            if pr.step % LOG_EVERY == 0:
                log(f"step {pr.step}/{pr.total} eps {pr.epsilon:.3f} loss {pr.loss:.4f} return {pr.ret:.1f} "
                    f"coverage {pr.coverage:.3f} mixing {pr.mixing:.3f} {pr.steps_per_s:.0f} steps/s")

        m = train_run(cfg, path, resume=resume, stop_after=stop_after, on_progress=progress, log=log)
    return {**summary, "steps": m["steps"], "finished": m["finished"], "interrupted": m["interrupted"],
            "wall_time_s": m["wall_time_s"], "steps_per_s": m["session_steps_per_s"]}


def train_seeds(cfg: Config, seeds: tuple[int, ...], root: Path, executor: str = "local", jobs: int | None = None,
                stop_after: int | None = None, address: str | None = None,
                on_done: Callable[[dict], None] = lambda s: None) -> list[dict]:
    """Train every seed of ``seeds`` into ``root``/seed-N (see the module docstring); returns the
    summaries in seed order. ``jobs`` 1 trains in this process, one seed after the other."""
    return train_many([(seed_config(cfg, s), seed_dir(root, s)) for s in seeds], executor, jobs, stop_after,
                      address, on_done)


def train_many(runs: list[tuple[Config, Path]], executor: str = "local", jobs: int | None = None,
               stop_after: int | None = None, address: str | None = None,
               on_done: Callable[[dict], None] = lambda s: None) -> list[dict]:
    """Train several runs (config with its seed, directory) at once, e.g. the seeds of several
    configs in one pool; returns the summaries in the order of ``runs``."""
    for cfg, out in runs:  # a config mismatch or a busy directory stops the command before anything trains
        with dir_lock(Path(out), "training"):
            seed_status(cfg, Path(out))
    tasks = [(cfg.to_dict(), cfg.run.seed, str(out), stop_after) for cfg, out in runs]
    if executor == "ray":
        results = _run_ray(tasks, address, on_done)
    elif executor == "local":
        results = _run_local(tasks, jobs, on_done)
    else:
        raise UserError(f"--executor must be local or ray, got {executor!r}")
    order = {str(out): i for i, (_, out) in enumerate(runs)}
    return sorted(results, key=lambda r: order[r["dir"]])


def _run_local(tasks: list[tuple], jobs: int | None, on_done) -> list[dict]:
    jobs = max(1, min(len(tasks), jobs or os.cpu_count() or 1))
    results = []
    if jobs == 1:
        for task in tasks:
            results.append(train_seed(*task))
            on_done(results[-1])
        return results
    # spawn: a fresh interpreter per worker (forking a process that holds torch's and numba's thread
    # pools is unsafe)
    with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"), initializer=_stop_with_parent) as pool:
        futures = [pool.submit(train_seed, *task) for task in tasks]
        for f in as_completed(futures):
            results.append(f.result())
            on_done(results[-1])
    return results


def _stop_with_parent() -> None:
    """In a pool worker: SIGTERM itself once the process that started it is gone. The pool does not
    notice its parent's death while a task runs, and train() turns SIGTERM into a checkpointed stop."""
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="stop-with-parent", daemon=True).start()


def _run_ray(tasks: list[tuple], address: str | None, on_done) -> list[dict]:
    from swarmwall.experiments.executors import import_ray

    ray = import_ray()
    started = not ray.is_initialized()
    if started:
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as err:
            raise UserError(f"cannot start or reach Ray at {address or 'a local instance'}: {err}") from None
    try:
        remote = ray.remote(num_cpus=1, max_retries=1)(train_seed)
        pending = [remote.remote(*t) for t in tasks]
        results = []
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            try:
                results.append(ray.get(ready[0]))
            except ray.exceptions.RayTaskError as err:
                cause = getattr(err, "cause", None) or err
                raise UserError(f"a training task failed: {type(cause).__name__}: {cause}") from None
            on_done(results[-1])
        return results
    finally:
        if started:
            ray.shutdown()
