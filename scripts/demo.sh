#!/usr/bin/env bash
# Installs what is missing (scripts/setup.sh), then runs the most complete pipeline that exists on
# the built-in default scenario (`corridor`, the paper's Table I setting):
#   simulate -> run (PDR) -> eval against the markers and against the ground-truth trajectory.
# Usage: scripts/demo.sh [OUT_DIR] (default out/demo). Results: OUT_DIR/eval-*/table.md and plots.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
source scripts/env.sh
OUT=${1:-out/demo}
SCENARIO=${SCENARIO:-corridor}
SEED=${SEED:-1}
mkdir -p "$OUT"
step() { echo; echo "[demo] $*" >&2; }

step "simulating the '$SCENARIO' scenario (seed $SEED) into $OUT/scenario"
"$RELOC_PDR" simulate --scenario "$SCENARIO" --seed "$SEED" --out "$OUT/scenario"

step "PDR on the walk's IMU"
"$RELOC_PDR" run --imu "$OUT/scenario/query/imu.csv" --out "$OUT/pdr.csv" --tum "$OUT/pdr.tum"

step "evaluation against the marker points (PDR in its own frame: --align start)"
"$RELOC_PDR" eval --reference "$OUT/scenario/query/markers.csv" \
  --estimate "$OUT/pdr.csv" --label PDR --align start --out "$OUT/eval-markers"

step "evaluation against the ground-truth trajectory"
"$RELOC_PDR" eval --reference "$OUT/scenario/query/groundtruth.tum" \
  --estimate "$OUT/pdr.csv" --label PDR --align start --out "$OUT/eval-groundtruth"

step "done: tables in $OUT/eval-*/table.md, plots in $OUT/eval-*/*.png"
