"""The table policy deciding inside the multi-step kernel (rl/table_rollout.py) is the trajectory of
stepping ``Session`` with the same policy, bit for bit: every layout and timer, packet loss, the
task, obstacles with line of sight, cell lists, and the final readings; and it steps instead where
it cannot run."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from swarmwall.config import load_config  # noqa: E402
from swarmwall.rl.policy import load_policy  # noqa: E402
from swarmwall.simulation import Session  # noqa: E402

FIELDS = ("pos", "heading", "vel", "ctrl", "timer", "moving", "still", "target", "trips")
READINGS = ("nbr", "dist", "aoa", "same", "moving", "valid")


class Stepping:
    """The policy without its ``run_block``: Session then asks it step by step."""

    def __init__(self, policy):
        self.policy = policy

    def __call__(self, tokens, mask):
        return self.policy(tokens, mask)


@pytest.fixture(scope="module")
def table():
    return load_policy(None, "table")


def both(cfg, policy, reps, steps, save_every=0):
    a, b = Session(cfg, reps, policy), Session(cfg, reps, Stepping(policy))
    return a, a.run(steps, save_every=save_every), b, b.run(steps, save_every=save_every)


def assert_same(a, ra, b, rb):
    np.testing.assert_array_equal(ra.metrics, rb.metrics)
    assert a.state.step == b.state.step
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a.state, f), getattr(b.state, f), err_msg=f)
    for f in READINGS:
        np.testing.assert_array_equal(getattr(a.readings, f), getattr(b.readings, f), err_msg=f)


@pytest.mark.parametrize("case", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("timer", [0.0, 3.0])
def test_kernel_equals_stepping_in_every_layout(table, case, timer):
    cfg = load_config(None, ['controller.name="rl"', f"run.case={case}", f"controller.timer_s={timer}"])
    a, ra, b, rb = both(cfg, table, np.array([0, 5, 11]), 90, save_every=30)
    assert_same(a, ra, b, rb)
    np.testing.assert_array_equal(ra.positions, rb.positions)
    assert len(np.unique(a.state.ctrl)) > 1  # the policy chose more than one mode


@pytest.mark.parametrize("sets", [
    ["sensing.p_loss=0.2"],
    ['task.kind="forage"', "run.case=11"],
    ["run.case=21", "sensing.line_of_sight=true"],
    ["world.robots_a=100", "world.robots_b=100", "world.arena=12.0"],  # cell lists
])
def test_kernel_equals_stepping_with_loss_task_obstacles_and_cell_lists(table, sets):
    cfg = load_config(None, ['controller.name="rl"', "run.case=3"] + sets)
    assert_same(*both(cfg, table, 2, 60))


def test_a_run_in_blocks_equals_one_block(table):
    cfg = load_config(None, ['controller.name="rl"', "run.case=3", "controller.timer_s=0"])
    one = Session(cfg, 3, table)
    whole = one.run(40)
    parts = Session(cfg, 3, table)
    first, second = parts.run(13), parts.run(27)
    np.testing.assert_array_equal(np.concatenate([first.metrics, second.metrics[:, 1:]], axis=1), whole.metrics)
    np.testing.assert_array_equal(parts.state.pos, one.state.pos)


def test_other_precisions_and_wide_rows_step(table, monkeypatch):
    cfg = load_config(None, ['controller.name="rl"', "run.case=3"])
    gemm = load_policy(None, "bf16")
    s = Session(cfg, 2, gemm)
    assert gemm.run_block(s.state, s.params, s.controller, 5, None, None, True, None) is None
    from swarmwall.rl import fused

    monkeypatch.setattr(fused, "wide_rows", lambda state, p: True)
    assert table.run_block(s.state, s.params, s.controller, 5, None, None, True, None) is None
    a, ra, b, rb = both(cfg, table, 2, 20)  # both step now
    assert_same(a, ra, b, rb)
