#!/usr/bin/env bash
# Train the RL-FSM hybrid's Q-network with three seeds (SEEDS), then evaluate every seed against the SM
# on the same replications. TRAIN_STEPS=500000 is the paper's budget (hours per seed on 2 cores);
# the default here is a short first run, and the tests use a tiny one.
set -euo pipefail
TRAIN_STEPS=${TRAIN_STEPS:-20000}
REPS=${REPS:-10}
STEPS=${STEPS:-1000}
OUT=${OUT:-runs/seeds}
SEEDS=${SEEDS:-0-2}
JOBS=${JOBS:-}  # seeds trained at once (default: one process per core; 1: one after the other here)
SET=${SET:-}    # extra --set options, e.g. "--set rl.eval_every=1000"

# One run per seed in $OUT/seed-N; rerun the same command to resume.
swarmwall train --seeds "$SEEDS" --steps "$TRAIN_STEPS" --out "$OUT" ${JOBS:+--jobs "$JOBS"} $SET

# Every seed and the SM on the same replications: per-seed scores, the across-seed IQM with
# stratified-bootstrap 95% CIs, and the probability that RL improves on the SM.
swarmwall evaluate --policy "$OUT" --cases 1,3 --reps "$REPS" --steps "$STEPS" --out "$OUT/eval"
ls "$OUT/eval"
