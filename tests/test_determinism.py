"""A replication's trajectory depends only on (seed, replication): not on batch, threads or process."""

import subprocess
import sys

import numba
import numpy as np
import pytest

from helpers import tiny_config
from swarmwall import rng, runtime
from swarmwall.simulation import run

STEPS = 150


def _cfg(controller="sm", case=3, **sets):
    extra = [f"{k}={v}" for k, v in sets.items()]
    return tiny_config(f'controller.name="{controller}"', f"run.case={case}", f"run.steps={STEPS}",
                       "run.seed=11", "sensing.p_loss=0.1", *extra, robots=30)


@pytest.fixture(scope="module")
def reference():
    return run(_cfg(), reps=np.arange(100))


@pytest.mark.parametrize("batch", [1, 7])
def test_batch_size_does_not_change_a_replication(reference, batch):
    for start in (0, 42, 93):
        reps = np.arange(start, min(start + batch, 100))
        roll = run(_cfg(), reps=reps)
        np.testing.assert_array_equal(roll.metrics, reference.metrics[reps])
        np.testing.assert_array_equal(roll.final.pos, reference.final.pos[reps])
        np.testing.assert_array_equal(roll.final.heading, reference.final.heading[reps])


def test_thread_count_does_not_change_a_replication(reference):
    for threads in {1, min(2, numba.config.NUMBA_NUM_THREADS)}:
        with runtime.threads(numba=threads):
            roll = run(_cfg(), reps=np.arange(0, 100, 9))
        np.testing.assert_array_equal(roll.final.pos, reference.final.pos[::9])


def test_another_process_gives_the_same_bits(reference):
    code = (
        "import numpy as np, sys; from swarmwall.config import load_config; from swarmwall.simulation import run;"
        f"cfg = load_config(None, ['run.case=3', 'run.steps={STEPS}', 'run.seed=11', 'sensing.p_loss=0.1']);"
        "sys.stdout.buffer.write(run(cfg, reps=np.array([5, 77])).final.pos.tobytes())"
    )
    # a clean environment but for one thread and this process's kernel cache (a cold compile of
    # every kernel would take a minute and test nothing more)
    env = {"NUMBA_NUM_THREADS": "1", "PATH": "", "NUMBA_CACHE_DIR": numba.config.CACHE_DIR}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, check=True, env=env).stdout
    got = np.frombuffer(out, dtype=np.float64).reshape(2, 60, 2)
    np.testing.assert_array_equal(got, reference.final.pos[[5, 77]])


def test_seed_and_replication_change_the_trajectory(reference):
    other = run(_cfg(**{"run.seed": 12}), reps=np.arange(2))
    assert not np.array_equal(other.final.pos, reference.final.pos[:2])
    assert not np.array_equal(reference.final.pos[0], reference.final.pos[1])


def _reference_key(seed, *fields):
    """The documented hash (splitmix64's finaliser chained over the fields), in plain Python."""
    mask, golden = 2**64 - 1, 0x9E3779B97F4A7C15

    def mix(z):
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
        return z ^ (z >> 31)

    h = mix((seed + golden) & mask)
    for x in fields:
        h = mix((h + golden + x) & mask)
    return h


def test_counter_rng_is_a_pure_function_of_its_key():
    fields = [(1, 2, 3, 4, 5, 6), (0, 0, 0, 0, 0, 0), (11, 2**40 + 7, 4999, 59, rng.NOISE, 3)]
    for f in fields:
        assert int(rng.key(*f)) == _reference_key(*f), f
        assert rng.uniform(*f) == ((_reference_key(*f) >> 11) + 0.5) * 2.0**-53
    keys = {rng.key(1, 2, 3, 4, 5, s) for s in range(1000)}
    keys |= {rng.key(1, 2, 3, r, 5, 0) for r in range(1000)}
    assert len(keys) == 1999  # distinct fields give distinct streams (no collisions here)
    u = np.array([rng.uniform(9, 0, t, 0, rng.CRW, 0) for t in range(20000)])
    z = np.array([rng.normal(9, 0, t, 0, rng.CRW, 0) for t in range(20000)])
    assert abs(u.mean() - 0.5) < 0.01 and abs(u.var() - 1 / 12) < 0.005
    assert abs(z.mean()) < 0.03 and abs(z.std() - 1) < 0.02
    assert 0.0 < u.min() and u.max() < 1.0
