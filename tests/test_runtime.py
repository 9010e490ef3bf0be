"""The thread policy of swarmwall.runtime: passive OpenMP waiting on import, restored counts."""

from __future__ import annotations

import os
import subprocess
import sys

import numba
import pytest

from swarmwall import runtime


def _policy_seen(env: dict[str, str]) -> str:
    code = "import os, swarmwall; print(os.environ['OMP_WAIT_POLICY'])"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          check=True).stdout.strip()


def test_import_sets_passive_waiting_unless_the_user_chose():
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    assert _policy_seen(env) == "PASSIVE"
    assert _policy_seen({**env, "OMP_WAIT_POLICY": "ACTIVE"}) == "ACTIVE"


def test_threads_sets_and_restores_numba():
    before = numba.get_num_threads()
    with runtime.threads(numba=1):
        assert numba.get_num_threads() == 1
    assert numba.get_num_threads() == before
    with runtime.threads(numba=10_000):  # clamped to the pool numba started with
        assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS
    assert numba.get_num_threads() == before


def test_row_threads_gives_at_most_one_thread_per_row():
    n = numba.get_num_threads()
    with runtime.row_threads(1):
        assert numba.get_num_threads() == 1
    with runtime.row_threads(1, wide=True):
        assert numba.get_num_threads() == n
    with runtime.row_threads(n + 3):
        assert numba.get_num_threads() == n


def test_torch_threads_sets_and_restores_torch():
    torch = pytest.importorskip("torch")
    before = torch.get_num_threads()
    with runtime.torch_threads(1):
        assert torch.get_num_threads() == 1
    with runtime.torch_threads(None):
        assert torch.get_num_threads() == before
    assert torch.get_num_threads() == before
