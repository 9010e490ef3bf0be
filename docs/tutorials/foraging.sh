#!/usr/bin/env bash
# Walling while foraging: each swarm shuttles between its nest and its food site; on crossing
# trails the swarms meet in the middle. Compare the SM (walls) with the plain walk (no walls),
# and the SM whose walls end with their timer (no nestmate reset).
set -euo pipefail
REPS=${REPS:-10}
STEPS=${STEPS:-5000}
OUT=${OUT:-runs/forage}
TASK="--case crossing-trails --set task.kind=forage --reps $REPS --steps $STEPS --seed 0 --force"

swarmwall simulate --controller sm  $TASK --out "$OUT/sm"
swarmwall simulate --controller crw $TASK --out "$OUT/crw"
swarmwall simulate --controller sm  $TASK --set controller.nestmate_reset=false --out "$OUT/sm-timer-only"
# Each run prints a task table (round trips, throughput, mixing, wall lifetime); the same numbers
# are columns of its metrics.parquet.
