#!/usr/bin/env bash
# Sweep one configuration value (here the UWB distance noise) for two controllers and read the
# table and the plot. Any key of the configuration reference can be swept.
set -euo pipefail
REPS=${REPS:-10}
STEPS=${STEPS:-1000}
OUT=${OUT:-runs/noise}

swarmwall sweep --param sensing.sigma_d --values 0,0.1,0.2,0.5 --controllers sm,crw --cases 1 \
  --reps "$REPS" --steps "$STEPS" --out "$OUT"

# summary.md: mean ± std over replications of each metric's final level, one row per cell;
# sweep.png: each metric against the swept value, one line per controller.
cat "$OUT/summary.md"
ls "$OUT/sweep.png"
