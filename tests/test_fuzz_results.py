"""Property-based attack on a results directory: one random mutation of any file it holds (its
bytes, a JSON value or its type, its size, a symbolic link in its place, the same file from a run
of another seed or config), then ``verify`` and a rerun of the command that wrote it.

Whatever the mutation, exactly one of these holds: ``verify`` finds nothing damaged and every result
reads as before (the mutation touched no result); or ``verify`` lists the damage, and the rerun
repairs the directory to results identical to the undamaged run or refuses in one line. Never a
traceback, a hang, a changed result, or a write outside the directory.

``FUZZ_RESULTS_EXAMPLES`` sets the number of examples (the suite runs a few dozen; 500 by hand).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from test_damaged_results import args, cli, tables

EXAMPLES = int(os.environ.get("FUZZ_RESULTS_EXAMPLES", "25"))
EXAMPLE_SECONDS = 120  # one example (copy, verify, rerun, verify) takes a few seconds


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """The run under attack and two foreign runs of the same plan shape (another seed, another
    sensing noise), whose files are copied in by the ``foreign`` mutations."""
    out = {}
    for name, extra in (("ref", ()), ("seed", ("--seed", "1")), ("config", ("--set", "sensing.sigma_d=0.1"))):
        out[name] = tmp_path_factory.mktemp(name) / "out"
        res = cli(args(out[name], *extra))
        assert res.exit_code == 0, res.output
    return out


def _files(root: Path) -> list[str]:
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())


JSON_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**70), 2**70), st.sampled_from([0, -1, 1e12, 10**18, 2**63]),
    st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=8), st.just([1]), st.just({}),
    st.just({"x": 1}), st.just("x" * 300))


@st.composite
def mutations(draw, names: list[str]):
    """(relative path, kind, parameters) of one mutation."""
    rel = draw(st.sampled_from(names))
    kinds = ["flip", "truncate", "random", "empty", "link", "foreign-seed", "foreign-config", "delete"]
    if rel.endswith(".json"):
        kinds += ["json-set"] * 4 + ["json-delete"] * 2  # the typed readers' part, drawn more often
    kind = draw(st.sampled_from(kinds))
    params = {"at": draw(st.floats(0, 1)), "bytes": draw(st.binary(max_size=64)), "value": draw(JSON_VALUES),
              "path": draw(st.lists(st.integers(0, 10**6), min_size=1, max_size=4))}
    return rel, kind, params


def _walk(obj, path: list[int]):
    """(container, key) of a JSON value chosen by ``path`` (indices taken modulo each level's size)."""
    parent, key = None, None
    for i in path:
        if isinstance(obj, dict) and obj:
            parent, key = obj, sorted(obj)[i % len(obj)]
        elif isinstance(obj, list) and obj:
            parent, key = obj, i % len(obj)
        else:
            break
        obj = parent[key]
    return parent, key


def mutate(root: Path, runs: dict[str, Path], victim: Path, rel: str, kind: str, params: dict) -> None:
    p = root / rel
    data = p.read_bytes()
    at = min(int(params["at"] * len(data)), max(len(data) - 1, 0))
    if kind == "flip" and data:
        b = bytearray(data)
        b[at] ^= 1 << (at % 8)
        p.write_bytes(bytes(b))
    elif kind == "truncate":
        p.write_bytes(data[:at])
    elif kind == "random":
        p.write_bytes(params["bytes"])
    elif kind == "empty":
        p.write_bytes(b"")
    elif kind == "delete":
        p.unlink()
    elif kind == "link":
        p.unlink()
        p.symlink_to(victim)
    elif kind.startswith("foreign"):
        shutil.copyfile(runs[kind.split("-")[1]] / rel, p)
    elif kind.startswith("json"):
        doc = json.loads(data)
        parent, key = _walk(doc, params["path"])
        if parent is None:
            doc = params["value"]
        elif kind == "json-set":
            parent[key] = params["value"]
        else:
            del parent[key]
        p.write_text(json.dumps(doc))


class _Hang(Exception):
    pass


@contextlib.contextmanager
def time_limit(seconds: int):
    def alarm(*_):
        raise _Hang(f"no answer in {seconds} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _no_traceback(res) -> None:
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert "Traceback" not in res.output, res.output


def test_any_one_mutation_is_read_as_before_or_refused_then_repaired(runs):
    ref = runs["ref"]
    expected = tables(ref)
    names = _files(ref)

    # no shrinking: each example is a few seconds, and the failing one is reported as drawn
    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
              phases=[Phase.explicit, Phase.generate], suppress_health_check=[HealthCheck.too_slow])
    @given(mutations(names))
    def attack(m):
        rel, kind, params = m
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            out = tmp / "out"
            shutil.copytree(ref, out)
            victim = tmp / "victim.txt"
            victim.write_text("not swarmwall's")
            mutate(out, runs, victim, rel, kind, params)
            with time_limit(EXAMPLE_SECONDS):
                res = cli(["verify", str(out)])
                _no_traceback(res)
                assert res.exit_code in (0, 1), res.output
                if res.exit_code == 0:
                    # nothing damaged: every result reads exactly as before the mutation
                    assert tables(out).keys() == expected.keys()
                    assert all(tables(out)[k].equals(expected[k]) for k in expected), (rel, kind)
                rerun = cli(args(out))
                _no_traceback(rerun)
                if rerun.exit_code == 2:
                    assert len(rerun.output.strip().splitlines()) == 1, rerun.output
                else:
                    assert rerun.exit_code == 0, rerun.output
                    got = tables(out)
                    assert got.keys() == expected.keys() and all(got[k].equals(expected[k]) for k in expected)
                    res = cli(["verify", str(out)])
                    assert res.exit_code == 0, (rel, kind, res.output)
            assert victim.read_text() == "not swarmwall's"
            assert sorted(p.name for p in tmp.iterdir()) == ["out", "victim.txt"]

    attack()
