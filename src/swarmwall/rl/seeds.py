"""Multi-seed training: one ordinary, resumable ``swarmwall train`` run per seed in DIR/seed-N.

``train_seeds`` starts each seed's run as its own process (``python -m swarmwall.cli train``), at
most ``jobs`` at a time (local executor: one per core), or as one Ray task per seed. A seed whose
directory already holds a checkpoint is continued with ``--resume``, so rerunning the same command
after an interruption finishes every seed exactly as an uninterrupted run would (the single-run
resume guarantee, docs/rl.md). DIR/seeds.json records the seeds and the training arguments; a
rerun with other arguments is refused rather than mixing two configurations in one directory.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from swarmwall.errors import SwarmwallError
from swarmwall.rl.checkpoint import CHECKPOINT_NAME, POLICY_NAME

SEEDS_FILE = "seeds.json"


class SeedsError(SwarmwallError):
    """A multi-seed directory that cannot be trained or read as asked."""


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` -> [0, 1, 2, 3, 4]; ``"0,2,5"`` and mixtures (``"0-2,7"``) too."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = (int(x) for x in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                seeds.extend(range(lo, hi + 1))
            elif part:
                seeds.append(int(part))
    except ValueError:
        raise SeedsError(f"--seeds expects e.g. 0-4 or 0,2,5 (non-negative integers), got {text!r}") from None
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise SeedsError(f"--seeds expects distinct non-negative integers, got {text!r}")
    return seeds


def seed_dir(out: Path, seed: int) -> Path:
    return out / f"seed-{seed}"


def seed_runs(directory: Path) -> dict[int, Path]:
    """The seeds of a multi-seed directory that have a policy or checkpoint, by seed: {seed: dir}."""
    out = {}
    for d in sorted(Path(directory).glob("seed-*")):
        suffix = d.name[len("seed-"):]
        if suffix.isdigit() and ((d / POLICY_NAME).is_file() or (d / CHECKPOINT_NAME).is_file()):
            out[int(suffix)] = d
    return dict(sorted(out.items()))


def seed_command(out: Path, seed: int, args: list[str], stop_after: int | None, steps: int | None) -> list[str]:
    """The ``swarmwall train`` command line of one seed: a fresh run with the shared ``args``
    (config, --set, --timer, --quiet ...), or ``--resume`` of the one already there."""
    d = seed_dir(out, seed)
    cmd = [sys.executable, "-m", "swarmwall.cli", "train", "--quiet"]
    if (d / CHECKPOINT_NAME).is_file():
        cmd += ["--resume", str(d)]
    else:
        cmd += ["--out", str(d), "--seed", str(seed), *args]
    if steps is not None:
        cmd += ["--steps", str(steps)]
    if stop_after is not None:
        cmd += ["--stop-after", str(stop_after)]
    return cmd


def _record(out: Path, seeds: list[int], args: list[str], steps: int | None) -> None:
    path = out / SEEDS_FILE
    want = {"args": args, "steps": steps}
    if path.is_file():
        have = json.loads(path.read_text())
        if {k: have.get(k) for k in want} != want:
            raise SeedsError(f"{out} was trained with other arguments ({have.get('args')}, steps "
                             f"{have.get('steps')}); use another --out")
        seeds = sorted(set(seeds) | set(have.get("seeds", [])))
    path.write_text(json.dumps({**want, "seeds": seeds}, indent=1) + "\n")


def _child_env() -> dict[str, str]:
    """One numba thread per child (the children share the cores), the caller's import path kept."""
    env = dict(os.environ)
    env["NUMBA_NUM_THREADS"] = "1"
    env.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    src = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join([src, *filter(None, [env.get("PYTHONPATH")])])
    return env


def _run_ray(commands: dict[int, list[str]], address: str | None) -> dict[int, int]:
    try:
        import ray
    except ImportError:
        raise SeedsError("--executor ray needs Ray: pip install 'swarmwall[ray]'") from None

    @ray.remote(num_cpus=1)
    def one(cmd: list[str], env: dict[str, str]) -> int:
        return subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL).returncode

    ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    refs = {s: one.remote(c, _child_env()) for s, c in commands.items()}
    return {s: ray.get(r) for s, r in refs.items()}


def _run_local(commands: dict[int, list[str]], jobs: int, log) -> dict[int, int]:
    pending = list(commands.items())
    running: dict[int, subprocess.Popen] = {}
    codes: dict[int, int] = {}
    while pending or running:
        while pending and len(running) < jobs:
            s, cmd = pending.pop(0)
            log(f"seed {s}: {' '.join(cmd[3:])}")
            running[s] = subprocess.Popen(cmd, env=_child_env(), stdout=subprocess.DEVNULL)
        s, proc = next(iter(running.items()))
        codes[s] = proc.wait()
        del running[s]
        log(f"seed {s}: exit {codes[s]}")
    return codes


def train_seeds(out: Path, seeds: list[int], args: list[str], steps: int | None = None,
                stop_after: int | None = None, executor: str = "local", jobs: int | None = None,
                address: str | None = None, log=lambda s: None) -> dict[int, int]:
    """Train (or continue) every seed's run in out/seed-N; returns each seed's exit code."""
    out.mkdir(parents=True, exist_ok=True)
    _record(out, seeds, args, steps)
    commands = {s: seed_command(out, s, args, stop_after, steps) for s in seeds}
    if executor == "ray":
        return _run_ray(commands, address)
    if executor != "local":
        raise SeedsError(f"--executor must be local or ray, got {executor!r}")
    return _run_local(commands, max(1, jobs or os.cpu_count() or 1), log)
