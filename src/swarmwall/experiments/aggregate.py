"""Across-seed aggregates of a controller's scores: interquartile mean, stratified bootstrap
confidence intervals and the probability of improvement, the method of Agarwal et al., "Deep
Reinforcement Learning at the Edge of the Statistical Precipice" (NeurIPS 2021).

Scores are arrays (runs, tasks): one row per training seed (or other run), one column per task
(here: per layout case), e.g. the mean mixing ratio a seed's policy reaches on the evaluation
replications of that case.

- ``iqm``: the mean of the middle 50% of all runs x tasks scores (the 25% trimmed mean), robust to
  a few outlying seeds yet less noisy than the median.
- ``stratified_bootstrap_ci``: percentile CI of any aggregate; each resample draws, for every task
  separately, as many runs as it has, with replacement (strata = tasks), so a resample never trades
  one case's runs for another's.
- ``probability_of_improvement``: P(X > Y) averaged over tasks, each the Mann-Whitney statistic of
  X's runs against Y's (ties count one half); 0.5 means no difference.

Written here with numpy rather than taken from the ``rliable`` package: the method is a few lines,
``rliable`` pulls in arch, pandas and seaborn (none is a dependency of this project), and our own
code fixes the conventions the tests check (trimming rule, tie handling, stratification,
lower-is-better metrics such as mixing). This is an independent implementation written from the
paper's description, not a copy of rliable's code.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def _matrix(scores) -> np.ndarray:
    a = np.asarray(scores, float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"scores must be (runs, tasks) with at least one of each, got shape {a.shape}")
    return a


def iqm(scores) -> float:
    """Interquartile mean of scores (runs, tasks): sort all values, drop floor(n / 4) from each end
    (n = runs x tasks), average the rest."""
    v = np.sort(_matrix(scores).reshape(-1))
    cut = v.size // 4
    return float(v[cut:v.size - cut].mean())


def _resample(a: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One stratified bootstrap resample of a (runs, tasks): runs redrawn within each task."""
    idx = rng.integers(0, a.shape[0], a.shape)
    return np.take_along_axis(a, idx, axis=0)


def stratified_bootstrap_ci(scores, statistic: Callable[[np.ndarray], float] = iqm, reps: int = 2000,
                            conf: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap CI (lo, hi) of ``statistic`` of scores (runs, tasks), resampling runs
    within each task (stratified by task), ``reps`` resamples from ``seed``."""
    a = _matrix(scores)
    rng = np.random.default_rng(seed)
    stats = np.array([statistic(_resample(a, rng)) for _ in range(reps)])
    alpha = (1.0 - conf) / 2.0
    return float(np.quantile(stats, alpha)), float(np.quantile(stats, 1.0 - alpha))


def probability_of_improvement(x, y, higher_is_better: bool = True) -> float:
    """P(X improves on Y): for each task the fraction of (x run, y run) pairs where x is better
    (ties count 1/2), averaged over tasks. x (n, tasks), y (m, tasks)."""
    a, b = _matrix(x), _matrix(y)
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"x and y need the same tasks, got {a.shape[1]} and {b.shape[1]}")
    if not higher_is_better:
        a, b = -a, -b
    d = a[:, None, :] - b[None, :, :]  # (n, m, tasks)
    per_task = ((d > 0) + 0.5 * (d == 0)).mean(axis=(0, 1))
    return float(per_task.mean())


def probability_of_improvement_ci(x, y, higher_is_better: bool = True, reps: int = 2000, conf: float = 0.95,
                                  seed: int = 0) -> tuple[float, float]:
    """Stratified bootstrap CI of ``probability_of_improvement``: x's and y's runs are redrawn
    independently within each task."""
    a, b = _matrix(x), _matrix(y)
    rng = np.random.default_rng(seed)
    stats = np.array([probability_of_improvement(_resample(a, rng), _resample(b, rng), higher_is_better)
                      for _ in range(reps)])
    alpha = (1.0 - conf) / 2.0
    return float(np.quantile(stats, alpha)), float(np.quantile(stats, 1.0 - alpha))


def summarize(scores, baseline=None, higher_is_better: bool = True, reps: int = 2000, seed: int = 0) -> dict:
    """IQM with its stratified 95% CI, mean and median of scores (runs, tasks), and, given the
    baseline's scores (m, tasks), the probability of improvement over it with its CI."""
    a = _matrix(scores)
    out = {"runs": a.shape[0], "tasks": a.shape[1], "iqm": iqm(a),
           "iqm_ci": stratified_bootstrap_ci(a, iqm, reps, seed=seed),
           "mean": float(a.mean()), "median": float(np.median(a))}
    if baseline is not None:
        out["probability_of_improvement"] = probability_of_improvement(a, baseline, higher_is_better)
        out["probability_of_improvement_ci"] = probability_of_improvement_ci(a, baseline, higher_is_better, reps,
                                                                             seed=seed)
    return out
