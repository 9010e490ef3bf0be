"""The robustness study of docs/robustness.md: two ``swarmwall sweep`` runs per sensing parameter
(the non-learning controllers, then RL, which needs the shipped policy), one merged figure each.

    python benchmarks/robustness_study.py [OUT]        # default results/robustness

Resumable like every sweep: rerun the same command after an interruption. Cost and design are
stated in docs/robustness.md.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from swarmwall.experiments.param_sweep import param_sweep_figure

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = {
    "sensing.sigma_d": "0,0.1,0.2,0.3,0.5",
    "sensing.p_loss": "0,0.1,0.2,0.3,0.5",
    "sensing.uwb_range": "1,2,3,5,10",
}
# One kernel thread: on this shared 2-core machine a second numba thread mostly waits for a core
# (measured: 7x the CPU time per step at 60 robots under a load of 6).
COMMON = dict(cases="1,3", reps=6, steps=1500, threads=1)
CHEAP = dict(controllers="sm,potential,minimal,crw", **COMMON)
RL = dict(controllers="rl", **COMMON)
METRICS = ("mixing", "coverage_a", "coverage_b", "knn_same", "n_clusters", "gap")


def sweep(out: Path, param: str, values: str, opts: dict) -> pa.Table:
    cmd = [sys.executable, "-m", "swarmwall.cli", "sweep", "--param", param, "--values", values, "--out", str(out)]
    for k, v in opts.items():
        cmd += [f"--{k}"] if v is True else [f"--{k}", str(v)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return pq.read_table(out / "summary.parquet")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", nargs="?", type=Path, default=ROOT / "results" / "robustness", help="output directory")
    out = ap.parse_args().out
    figs = ROOT / "docs" / "figures"
    for param, values in SWEEPS.items():
        name = param.split(".")[-1]
        tables = [sweep(out / name, param, values, CHEAP)]
        try:
            tables.append(sweep(out / f"{name}_rl", param, values, {**RL, "force": True}))
        except subprocess.CalledProcessError:
            print(f"rl sweep of {param} failed (no policy?); the figure leaves rl out", file=sys.stderr)
        table = pa.concat_tables(tables)
        pq.write_table(table, out / f"{name}_all.parquet")
        param_sweep_figure(table, figs / f"robustness_{name}.png", METRICS)
        print(f"{param}: figure {figs / f'robustness_{name}.png'}")


if __name__ == "__main__":
    main()
