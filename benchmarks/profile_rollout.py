"""Where the SM rollout kernel's time goes, by compiled function, from a `perf` profile.

numba's compiled code has no symbols `perf` can read, so this maps the sampled instruction
addresses to the functions of the kernel's own library (their addresses in this process, their
sizes from its object code). Two steps, on a machine with `perf`:

    NUMBA_NUM_THREADS=1 perf record -F 4000 -o /tmp/sw.perf python benchmarks/profile_rollout.py run /tmp/sw
    python benchmarks/profile_rollout.py report /tmp/sw /tmp/sw.perf

`run` compiles the kernels afresh into DIR/cache (the object code of a cached kernel is not kept
in memory), writes DIR/kernel.o and DIR/symbols.json, then steps the paper's case 3 (100 x 60, SM)
for `--seconds`; `report` prints each function's share of the samples that fell in the library
(inlined helpers count towards the function they were inlined into; the runtime's reference
counting shows as NRT_incref / NRT_decref). Compilation is sampled too, outside the library.
"""

from __future__ import annotations

import argparse
import bisect
import collections
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path


def run(out: Path, seconds: float, extra: bool) -> None:
    out.mkdir(parents=True, exist_ok=True)
    os.environ["NUMBA_CACHE_DIR"] = str(out / "cache")  # before numba loads: compile afresh
    from swarmwall.config import load_config
    from swarmwall.simulation import Session
    from swarmwall.world import rollout

    cfg = load_config(None, []).replace(**{"world.robots_a": 30, "world.robots_b": 30, "world.arena": 10.0,
                                            "controller.name": "sm", "run.case": 3})
    session = Session(cfg, 100, None, extra=extra)
    session.run(300)
    (lib,) = [cres.library for cres in rollout.rollout_kernel.overloads.values()]
    (out / "kernel.o").write_bytes(lib._get_compiled_object())
    symbols = {}
    for f in lib.get_defined_functions():
        try:
            symbols[f.name] = lib.get_pointer_to_function(f.name)
        except Exception:  # declarations without code
            pass
    (out / "symbols.json").write_text(json.dumps(symbols))
    t0 = time.time()
    while time.time() - t0 < seconds:
        session.run(200)


def report(out: Path, perf_data: Path, top: int) -> None:
    symbols = json.loads((out / "symbols.json").read_text())
    nm = subprocess.run(["nm", "-S", "--defined-only", str(out / "kernel.o")], capture_output=True, text=True,
                        check=True).stdout
    sizes = {p[3]: int(p[1], 16) for p in (line.split() for line in nm.splitlines()) if len(p) == 4}
    ranges = sorted((a, a + sizes[n], n) for n, a in symbols.items() if n in sizes)
    starts = [r[0] for r in ranges]
    ips = subprocess.run(["perf", "script", "-i", str(perf_data), "-F", "ip"], capture_output=True, text=True,
                         check=True).stdout.split()
    counts: collections.Counter = collections.Counter()
    for ip in map(lambda s: int(s, 16), ips):
        k = bisect.bisect_right(starts, ip) - 1
        if k >= 0 and ip < ranges[k][1]:
            counts[ranges[k][2]] += 1
    total = sum(counts.values())
    print(f"{len(ips)} samples, {total} in the kernel's library")
    for name, c in counts.most_common(top):
        print(f"{100 * c / total:6.1f}%  {_label(name)}")


def _label(name: str) -> str:
    """``module.function`` from a mangled numba name (_ZN + length-prefixed parts), else the name."""
    m = re.match(r"(?:cfunc\.)?_ZN(.*)", name)
    if not m:
        return name
    rest, parts = m.group(1), []
    while (d := re.match(r"(\d+)", rest)):
        n = int(d.group(1))
        parts.append(rest[len(d.group(1)):len(d.group(1)) + n])
        rest = rest[len(d.group(1)) + n:]
    return ".".join(parts[-2:]) if parts else name


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("out", type=Path)
    r.add_argument("--seconds", type=float, default=25.0)
    r.add_argument("--extra", action="store_true", help="every metric (default: the paper's)")
    p = sub.add_parser("report")
    p.add_argument("out", type=Path)
    p.add_argument("perf_data", type=Path)
    p.add_argument("--top", type=int, default=15)
    a = ap.parse_args()
    if a.cmd == "run":
        run(a.out, a.seconds, a.extra)
    else:
        report(a.out, a.perf_data, a.top)


if __name__ == "__main__":
    sys.exit(main())
