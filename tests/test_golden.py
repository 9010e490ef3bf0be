"""Trajectories and stored numbers are bit-identical to those recorded before the refactors.

tests/golden/record.py made the reference files at the commit they record; see its docstring for
when re-recording is legitimate.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "golden"))
import record  # noqa: E402

GOLDEN = np.load(record.OUT)
LABELS = [case[0] for case in record.CASES]


@pytest.mark.parametrize("label", LABELS)
def test_rollout_matches_the_recording(label):
    from swarmwall.config import load_config
    from swarmwall.simulation import run

    _, ctrl, case, timer, extra, reps, steps = record.CASES[LABELS.index(label)]
    cfg = load_config(None, record.sets_for(ctrl, case, timer, extra, steps))
    roll = run(cfg, reps=reps, policy=record.policy(cfg))
    recorded = {k.split("/", 2)[2]: GOLDEN[k] for k in GOLDEN.files if k.startswith(f"{label}/metric/")}
    assert sorted(recorded) == sorted(roll.names)
    for name in roll.names:
        np.testing.assert_array_equal(roll.metric(name), recorded[name], err_msg=f"{label} {name}")
    for field in ("pos", "heading", "vel", "ctrl", "timer", "moving", "still"):
        np.testing.assert_array_equal(getattr(roll.final, field), GOLDEN[f"{label}/final/{field}"],
                                      err_msg=f"{label} final {field}")


@pytest.mark.slow
def test_reproduce_matches_the_recording(tmp_path):
    out = tmp_path / "repro"
    subprocess.run([sys.executable, "-m", "swarmwall.cli", "reproduce", "--out", str(out), *record.REPRODUCE_ARGS],
                   check=True, capture_output=True)
    recorded = np.load(record.REPRODUCE_OUT)
    got = record.read_cells(out)
    assert sorted(got) == sorted(recorded.files)
    for key in recorded.files:
        np.testing.assert_array_equal(got[key], recorded[key], err_msg=key)
    assert record.stable_report(out / "report.json") == json.loads(record.REPORT_OUT.read_text())
