#!/usr/bin/env bash
# Compare controllers on one layout: the SM, the plain random walk and two baselines, on the same
# replications (same seed), then one table of their final coverage and mixing.
# Sizes: REPS and STEPS (the tests run this with tiny ones); OUT is where the runs go.
set -euo pipefail
REPS=${REPS:-20}
STEPS=${STEPS:-3000}
OUT=${OUT:-runs/compare}

for controller in sm crw potential minimal; do
  swarmwall simulate --controller "$controller" --case uniform --reps "$REPS" --steps "$STEPS" \
    --seed 0 --out "$OUT/$controller" --force
done

# Each run wrote metrics.parquet: one row per replication and step.
python - "$OUT" <<'PY'
import sys
from pathlib import Path

import pyarrow.parquet as pq

print(f"{'controller':<10} {'coverage A %':>13} {'coverage B %':>13} {'mixing %':>9}")
for run in sorted(Path(sys.argv[1]).iterdir()):
    t = pq.read_table(run / "metrics.parquet", columns=["step", "coverage_a", "coverage_b", "mixing"])
    cols = {name: t.column(name).to_numpy() for name in t.column_names}
    last = cols["step"] == cols["step"].max()  # every replication's last step
    print(f"{run.name:<10} {100 * cols['coverage_a'][last].mean():13.1f} "
          f"{100 * cols['coverage_b'][last].mean():13.1f} {100 * cols['mixing'][last].mean():9.1f}")
PY
