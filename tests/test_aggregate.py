"""Across-seed aggregates (experiments/aggregate.py) against hand-computed examples."""

from __future__ import annotations

import numpy as np
import pytest

from swarmwall.experiments.aggregate import (
    iqm,
    probability_of_improvement,
    probability_of_improvement_ci,
    stratified_bootstrap_ci,
    summarize,
)


def test_iqm_by_hand():
    # 8 values sorted 1 2 3 4 5 6 7 100: drop two from each end, mean of 3 4 5 6 = 4.5
    assert iqm([[1, 2], [3, 4], [5, 6], [7, 100]]) == 4.5
    # 5 values: floor(5 / 4) = 1 dropped from each end: mean of 2 3 4 = 3 (the outlier is gone)
    assert iqm([1, 2, 3, 4, 1000]) == 3.0
    # fewer than four values: nothing dropped
    assert iqm([[1.0, 2.0, 6.0]]) == 3.0


def test_probability_of_improvement_by_hand():
    # one task: x = 1, 3 against y = 2, 2 -> pairs (1>2: 0, 1>2: 0, 3>2: 1, 3>2: 1) = 2 / 4
    assert probability_of_improvement([[1], [3]], [[2], [2]]) == 0.5
    # ties count one half
    assert probability_of_improvement([[2]], [[2]]) == 0.5
    # two tasks averaged: task 0 x always better (1), task 1 x = 1, 5 vs y = 3 (1/2) -> 3/4
    x = [[10, 1], [11, 5]]
    y = [[0, 3]]
    assert probability_of_improvement(x, y) == 0.75
    # lower is better (mixing): the same comparison from the other side
    assert probability_of_improvement(x, y, higher_is_better=False) == 0.25
    with pytest.raises(ValueError, match="same tasks"):
        probability_of_improvement([[1, 2]], [[1]])


def test_bootstrap_is_stratified_by_task():
    # task 0 scores all 0, task 1 all 10 (4 runs each). A resample that kept the task columns can
    # only ever hold four 0s and four 10s, whose IQM (drop two from each end) is always 5; pooled
    # resampling of the 8 values would give anything from 0 to 10.
    scores = np.array([[0.0, 10.0]] * 4)
    assert stratified_bootstrap_ci(scores, iqm, reps=300) == (5.0, 5.0)
    # the per-task means of every resample stay those of their own task
    lo, hi = stratified_bootstrap_ci(scores, lambda a: float(a[:, 1].mean() - a[:, 0].mean()), reps=100)
    assert lo == hi == 10.0


def test_bootstrap_ci_by_hand_for_two_runs():
    # one task, runs 0 and 1: a resample of two is {0,0}, {0,1}, {1,0} or {1,1}; their means 0, 0.5,
    # 0.5, 1 with probabilities 1/4, 1/2, 1/4, so the 95% percentile CI of the mean is [0, 1] and
    # the central 40% interval is [0.5, 0.5]
    scores = np.array([[0.0], [1.0]])
    assert stratified_bootstrap_ci(scores, lambda a: float(a.mean()), reps=4000, seed=1) == (0.0, 1.0)
    assert stratified_bootstrap_ci(scores, lambda a: float(a.mean()), reps=4000, conf=0.4, seed=1) == (0.5, 0.5)


def test_probability_of_improvement_ci_and_summary():
    rng = np.random.default_rng(0)
    better = rng.normal(1.0, 0.1, (5, 3))
    worse = rng.normal(0.0, 0.1, (5, 3))
    assert probability_of_improvement_ci(better, worse, reps=200) == (1.0, 1.0)
    s = summarize(better, worse, reps=200)
    assert s["runs"] == 5 and s["tasks"] == 3
    assert s["iqm_ci"][0] <= s["iqm"] <= s["iqm_ci"][1]
    assert s["probability_of_improvement"] == 1.0
    lo, hi = summarize(worse, better, higher_is_better=False, reps=200)["probability_of_improvement_ci"]
    assert lo == hi == 1.0  # lower is better: the lower scores win every pair
