"""A pytest plugin that logs every numba compilation of a test run: which test triggered it, the
function, its exclusive CPU seconds (nested compilations of callees subtracted) and its signature.

    mkdir -p /tmp/compile_log
    PYTHONPATH=benchmarks COMPILE_LOG=/tmp/compile_log python -m pytest -q -n auto --dist loadfile -p compile_log
    python benchmarks/compile_log.py /tmp/compile_log      # totals, per function, and duplicates

Each process (pytest-xdist worker) writes COMPILE_LOG/PID.tsv. Start from cold caches (a fresh
clone) to see what a new user's first `make test` compiles. Measures CPU time, so it holds up on a
loaded machine better than wall time; docs/benchmarks.md has the results.
"""

from __future__ import annotations

import os
import sys
import time
from collections import defaultdict
from pathlib import Path


def _install() -> None:
    from numba.core import event

    out = open(Path(os.environ["COMPILE_LOG"]) / f"{os.getpid()}.tsv", "a", buffering=1)  # noqa: SIM115
    stack: list[list] = []

    class Listener(event.Listener):
        def on_start(self, ev):
            now = time.process_time()
            if stack:
                stack[-1][2] += now - stack[-1][1]
            d = ev.data["dispatcher"]
            stack.append([f"{d.py_func.__module__}.{d.py_func.__qualname__}", now, 0.0, str(ev.data["args"])])

        def on_end(self, ev):
            now = time.process_time()
            name, t0, acc, args = stack.pop()
            if stack:
                stack[-1][1] = now
            out.write(f"{_current['test']}\t{name}\t{acc + now - t0:.3f}\t{args}\n")

    event.register("numba:compile", Listener())


_current = {"test": "<collection>"}
if "COMPILE_LOG" in os.environ and "pytest" in sys.modules:
    _install()


def pytest_runtest_setup(item):
    _current["test"] = item.nodeid


def summarise(folder: Path) -> None:
    rows = [line.rstrip("\n").split("\t") for f in sorted(folder.glob("*.tsv")) for line in f.open()]
    per_fn: dict[str, float] = defaultdict(float)
    per_sig: dict[tuple[str, str], list[float]] = defaultdict(list)
    for _test, fn, sec, sig in rows:
        per_fn[fn] += float(sec)
        per_sig[fn, sig].append(float(sec))
    total = sum(per_fn.values())
    dup = sum(sum(v) * (len(v) - 1) / len(v) for v in per_sig.values() if len(v) > 1)
    print(f"{len(rows)} compilations, {total:.1f} CPU s; the same signature compiled again (in another "
          f"process): {dup:.1f} CPU s")
    for fn, sec in sorted(per_fn.items(), key=lambda kv: -kv[1])[:25]:
        print(f"{sec:8.1f}  {fn}")


if __name__ == "__main__":
    summarise(Path(sys.argv[1]))
