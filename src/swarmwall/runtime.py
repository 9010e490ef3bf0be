"""The one place that sets how many threads the numba kernels and torch use, and how OpenMP waits.

Policy (the same for the CLI, library users, the environments, the examples and the tests):

- OpenMP threads wait passively (``OMP_WAIT_POLICY=PASSIVE``) unless the user set the variable.
  Spinning workers make every parallel kernel launch wait for a time slice whenever other
  processes share the cores; passive waiting costs microseconds per launch on an idle machine.
  :func:`configure` runs on ``import swarmwall`` (every entry point imports the package first), so
  it precedes the first kernel launch; a program that imported torch before swarmwall has already
  started torch's OpenMP runtime and must set the variable itself.
- A row-parallel kernel runs with at most one numba thread per row (:func:`row_threads`): surplus
  threads only wait at the kernel's barrier. Kernels that parallelise over robots use them all.
- A policy call runs with ``POLICY_THREADS`` torch threads (:func:`torch_threads`): the policy
  alternates with the step kernels, and torch's workers would keep spinning on the cores the
  kernels need; one thread also makes recorded evaluations independent of how a BLAS splits work.
- Everything else uses :func:`threads` for a block (restored afterwards) or :func:`set_threads` in a
  worker process that does nothing else (a Ray task).

numba's thread count is per calling thread, torch's per process. torch is only touched when
something already imported it, so the core never imports torch. Measurements: docs/benchmarks.md.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

POLICY_THREADS = 1


def configure() -> None:
    """Passive OpenMP waiting unless ``OMP_WAIT_POLICY`` is already set."""
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def _numba():
    import numba

    return numba


def _torch():
    return sys.modules.get("torch")


def _clamp_numba(n: int) -> int:
    return max(1, min(int(n), _numba().config.NUMBA_NUM_THREADS))


def _clamp_torch(n: int) -> int:
    # torch starts every thread asked for (100,000 of them crash the process); more than the
    # cores numba may use only oversubscribes them
    return _clamp_numba(n)


def set_threads(numba: int | None = None, torch: int | None = None) -> None:
    """Set the numba (clamped to ``NUMBA_NUM_THREADS``) and torch thread counts for good;
    None leaves a setting as it is."""
    if numba is not None:
        _numba().set_num_threads(_clamp_numba(numba))
    t = _torch()
    if torch is not None and t is not None:
        t.set_num_threads(_clamp_torch(torch))


@contextlib.contextmanager
def threads(numba: int | None = None, torch: int | None = None) -> Iterator[None]:
    """Run a block with these numba / torch thread counts (None: leave as is), restored after."""
    nb = _numba()
    t = _torch()
    nb_before = nb.get_num_threads()
    t_before = t.get_num_threads() if t is not None else None
    nb_want = nb_before if numba is None else _clamp_numba(numba)
    t_want = t_before if torch is None or t is None else _clamp_torch(torch)
    if nb_want != nb_before:
        nb.set_num_threads(nb_want)
    if t_want != t_before:
        t.set_num_threads(t_want)
    try:
        yield
    finally:
        if nb_want != nb_before:
            nb.set_num_threads(nb_before)
        if t_want != t_before:
            t.set_num_threads(t_before)


def torch_threads(n: int | None = POLICY_THREADS) -> contextlib.AbstractContextManager:
    """A block with ``n`` torch intra-op threads (None: leave torch's setting alone)."""
    return threads(torch=n)


def row_threads(rows: int, wide: bool = False) -> contextlib.AbstractContextManager:
    """A row-parallel kernel launch over ``rows`` rows: at most one numba thread per row, unless the
    kernel is ``wide`` (parallel over robots), which uses every thread."""
    current = _numba().get_num_threads()
    if wide or rows >= current:
        return contextlib.nullcontext()
    return threads(numba=rows)
