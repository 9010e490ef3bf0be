"""Settling time of metric curves and bootstrap confidence intervals (MODEL.md, "Metrics").

Curves are stored as a run stores them: T + 1 values, at steps 0..T, where step 0 is the initial
layout and steps 1..T are the run. The index of a value is its step.

Settled level (the one definition, docs/model.md): the mean of the last ``ceil(tail * T)`` steps of
the run, at least one; step 0 never counts (it is the layout, not a step of the run), so for
``tail = 1`` the settled level is the mean over steps 1..T.

Settling time (ours): the first step t such that every value from t on is within ``tol`` of the
settled level L. It is computed on the replication-mean curve, because per-run hull metrics
fluctuate by more than the band; the bootstrap resamples replications (rows) with replacement.

This is analysis code, not simulation, so numpy's ``Generator(PCG64(seed))`` is the randomness.
"""

from __future__ import annotations

import math

import numpy as np

# Absolute slack on the band so that a value exactly at L +- tol is not excluded by the rounding of
# the tail mean.
_SLACK = 1e-12
# Bootstrap replicates per chunk, to bound the (chunk, T) array of resampled mean curves.
_CHUNK = 256


def _check_level(level: float) -> None:
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")


def tail_steps(n_steps: int, tail: float) -> int:
    """Steps of the settled tail of a run of ``n_steps`` steps: ``ceil(tail * n_steps)``, at least 1."""
    if not 0.0 < tail <= 1.0:
        raise ValueError(f"tail must be in (0, 1], got {tail}")
    return max(1, math.ceil(tail * n_steps))


def settled_level(values: np.ndarray, tail: float, axis: int = 1) -> np.ndarray:
    """The settled level: mean of the last ``tail_steps(T, tail)`` steps along ``axis``, which holds
    the T + 1 steps 0..T (step 0 never counts). ``values`` (..., T + 1, ...) -> that axis removed."""
    v = np.asarray(values, dtype=np.float64)
    n = tail_steps(v.shape[axis] - 1, tail)
    return np.take(v, np.arange(v.shape[axis] - n, v.shape[axis]), axis=axis).mean(axis=axis)


def settling_rows(curves: np.ndarray, tol: float, tail: float) -> np.ndarray:
    """Settling time of each row of ``curves`` (R, T + 1), steps 0..T; int64 (R,)."""
    t_len = curves.shape[1]
    level = settled_level(curves, tail)[:, None]
    outside = np.abs(curves - level) > tol + _SLACK
    # One past the last step outside the band; 0 when no step is outside.
    last_out = t_len - 1 - np.argmax(outside[:, ::-1], axis=1)
    return np.where(outside.any(axis=1), last_out + 1, 0).astype(np.int64)


def settling_time(curve, tol: float = 0.02, tail: float = 0.1) -> int:
    """Settling time of one curve.

    Parameters
    ----------
    curve : (T + 1,) array_like of float
        Metric at steps 0..T, as a fraction in [0, 1].
    tol : float
        Half-width of the band, a fraction (0.02 = 2 percentage points).
    tail : float
        Fraction of the run whose mean is the settled level L (:func:`settled_level`).

    Returns
    -------
    int
        The first step t with ``|curve[s] - L| <= tol`` for all ``s >= t``: 0 if the whole curve is
        in the band, T + 1 if even the last value is outside it (never settles).
    """
    c = np.asarray(curve, dtype=np.float64)
    if c.ndim != 1 or c.size == 0:
        raise ValueError("curve must be a non-empty 1-D array")
    if not np.all(np.isfinite(c)):
        raise ValueError("curve contains non-finite values")
    return int(settling_rows(c[None, :], tol, tail)[0])


def settling_time_ci(
    curves, tol: float = 0.02, tail: float = 0.1, n_boot: int = 1000, seed: int = 0, level: float = 0.95
) -> tuple[int, float, float]:
    """Settling time of the replication-mean curve with a bootstrap percentile interval.

    Parameters
    ----------
    curves : (R, T + 1) array_like of float
        One curve per replication, steps 0..T (fractions in [0, 1]).
    tol, tail : float
        As in :func:`settling_time`.
    n_boot : int
        Bootstrap replicates; each resamples the R rows with replacement and takes the settling
        time of their mean curve.
    seed : int
        Seed of ``numpy.random.Generator(PCG64(seed))``.
    level : float
        Coverage of the percentile interval.

    Returns
    -------
    (point, lo, hi) : (int, float, float)
        ``point`` = settling time of the mean of all rows; ``lo``/``hi`` = the ``(1 - level) / 2`` and
        ``(1 + level) / 2`` percentiles of the bootstrap distribution (steps).

    Notes
    -----
    The settling time is a last-exit statistic, and a resampled mean curve is about sqrt(2) times
    noisier than the mean curve itself. When the per-run noise divided by sqrt(R) is not well below
    ``tol / 3``, late excursions out of the band make the bootstrap distribution (and the interval)
    lie later than ``point``. A ``point`` outside ``[lo, hi]`` therefore means "too few replications
    for this band", not a bug.
    """
    c = np.asarray(curves, dtype=np.float64)
    if c.ndim != 2 or c.shape[0] == 0 or c.shape[1] == 0:
        raise ValueError("curves must be a non-empty 2-D array (replications, steps)")
    if not np.all(np.isfinite(c)):
        raise ValueError("curves contain non-finite values")
    _check_level(level)
    if n_boot < 1:
        raise ValueError("n_boot must be >= 1")
    n_rep = c.shape[0]
    point = int(settling_rows(c.mean(axis=0, keepdims=True), tol, tail)[0])
    rng = np.random.Generator(np.random.PCG64(seed))
    boots = np.empty(n_boot, dtype=np.int64)
    for start in range(0, n_boot, _CHUNK):
        nb = min(_CHUNK, n_boot - start)
        draw = rng.integers(0, n_rep, size=(nb, n_rep))
        # A resampled mean curve is a weighted sum of rows, weights = draw counts / R: a matrix
        # product instead of materialising (nb, R, T).
        flat = (draw + n_rep * np.arange(nb)[:, None]).ravel()
        counts = np.bincount(flat, minlength=nb * n_rep).reshape(nb, n_rep).astype(np.float64)
        means = (counts @ c) / n_rep
        boots[start : start + nb] = settling_rows(means, tol, tail)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(boots, [alpha, 1.0 - alpha])
    return point, float(lo), float(hi)


def bootstrap_mean_ci(
    values, n_boot: int = 1000, seed: int = 0, level: float = 0.95
) -> tuple[float, float, float]:
    """Mean of per-replication values with a bootstrap percentile interval.

    Parameters
    ----------
    values : (R,) array_like of float
    n_boot, seed, level
        As in :func:`settling_time_ci`.

    Returns
    -------
    (mean, lo, hi) : floats
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 1 or v.size == 0:
        raise ValueError("values must be a non-empty 1-D array")
    if not np.all(np.isfinite(v)):
        raise ValueError("values contain non-finite values")
    _check_level(level)
    if n_boot < 1:
        raise ValueError("n_boot must be >= 1")
    rng = np.random.Generator(np.random.PCG64(seed))
    boots = np.empty(n_boot, dtype=np.float64)
    for start in range(0, n_boot, _CHUNK):
        nb = min(_CHUNK, n_boot - start)
        boots[start : start + nb] = v[rng.integers(0, v.size, size=(nb, v.size))].mean(axis=1)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(boots, [alpha, 1.0 - alpha])
    return float(v.mean()), float(lo), float(hi)
