"""The plain-Python reference loop of benchmarks/ is the same model as the kernels, bit for bit, so
the speed-up it measures compares like with like."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from swarmwall.config import load_config
from swarmwall.kernel.columns import N_METRICS
from swarmwall.kernel.rollout import run_block
from swarmwall.simulation import make_state
from swarmwall.world.params import kernel_params

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import python_loop  # noqa: E402


@pytest.mark.parametrize("case,sets", [(1, ["sensing.p_loss=0.1"]), (5, ["controller.timer_s=0"])])
def test_python_loop_equals_the_kernels(case, sets):
    cfg = load_config(None, ['controller.name="sm"', "run.seed=5", *sets])
    p = kernel_params(cfg)
    state = make_state(cfg, np.array([0, 7]), case)
    metrics, worlds = python_loop.run(state, p, 25)
    out = np.empty((2, 25, N_METRICS))
    final = run_block(state, p, "sm", 25, out)
    np.testing.assert_array_equal(metrics, out[:, :, :6])
    for b, w in enumerate(worlds):
        np.testing.assert_array_equal(np.column_stack([w["x"], w["y"]]), final.pos[b])
        np.testing.assert_array_equal(w["heading"], final.heading[b])
        np.testing.assert_array_equal(w["ctrl"], final.ctrl[b])
