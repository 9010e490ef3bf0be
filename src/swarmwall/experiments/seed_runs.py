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
directory stops with an error instead of writing the same checkpoint.

Local workers never outlive the command: each is one process per seed in its own process group
(so a terminal's Ctrl-C reaches the parent alone, which stops every worker exactly once), with
Linux's parent-death signal (``prctl(PR_SET_PDEATHSIG, SIGTERM)``) and a watchdog thread on its
parent's pid. SIGINT, SIGTERM or SIGHUP to the parent sends SIGTERM to every worker, which
checkpoints its seed between two steps and exits; a worker still running ``STOP_GRACE_S`` later
(in the middle of a periodic evaluation) is killed, its last checkpoint kept. A worker whose parent
died (SIGKILL) gets the same SIGTERM from the kernel, and ends itself ``STOP_GRACE_S`` later if
still running.
"""

from __future__ import annotations

import ctypes
import os
import re
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable
from multiprocessing import get_context
from pathlib import Path

from swarmwall import runtime
from swarmwall.config import Config, validate
from swarmwall.errors import SwarmwallError, UserError
from swarmwall.io import dir_lock, open_append

SEED_DIR = "seed-{}"
SEED_DIR_RE = re.compile(r"^seed-(\d+)$")
LOG_NAME = "train.log"
LOG_EVERY = 5000
MAX_SEEDS = 1000
"""Seeds one ``train --seeds`` command may train (each a directory and a whole training run)."""
MAX_SEED = 2**63 - 1  # the config's range of run.seed
STOP_GRACE_S = 10.0
"""How long a stopped worker may take to checkpoint and exit before it is killed (it takes well
under 2 s unless it is inside a periodic evaluation or starved of CPU)."""
STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


def parse_seeds(text: str) -> tuple[int, ...]:
    """Seeds of ``--seeds``: ranges and lists, e.g. "0-4", "0,2,5", "0-2,7" (sorted, unique); at most
    MAX_SEEDS of them, each a valid master seed (``run.seed``: 0 .. 2**63 - 1)."""
    spans = []
    for part in (p.strip() for p in str(text).split(",")):
        m = re.fullmatch(r"(\d{1,19})(?:-(\d{1,19}))?", part)
        if not m:
            raise UserError(f"--seeds expects seeds like 0-4 or 0,2,5, got {text[:80]!r}")
        lo, hi = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
        if hi < lo:
            raise UserError(f"--seeds: empty range {part!r}")
        if hi > MAX_SEED:
            raise UserError(f"--seeds: seed {hi} is past the largest master seed, {MAX_SEED}")
        spans.append((lo, hi))
    count, end = 0, -1  # seeds in the union of the spans, without listing them
    for lo, hi in sorted(spans):
        count += max(0, hi - max(lo, end + 1) + 1)
        end = max(end, hi)
    if count > MAX_SEEDS:
        raise UserError(f"--seeds {text[:80]} names {count:,} seeds, over the limit of {MAX_SEEDS:,} per command "
                        "(one directory and one training run each); train them in several commands")
    return tuple(sorted({s for lo, hi in spans for s in range(lo, hi + 1)}))


def seed_dir(root: Path, seed: int) -> Path:
    return Path(root) / SEED_DIR.format(seed)


def seed_dirs(root: Path) -> dict[int, Path]:
    """The seed-N directories of ``root`` that hold a policy or checkpoint, by seed."""
    from swarmwall.rl.checkpoint import CHECKPOINT_NAME, POLICY_NAME

    root = Path(root)
    out = {}
    if root.is_dir():
        for d in root.iterdir():
            m = SEED_DIR_RE.match(d.name)
            if m and d.is_dir() and ((d / POLICY_NAME).is_file() or (d / CHECKPOINT_NAME).is_file()):
                out[int(m.group(1))] = d
    return dict(sorted(out.items()))


_STEP_LINE = re.compile(rb"^step (\d+)/(\d+) ", re.MULTILINE)
_TAIL_BYTES = 4096


def logged_step(out: Path) -> int:
    """The last training step that the seed directory ``out``'s ``train.log`` reports (0 without
    one): what a parent process, a Ray driver on a shared disk or a user's ``tail`` sees of a seed's
    progress. Only the log's last few kilobytes are read."""
    try:
        with open(out / LOG_NAME, "rb") as f:
            size = f.seek(0, os.SEEK_END)
            f.seek(max(0, size - _TAIL_BYTES))
            tail = f.read()
    except OSError:
        return 0
    steps = _STEP_LINE.findall(tail)
    return int(steps[-1][0]) if steps else 0


def seed_config(cfg: Config, seed: int) -> Config:
    return cfg.replace(**{"run.seed": seed})


def _same_run(a: Config, b: Config) -> bool:
    """Whether two configs describe the same run, up to its length (``--steps`` may extend it)."""
    return a.replace(**{"rl.total_steps": 1}).digest() == b.replace(**{"rl.total_steps": 1}).digest()


def seed_status(cfg: Config, out: Path) -> str:
    """"new", "partial" or "finished" for the run of ``cfg`` in ``out``; a UserError if ``out``
    holds a run of another config."""
    from swarmwall.rl.checkpoint import CHECKPOINT_NAME, POLICY_NAME
    from swarmwall.rl.run_dir import MANIFEST_NAME, read_manifest

    has_checkpoint = (out / CHECKPOINT_NAME).is_file()
    # a finished run kept without its checkpoint (a published policy and its manifest) stays finished
    if not has_checkpoint and not (out / POLICY_NAME).is_file():
        return "new"
    m = read_manifest(out / MANIFEST_NAME) if (out / MANIFEST_NAME).exists() else None
    if m is not None:
        if not _same_run(m["config"], cfg):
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
    from swarmwall.rl.run_dir import MANIFEST_NAME, load_resume, read_manifest, train_run

    status = seed_status(cfg, path)
    summary = {"seed": cfg.run.seed, "dir": str(path), "status": status}
    if status == "finished":
        m = read_manifest(path / MANIFEST_NAME)
        return {**summary, "steps": m["steps"], "finished": True, "wall_time_s": m["wall_time_s"],
                "steps_per_s": None}
    resume = None
    if status == "partial":
        ckpt_cfg, resume = load_resume(path, cfg.rl.total_steps)
        if not _same_run(ckpt_cfg, cfg):
            raise UserError(f"{path} holds a run of another config; use another --out or delete it")
    with open_append(path / LOG_NAME) as logf:
        def log(line: str) -> None:
            logf.write(line + "\n")
            logf.flush()

        def progress(pr) -> None:
            if pr.step % LOG_EVERY == 0:
                log(f"step {pr.step}/{pr.total} eps {pr.epsilon:.3f} loss {pr.loss:.4f} return {pr.ret:.1f} "
                    f"coverage {pr.coverage:.3f} mixing {pr.mixing:.3f} {pr.steps_per_s:.0f} steps/s")

        m = train_run(cfg, path, resume=resume, stop_after=stop_after, on_progress=progress, log=log)
        state = "finished" if m["finished"] else ("interrupted" if m["interrupted"] else "stopped")
        log(f"step {m['steps']}/{cfg.rl.total_steps} {state}")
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
    if jobs > 1:
        return _run_workers(tasks, jobs, on_done)
    results = []
    for task in tasks:  # in this process: train() itself turns SIGINT/SIGTERM into a checkpointed stop
        results.append(train_seed(*task))
        on_done(results[-1])
        if results[-1].get("interrupted"):
            raise KeyboardInterrupt
    return results


def _run_workers(tasks: list[tuple], jobs: int, on_done) -> list[dict]:
    """``tasks`` in worker processes, at most ``jobs`` at once (see the module docstring). A signal
    (SIGINT, SIGTERM, SIGHUP) or a failed worker stops them all; then the first failure is raised,
    or KeyboardInterrupt for a signal, once no worker is left."""
    from multiprocessing.connection import wait

    # spawn: a fresh interpreter per worker (forking a process that holds torch's and numba's thread
    # pools is unsafe)
    ctx = get_context("spawn")
    todo = list(tasks)
    running: dict = {}  # result pipe -> (task, process)
    results: list[dict] = []
    state: dict = {"signal": None, "failure": None, "stop_at": None}

    def on_signal(signum, frame) -> None:
        state["signal"] = signum

    handlers = {}
    if threading.current_thread() is threading.main_thread():
        handlers = {sig: signal.signal(sig, on_signal) for sig in STOP_SIGNALS}
    try:
        while todo or running:
            stopping = state["signal"] is not None or state["failure"] is not None
            while todo and len(running) < jobs and not stopping:
                task = todo.pop(0)
                recv, send = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_worker, args=(send, os.getpid(), task), name=f"train-{task[2]}")
                proc.start()
                send.close()
                running[recv] = (task, proc)
            if stopping:
                todo.clear()
                if state["stop_at"] is None:  # each worker is told once: a second SIGTERM could cut its checkpoint
                    state["stop_at"] = time.monotonic()
                    for _, proc in running.values():
                        _signal(proc, signal.SIGTERM)
                elif time.monotonic() > state["stop_at"] + STOP_GRACE_S:
                    for _, proc in running.values():
                        _signal(proc, signal.SIGKILL)
            for conn in wait(list(running), timeout=0.2):
                task, proc = running.pop(conn)
                try:
                    kind, value = conn.recv()
                except (EOFError, OSError):
                    kind, value = "died", None
                conn.close()
                proc.join(STOP_GRACE_S)
                if proc.is_alive():
                    _signal(proc, signal.SIGKILL)
                    proc.join()
                if kind == "done":
                    results.append(value)
                    on_done(value)
                elif kind == "interrupted":  # someone signalled the worker itself: stop them all
                    state["signal"] = state["signal"] or signal.SIGINT
                elif kind == "failed" or not stopping:
                    state["failure"] = state["failure"] or value or UserError(
                        f"the worker training {task[2]} died (exit code {proc.exitcode}); its last checkpoint is "
                        "kept: rerun the command to resume")
    finally:
        for sig, h in handlers.items():
            signal.signal(sig, h)
        for _, proc in running.values():  # only after an error in this loop itself
            _signal(proc, signal.SIGKILL)
            proc.join()
    if state["failure"] is not None:
        raise state["failure"]
    if state["signal"] is not None or any(r.get("interrupted") for r in results):
        raise KeyboardInterrupt
    return results


def _signal(proc, sig: int) -> None:
    try:
        os.kill(proc.pid, sig)
    except ProcessLookupError:
        pass


def _worker(conn, parent: int, task: tuple) -> None:
    """The body of a worker process: train one seed, send ("done", summary) or ("failed", error)
    through ``conn``; see the module docstring for how it stops."""
    if hasattr(os, "setpgid"):
        os.setpgid(0, 0)  # its own process group: a terminal's SIGINT goes to the parent only
    _die_with_parent(parent)
    try:
        outcome = ("done", train_seed(*task))
    except SwarmwallError as err:
        outcome = ("failed", err)
    except KeyboardInterrupt:
        outcome = ("interrupted", None)
    except BaseException:  # a bug: the parent shows the worker's traceback
        outcome = ("failed", RuntimeError(f"the worker training {task[2]} failed:\n{traceback.format_exc()}"))
    try:
        conn.send(outcome)
    except OSError:  # the parent is gone
        pass
    # every file is written (atomically) and closed: skip the interpreter's teardown of torch and
    # numba, seconds on a loaded machine, so that a stopped command ends promptly
    os._exit(0)


PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _die_with_parent(parent: int) -> None:
    """SIGTERM this process when the process ``parent`` that started it dies (Linux: the kernel's
    parent-death signal; elsewhere a watchdog thread polling the parent pid sends it), and end it
    ``STOP_GRACE_S`` after that if it is still running. train() turns the SIGTERM into a
    checkpointed stop; outside its training loop SIGTERM ends the process at once."""
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.25)
        if not armed:
            os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(STOP_GRACE_S)
        os._exit(1)

    if armed and os.getppid() != parent:  # the parent died before the signal was armed
        os.kill(os.getpid(), signal.SIGTERM)
    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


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
