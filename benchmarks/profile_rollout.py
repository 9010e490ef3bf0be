"""Where the SM rollout kernel's time goes, by compiled function, from a `perf` profile.

numba's compiled code has no symbols `perf` can read, so this maps the sampled instruction
addresses to the functions of the kernel's own library (their addresses in this process, their
sizes from its object code). Two steps, on a machine with `perf`:

    NUMBA_NUM_THREADS=1 perf record -F 4000 -o /tmp/sw.perf python benchmarks/profile_rollout.py run /tmp/sw
    python benchmarks/profile_rollout.py report /tmp/sw /tmp/sw.perf

`run` compiles the kernels afresh into DIR/cache (the object code of a cached kernel is not kept
in memory), writes DIR/kernel.o, DIR/symbols.json and DIR/code.bin (the code as loaded), then
steps the paper's case 3 (100 x 60, SM; `--rl`: the shipped policy, every robot deciding every
step) for `--seconds`; `report` prints each function's share of the samples that fell in the library
(inlined helpers count towards the function they were inlined into; the runtime's reference
counting shows as NRT_incref / NRT_decref). Compilation is sampled too, outside the library.
`annotate DIR PERF_DATA NAME` disassembles one function and gives each block of instructions its
share of that function's samples (where an inlined helper's time goes).
"""

from __future__ import annotations

import argparse
import bisect
import collections
import ctypes
import itertools
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path


def run(out: Path, seconds: float, extra: bool, rl: bool) -> None:
    out.mkdir(parents=True, exist_ok=True)
    os.environ["NUMBA_CACHE_DIR"] = str(out / "cache")  # before numba loads: compile afresh
    from swarmwall.config import load_config
    from swarmwall.simulation import Session
    from swarmwall.world import rollout

    if rl:  # bench's RL workload: every robot decides every step
        from swarmwall.rl import table_rollout
        from swarmwall.rl.benchmark import inference_config
        from swarmwall.rl.policy import load_policy

        session = Session(inference_config(300), 100, load_policy(), extra=extra)
        kernel = table_rollout.table_rollout_kernel
    else:
        cfg = load_config(None, []).replace(**{"world.robots_a": 30, "world.robots_b": 30, "world.arena": 10.0,
                                                "controller.name": "sm", "run.case": 3})
        session = Session(cfg, 100, None, extra=extra)
        kernel = rollout.rollout_kernel
    session.run(300)
    (lib,) = [cres.library for cres in kernel.overloads.values()]
    (out / "kernel.o").write_bytes(lib._get_compiled_object())
    sizes = _sizes(out)
    symbols = {f.name: lib.get_pointer_to_function(f.name) for f in lib.get_defined_functions() if f.name in sizes}
    (out / "symbols.json").write_text(json.dumps(symbols))
    with open(out / "code.bin", "wb") as f:  # the loaded code, as it runs, in the order of symbols.json
        for name, addr in symbols.items():
            f.write(ctypes.string_at(addr, sizes[name]))
    t0 = time.time()
    while time.time() - t0 < seconds:
        session.run(200)


def report(out: Path, perf_data: Path, top: int) -> None:
    symbols, sizes = _library(out)
    ranges = sorted((a, a + sizes[n], n) for n, a in symbols.items())
    starts = [r[0] for r in ranges]
    ips = _samples(perf_data)
    counts: collections.Counter = collections.Counter()
    for ip in ips:
        k = bisect.bisect_right(starts, ip) - 1
        if k >= 0 and ip < ranges[k][1]:
            counts[ranges[k][2]] += 1
    total = sum(counts.values())
    print(f"{len(ips)} samples, {total} in the kernel's library")
    for name, c in counts.most_common(top):
        print(f"{100 * c / total:6.1f}%  {_label(name)}")


def _sizes(out: Path) -> dict[str, int]:
    """Each function's size in bytes, from the library's object code."""
    nm = subprocess.run(["nm", "-S", "--defined-only", str(out / "kernel.o")], capture_output=True, text=True,
                        check=True).stdout
    return {p[3]: int(p[1], 16) for p in (line.split() for line in nm.splitlines()) if len(p) == 4}


def _library(out: Path) -> tuple[dict[str, int], dict[str, int]]:
    """The functions `run` found: their addresses in its process, and their sizes."""
    return json.loads((out / "symbols.json").read_text()), _sizes(out)


def _samples(perf_data: Path) -> list[int]:
    """The sampled instruction addresses."""
    out = subprocess.run(["perf", "script", "-i", str(perf_data), "-F", "ip"], capture_output=True, text=True,
                         check=True).stdout
    return [int(ip, 16) for ip in out.split()]


def annotate(out: Path, perf_data: Path, function: str, block: int) -> None:
    """The largest compiled function whose name contains ``function``, disassembled as it was
    loaded, in blocks of ``block`` instructions with each block's share of the function's samples
    (inlined helpers have no names in the code: the blocks locate them)."""
    symbols, sizes = _library(out)
    # each function's start in code.bin (accumulate yields one offset more than there are names)
    offset = dict(zip(symbols, itertools.accumulate([0] + [sizes[n] for n in symbols]), strict=False))
    name = max((n for n in symbols if function in n), key=lambda n: sizes[n])
    addr, size = symbols[name], sizes[name]
    code = (out / "code.bin").read_bytes()[offset[name]:offset[name] + size]
    (out / "function.bin").write_bytes(code)
    hits = collections.Counter(ip for ip in _samples(perf_data) if addr <= ip < addr + size)
    dis = subprocess.run(["objdump", "-D", "-b", "binary", "-m", "i386:x86-64", "--no-show-raw-insn",
                          f"--adjust-vma={addr}", str(out / "function.bin")], capture_output=True, text=True,
                         check=True).stdout
    lines = [(int(m.group(1), 16), m.group(2)) for m in
             (re.match(r"\s*([0-9a-f]+):\s*(.*)", line) for line in dis.splitlines()) if m]
    total = sum(hits.values())
    print(f"{_label(name)}: {total} samples, {len(lines)} instructions")
    for k in range(0, len(lines), block):
        part = lines[k:k + block]
        share = sum(hits[a] for a, _ in part) / max(total, 1)
        print(f"--- {100 * share:5.1f}%  {part[0][0]:x}")
        if share >= 0.01:
            for a, ins in part:
                print(f"{100 * hits[a] / max(total, 1):5.1f} {ins[:90]}")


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
    r.add_argument("--rl", action="store_true", help="the shipped RL policy's rollout (default: the SM's)")
    p = sub.add_parser("report")
    p.add_argument("out", type=Path)
    p.add_argument("perf_data", type=Path)
    p.add_argument("--top", type=int, default=15)
    n = sub.add_parser("annotate")
    n.add_argument("out", type=Path)
    n.add_argument("perf_data", type=Path)
    n.add_argument("function", help="part of the function's name, e.g. _sense_robots")
    n.add_argument("--block", type=int, default=24, help="instructions per block")
    a = ap.parse_args()
    if a.cmd == "run":
        run(a.out, a.seconds, a.extra, a.rl)
    elif a.cmd == "report":
        report(a.out, a.perf_data, a.top)
    else:
        annotate(a.out, a.perf_data, a.function, a.block)


if __name__ == "__main__":
    sys.exit(main())
