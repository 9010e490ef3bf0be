"""Upfront memory and work estimates: a request that cannot fit or finish is refused at once."""

import pytest

from swarmwall import budget
from swarmwall.config import ConfigError, load_config
from swarmwall.experiments.plan import build_plan


def test_small_runs_pass_and_huge_ones_are_refused(monkeypatch):
    cfg = load_config(None, ["run.reps=4", "run.steps=50"])
    budget.check_run(cfg)
    big = load_config(None, ["run.reps=1000000", "run.steps=100000000"])
    with pytest.raises(ConfigError, match="memory"):
        budget.check_run(big)
    monkeypatch.setenv(budget.MEMORY_ENV, "1e9")  # memory no longer the first refusal
    monkeypatch.setenv(budget.WORK_ENV, "1000")
    with pytest.raises(ConfigError, match="robot-steps") as err:
        budget.check_run(cfg)
    assert budget.WORK_ENV in str(err.value)


def test_limits_are_read_from_the_environment(monkeypatch):
    monkeypatch.setenv(budget.MEMORY_ENV, "0.001")
    with pytest.raises(ConfigError, match="over the limit of 0.001 GB"):
        budget.check_run(load_config(None, ["run.reps=100", "run.steps=5000"]))
    monkeypatch.setenv(budget.MEMORY_ENV, "lots")
    with pytest.raises(ConfigError, match="must be a number"):
        budget.memory_limit()


def test_training_buffer_counts(monkeypatch):
    monkeypatch.setenv(budget.MEMORY_ENV, "1")
    budget.check_training(load_config(None, ["rl.buffer_size=1000"]))
    with pytest.raises(ConfigError, match="training run would hold"):
        budget.check_training(load_config(None, ["rl.buffer_size=100000000"]))


def test_a_plan_is_checked_before_anything_runs(monkeypatch):
    base = load_config(None, [])
    with pytest.raises(ConfigError, match="this plan"):
        build_plan(base, n_reps=1_000_000, steps=5000)
    monkeypatch.setenv(budget.WORK_ENV, "1e15")
    with pytest.raises(Exception, match="chunks"):
        build_plan(base, controllers=("sm",), cases=(1,), n_reps=200_000, steps=1, chunk_reps=1, sweep=None)
