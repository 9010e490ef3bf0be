"""Record reference trajectories for the bit-identity tests (tests/test_golden.py).

Run once, before a behaviour-preserving change, from the repository root:

    .venv/bin/python tests/golden/record.py

It writes tests/golden/trajectories.npz: every metric column by name and the final state of small
rollouts of every controller on every layout, plus a few large worlds that take the cell-list and
robot-parallel kernels; and tests/golden/reproduce.npz + report.json: every stored column of a tiny
``swarmwall reproduce`` (REPRODUCE_ARGS) and the numbers of its report. The file records the
commit it was made at. Re-recording is only right after a change that is *meant* to alter
trajectories, and that change must say so.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
OUT = HERE / "trajectories.npz"
REPRODUCE_OUT = HERE / "reproduce.npz"
REPORT_OUT = HERE / "report.json"
# The RL rows were recorded with the exact fp32 torch network, which --precision fp32 (the
# controller.precision of sets_for) pins; the default, "auto", may run bfloat16 arithmetic.
REPRODUCE_ARGS = ["--reps", "3", "--steps", "80", "--sweep-step", "45", "--chunk-reps", "2", "--precision", "fp32"]
# report.json fields that describe the run rather than its results
VOLATILE = ("generated", "timing", "parts", "runs", "directory")  # times, machine, paths
REPS = np.array([0, 3, 17, 99])
STEPS = 120

# (label, controller, case, timer_s, extra --set values, reps, steps)
CASES: list[tuple[str, str, int, float, list[str], np.ndarray, int]] = []
for ctrl in ("sm", "crw", "rl", "potential", "minimal"):
    for case in (1, 2, 3, 4, 5):
        CASES.append((f"{ctrl}_c{case}", ctrl, case, 3.0, ["sensing.p_loss=0.1"], REPS, STEPS))
CASES += [
    ("sm_c3_timer0", "sm", 3, 0.0, [], REPS, STEPS),
    ("rl_c3_timer0", "rl", 3, 0.0, [], REPS, STEPS),
    # cell lists (N >= grid_min) and, with one row, the robot-parallel kernels (N >= 2000)
    ("sm_c3_grid", "sm", 3, 3.0, ["world.robots_a=150", "world.robots_b=150", "world.arena=20.0"],
     np.array([1, 2]), 40),
    ("potential_c3_grid", "potential", 3, 3.0, ["world.robots_a=100", "world.robots_b=100"], np.array([4]), 40),
    ("sm_c3_wide", "sm", 3, 3.0, ["world.robots_a=1100", "world.robots_b=1100", "world.arena=40.0"],
     np.array([7]), 12),
]


def sets_for(ctrl: str, case: int, timer: float, extra: list[str], steps: int) -> list[str]:
    return [f'controller.name="{ctrl}"', f"run.case={case}", f"controller.timer_s={timer}",
            f"run.steps={steps}", "run.seed=5", 'controller.precision="fp32"'] + extra


def policy(cfg):
    """The shipped policy for the RL controller, None for the others."""
    if cfg.controller.name != "rl":
        return None
    from swarmwall.rl.policy import policy_for

    return policy_for(cfg)


def record() -> dict[str, np.ndarray]:
    from swarmwall.config import load_config
    from swarmwall.simulation import run

    out: dict[str, np.ndarray] = {}
    for label, ctrl, case, timer, extra, reps, steps in CASES:
        cfg = load_config(None, sets_for(ctrl, case, timer, extra, steps))
        roll = run(cfg, reps=reps, policy=policy(cfg))
        for name in roll.names:
            out[f"{label}/metric/{name}"] = roll.metric(name)
        for field in ("pos", "heading", "vel", "ctrl", "timer", "moving", "still"):
            out[f"{label}/final/{field}"] = getattr(roll.final, field)
        print(label, flush=True)
    return out


def read_cells(directory: Path) -> dict[str, np.ndarray]:
    """Every column of every cell's Parquet chunks, rows in (rep, step) order, keyed cell/column."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out: dict[str, np.ndarray] = {}
    for cell in sorted((directory / "cells").iterdir()):
        table = pa.concat_tables([pq.read_table(f) for f in sorted(cell.glob("*.parquet"))])
        for name in table.column_names:
            col = table.column(name).to_numpy()
            out[f"{cell.name}/{name}"] = col.astype(str) if col.dtype == object else col
    return out


def stable_report(path: Path) -> dict:
    import json

    data = json.loads(path.read_text())
    return {k: v for k, v in data.items() if k not in VOLATILE}


def record_reproduce() -> None:
    import json
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "repro"
        subprocess.run([sys.executable, "-m", "swarmwall.cli", "reproduce", "--out", str(out), *REPRODUCE_ARGS],
                       check=True, capture_output=True)
        np.savez_compressed(REPRODUCE_OUT, **read_cells(out))
        REPORT_OUT.write_text(json.dumps(stable_report(out / "report.json"), indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    sys.path.insert(0, str(HERE.parents[1] / "src"))
    data = record()
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=HERE).stdout.strip()
    data["commit"] = np.array(commit)
    np.savez_compressed(OUT, **data)
    print(f"wrote {OUT} ({OUT.stat().st_size / 1e6:.1f} MB) at {commit}")
    record_reproduce()
    print(f"wrote {REPRODUCE_OUT} and {REPORT_OUT}")
