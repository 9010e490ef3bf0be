"""Cost per step against the number of robots, one replication, in a proportionally larger arena.

    python benchmarks/bench_scale.py [--out results/bench_scale.json] [--figure docs/figures/scale.png]
                                     [--sizes 60,200,...] [--threshold]

For every N (two equal swarms, case 3, arena side 10 m * sqrt(N / 60) so the density is the paper's)
it times the steps of a ``simulation.Session`` and their sensing share, with all metrics (the paper's and the
extra ones) and
with the paper's only, on all kernel threads; the median of ``--repeats`` timed runs after a warm-up.
``--threshold`` also times the brute-force searches against the cell lists around ``grid_min``
(both give identical results; this only chooses the faster). Results go to a JSON file and a plot.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import time
from pathlib import Path

import numba
import numpy as np

from swarmwall.config import load_config
from swarmwall.simulation import Session

ROOT = Path(__file__).resolve().parents[1]
SIZES = (60, 200, 500, 1000, 2000, 5000, 10_000, 20_000)


def world(n: int, controller: str, sets: tuple[str, ...] = ()):
    return load_config(None, list(sets)).replace(**{
        "world.robots_a": n // 2, "world.robots_b": n - n // 2, "world.arena": 10.0 * math.sqrt(n / 60.0),
        "controller.name": controller, "run.case": 3})


def time_one(n: int, controller: str = "sm", reps: int = 1, extra: bool = True, repeats: int = 5,
             steps: int | None = None, sets: tuple[str, ...] = ()) -> dict:
    """Median seconds per step (total, sensing) of ``reps`` replications of ``n`` robots."""
    steps = steps or max(10, min(200, 200_000 // n))
    session = Session(world(n, controller, sets), reps, extra=extra)
    for _ in range(3):  # compile / load the cache, and leave the initial layout
        session.step()
    start = session.state
    runs = []
    for _ in range(repeats):
        session.reset(start)
        sense0 = session.seconds["sense"]
        t0 = time.perf_counter()
        for _ in range(steps):
            session.step()
        runs.append(((time.perf_counter() - t0) / steps, (session.seconds["sense"] - sense0) / steps))
    total = statistics.median(r[0] for r in runs)
    sensing = statistics.median(r[1] for r in runs)
    return {"robots": n, "controller": controller, "reps": reps, "extra_metrics": extra, "steps": steps,
            "ms_per_step": total * 1e3, "ms_sense": sensing * 1e3, "steps_per_s": 1.0 / total}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench_scale.json")
    ap.add_argument("--figure", type=Path, default=ROOT / "docs" / "figures" / "scale.png")
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threshold", action="store_true", help="also time brute force vs cell lists")
    args = ap.parse_args()
    sizes = [int(x) for x in args.sizes.split(",")]
    rows = []
    for n in sizes:
        for extra in (True, False):
            row = time_one(n, extra=extra, repeats=args.repeats)
            rows.append(row)
            print(f"N = {n:>6} {'all metrics ' if extra else 'paper metrics'}: {row['ms_per_step']:9.3f} ms/step "
                  f"({row['steps_per_s']:8.1f} steps/s), sensing {row['ms_sense']:.3f} ms", flush=True)
    thresh = []
    if args.threshold:
        for n in (60, 100, 160, 250, 400, 1000):
            for reps in (1, 100):
                if reps * n > 40_000:
                    continue
                for gmin, label in ((10**9, "brute"), (1, "grid")):
                    row = time_one(n, reps=reps, repeats=args.repeats, sets=(f"world.grid_min={gmin}",))
                    row["search"] = label
                    thresh.append(row)
                    print(f"threshold N = {n:>5} x {reps:>3} reps, {label:>5}: {row['ms_per_step']:.3f} ms/step",
                          flush=True)
    res = {"rows": rows, "threshold": thresh, "threads": numba.get_num_threads(),
           "machine": platform.processor() or platform.machine(), "python": platform.python_version(),
           "numba": numba.__version__, "numpy": np.__version__,
           "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
           "loadavg_1min": Path("/proc/loadavg").read_text().split()[0] if Path("/proc/loadavg").exists() else None}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    plot(res, args.figure)
    print(f"wrote {args.out} and {args.figure}")


def plot(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for extra, style in ((True, "o-"), (False, "s--")):
        rows = [r for r in res["rows"] if r["extra_metrics"] == extra]
        n = np.array([r["robots"] for r in rows])
        ax.loglog(n, [r["ms_per_step"] for r in rows], style,
                  label="step, all metrics" if extra else "step, paper metrics only")
        if extra:
            ax.loglog(n, [r["ms_sense"] for r in rows], "^:", label="of which sensing")
    n = np.array(sorted({r["robots"] for r in res["rows"]}))
    ref = [r["ms_per_step"] for r in res["rows"] if r["extra_metrics"] and r["robots"] == n[-1]][0]
    ax.loglog(n, ref * n / n[-1], color="0.6", lw=0.8, label="linear in N")
    ax.axhline(10.0, color="r", lw=0.8, ls=":", label="100 steps/s")
    ax.set_xlabel("robots N (two swarms, arena grows with sqrt(N))")
    ax.set_ylabel("ms per step, one replication")
    threads = f"{res['threads']} thread" + ("s" if res["threads"] != 1 else "")
    ax.set_title(f"SM, case 3, {threads}; load average {res['loadavg_1min']}")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
