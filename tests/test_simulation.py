"""The stepper: step by step equals run, metrics by name, the extra-metrics switch, policies."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import standin_policy, tiny_config
from swarmwall.kernel.columns import HULL_METRICS
from swarmwall.metrics.extra import EXTRA_METRICS
from swarmwall.simulation import PolicyRequired, Session, run


def test_steps_one_at_a_time_equal_run():
    cfg = tiny_config('controller.name="rl"', "run.case=5", "run.steps=25")
    roll = run(cfg, reps=np.array([3, 8]), policy=standin_policy, save_every=10)
    session = Session(cfg, np.array([3, 8]), standin_policy)
    seen = [session.metrics]
    for _ in range(25):
        seen.append(session.step().metrics)
    assert list(seen[0]) == session.names == roll.names
    for name in roll.names:
        np.testing.assert_array_equal(np.stack([m[name] for m in seen], axis=1), roll.metric(name), err_msg=name)
    np.testing.assert_array_equal(session.state.pos, roll.final.pos)
    assert list(roll.frames) == [0, 10, 20, 25]
    np.testing.assert_array_equal(roll.positions[:, -1], roll.final.pos.astype(np.float32))
    with pytest.raises(KeyError, match="no metric"):
        roll.metric("speed")


@pytest.mark.parametrize("steps, save_every, progress", [(50, 7, True), (50, 7, False), (40, 10, True),
                                                         (9, 20, True)])
def test_positions_saved_inside_the_kernel_blocks_equal_stepping(steps, save_every, progress):
    cfg = tiny_config("run.case=1", f"run.steps={steps}")
    ticks = []
    roll = Session(cfg, np.array([2, 5])).run(save_every=save_every, progress=ticks.append if progress else None)
    session = Session(cfg, np.array([2, 5]))
    want_frames, want = [0], [session.state.pos.astype(np.float32)]
    for t in range(1, steps + 1):
        session.step()
        if t % save_every == 0 or t == steps:
            want_frames.append(t)
            want.append(session.state.pos.astype(np.float32))
    assert list(roll.frames) == want_frames
    np.testing.assert_array_equal(roll.positions, np.stack(want, axis=1))
    np.testing.assert_array_equal(roll.final.pos, session.state.pos)
    assert sum(ticks) == (steps if progress else 0)


def test_without_extra_metrics_the_paper_metrics_and_trajectory_are_unchanged():
    cfg = tiny_config("run.case=3", "run.steps=20")
    full = Session(cfg, 2).run()
    paper = Session(cfg, 2, extra=False).run()
    assert paper.names == [n for n in full.names if n not in EXTRA_METRICS]
    assert set(HULL_METRICS) <= set(paper.names) and len(paper.names) < len(full.names)
    for name in paper.names:
        np.testing.assert_array_equal(paper.metric(name), full.metric(name), err_msg=name)
    np.testing.assert_array_equal(paper.final.pos, full.final.pos)


def test_policies_are_asked_only_where_needed():
    calls = []

    def counting(tokens, mask):
        calls.append(tokens.shape)
        return standin_policy(tokens, mask)

    Session(tiny_config("run.steps=5"), 1, counting).run()  # sm takes no policy: never evaluated
    assert calls == []
    rl = tiny_config('controller.name="rl"', "run.steps=5", "controller.timer_s=3")
    with pytest.raises(PolicyRequired, match="needs"):
        Session(rl, 1).run()
    with pytest.raises(PolicyRequired, match="needs"):
        Session(rl, 1).step()
    session = Session(rl, 1, counting)
    for _ in range(5):
        free, before = int((session.state.timer == 0).sum()), len(calls)
        session.step()
        assert calls[before:] == ([(1, free, rl.sensing.k, 3)] if free else [])  # the free robots only
    explicit = Session(rl, 1)
    explicit.step(np.full((1, rl.n_robots), 2, np.int8))  # actions given: no policy needed
    assert (explicit.state.ctrl == 2).all()
