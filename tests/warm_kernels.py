"""Compile (or load from numba's disk cache) the kernels most tests share: ``python warm_kernels.py PART``.

``conftest.pytest_configure`` runs both parts at once, in two processes, before pytest-xdist starts
its workers. Without it every worker compiles the same kernels at the same time on its first test
(a cache entry only helps a process that looks for it after it was written), which on a fresh clone
doubles the largest compile of the suite. With warm caches each part only loads them (seconds).

- ``core``: the SM's multi-step rollout, the per-step kernels a session starts with and the SM's
  per-step step, then the RL controller's rollout with the in-kernel table policy;
- ``rest``: the robot-parallel kernels of one wide world, then a few training steps (the fused
  policy and update, the per-step RL path), then the fused policy's table path.

Each of these kernels is used by tests in both workers and by the subprocesses some tests start
(the CLI, the tutorials); compiled here, none of them compiles it again.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import swarmwall  # noqa: E402, F401  (the package's thread policy before torch is imported)
from helpers import tiny_config, tiny_rl  # noqa: E402
from swarmwall.simulation import Session, run  # noqa: E402


def core() -> None:
    cfg = tiny_config("run.steps=2")
    run(cfg)
    Session(cfg, 2).step()
    try:
        from swarmwall.rl.policy import load_policy
    except ImportError:  # no torch: no RL tests either
        return
    Session(cfg.replace(**{"controller.name": "rl"}), 2, load_policy(None, "table")).run(2)


def rest() -> None:
    import numpy as np

    from swarmwall.kernel.sense import WIDE_MIN
    from swarmwall.rl.policy import load_policy
    from swarmwall.rl.train import train

    # the wide world first: by the time training needs the per-row kernels, ``core`` has cached them
    run(tiny_config("run.steps=2", "run.reps=1", "world.arena=40.0", robots=WIDE_MIN // 2))
    with tempfile.TemporaryDirectory() as out:
        train(tiny_rl("rl.learning_starts=20", "rl.batch_size=8"), Path(out), stop_after=30, final_eval=False)
    # last: the table path shares the fused kernels training has just compiled, and adds its own
    load_policy(None, "table")(np.zeros((1, 7, 3), np.float32), np.ones((1, 7), bool))


if __name__ == "__main__":
    {"core": core, "rest": rest}[sys.argv[1]]()
