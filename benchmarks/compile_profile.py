"""Where the test suite's time goes to numba: every kernel compiled, in which test and worker, how long.

Most of a cold-cache suite is compiling kernels (each controller's per-step and block-loop kernels
take 20-45 s each). As a pytest plug-in this module records numba's compile events, outermost
only (a kernel's callees count in its time), per test and per process; run as a script it sums
them up: the kernels by compile time, the tests by compile time, and every kernel compiled in more
than one worker (work the warm step, ``tests/warm_kernels.py``, could do once). Compiles in
subprocesses a test starts (the CLI, tutorials) are not seen.

    d=$(mktemp -d)
    XDG_CACHE_HOME=$d PYTHONPATH=benchmarks COMPILE_PROFILE=$d/profile \\
        python -m pytest -q -n 2 --dist loadfile -p compile_profile -p no:cacheprovider
    python benchmarks/compile_profile.py $d/profile

``XDG_CACHE_HOME`` set to an empty directory gives the cold kernel cache of a fresh clone.
"""

from __future__ import annotations

import collections
import glob
import json
import os
import sys
import time


class _Recorder:
    """numba's "numba:compile" events, outermost only, as (test, kernel, seconds)."""

    def __init__(self):
        self.rows: list[tuple[str, str, float]] = []
        self.test = "<collection>"
        self._open: dict[int, tuple[float, int]] = {}
        self._depth = 0

    def on_start(self, ev) -> None:
        self._open[id(ev.data)] = (time.perf_counter(), self._depth)
        self._depth += 1

    def on_end(self, ev) -> None:
        self._depth -= 1
        t0, depth = self._open.pop(id(ev.data), (None, 1))
        if t0 is None or depth:
            return
        fn = getattr(ev.data.get("dispatcher"), "py_func", None)
        name = f"{fn.__module__}.{fn.__qualname__}" if fn is not None else "?"
        self.rows.append((self.test, name, time.perf_counter() - t0))


_REC = _Recorder()


def pytest_configure(config) -> None:
    from numba.core import event

    class Listener(event.Listener):
        def on_start(self, ev):
            _REC.on_start(ev)

        def on_end(self, ev):
            _REC.on_end(ev)

    event.register("numba:compile", Listener())


def pytest_runtest_setup(item) -> None:
    _REC.test = item.nodeid


def pytest_sessionfinish(session) -> None:
    out = os.environ.get("COMPILE_PROFILE")
    if out and _REC.rows:
        os.makedirs(out, exist_ok=True)
        with open(os.path.join(out, f"compiles-{os.getpid()}.json"), "w") as f:
            json.dump(_REC.rows, f)


def summary(folder: str, top: int = 25) -> str:
    """The report of the ``compiles-*.json`` files in ``folder``."""
    rows = []
    for path in sorted(glob.glob(os.path.join(folder, "compiles-*.json"))):
        worker = path.rsplit("-", 1)[1].removesuffix(".json")
        rows += [(worker, *r) for r in json.load(open(path))]
    if not rows:
        return f"no compiles-*.json in {folder}"
    by_kernel = collections.defaultdict(list)
    by_test = collections.defaultdict(float)
    for worker, test, kernel, s in rows:
        by_kernel[kernel].append((worker, s, test))
        by_test[test] += s
    workers = sorted({r[0] for r in rows})
    lines = [f"{sum(r[3] for r in rows):.0f} s of compiling in {len(rows)} compiles, workers "
             + ", ".join(f"{w}: {sum(r[3] for r in rows if r[0] == w):.0f} s" for w in workers), "",
             "kernels by compile time (s, where first compiled):"]
    for kernel, hits in sorted(by_kernel.items(), key=lambda kv: -sum(h[1] for h in kv[1]))[:top]:
        lines.append(f"  {sum(h[1] for h in hits):7.1f}  {kernel.rsplit('.', 1)[-1]}  ({hits[0][2]})")
    lines += ["", "tests by compile time (s):"]
    for test, s in sorted(by_test.items(), key=lambda kv: -kv[1])[:top]:
        lines.append(f"  {s:7.1f}  {test}")
    twice = {k: h for k, h in by_kernel.items() if len({w for w, _, _ in h}) > 1}
    lines += ["", "compiled in more than one worker:" if twice else "no kernel was compiled in two workers"]
    for kernel, hits in sorted(twice.items(), key=lambda kv: -sum(h[1] for h in kv[1])):
        lines.append(f"  {sum(h[1] for h in hits):7.1f}  {kernel.rsplit('.', 1)[-1]}")
    return "\n".join(lines)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit("usage: python benchmarks/compile_profile.py FOLDER (the COMPILE_PROFILE of a run)")
    print(summary(sys.argv[1]))
