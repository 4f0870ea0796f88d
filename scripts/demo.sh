#!/usr/bin/env bash
# Installs what is missing (scripts/setup.sh), then runs `reloc-pdr demo` on the built-in
# `corridor` scenario (the paper's Table I setting): simulate -> build-map --tags -> run --map
# --method all -> eval against the markers and the ground-truth trajectory -> report.
# Usage: scripts/demo.sh [OUT_DIR] (default out/demo). Env: SCENARIO (corridor|overcast|night|tiny),
# SEED (1), THREADS (2), ALL=1 for --all-scenarios.
# Results: OUT_DIR/README.md (tables, counts, where the time went), OUT_DIR/metrics.json,
# OUT_DIR/eval-*/ (tables and plots).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
source scripts/env.sh
OUT=${1:-out/demo}
SCENARIO=${SCENARIO:-corridor}
SEED=${SEED:-1}
THREADS=${THREADS:-2}
if [ "${ALL:-0}" = 1 ]; then
  "$RELOC_PDR" demo --all-scenarios --seed "$SEED" --threads "$THREADS" --out "$OUT"
else
  "$RELOC_PDR" demo --scenario "$SCENARIO" --seed "$SEED" --threads "$THREADS" --out "$OUT"
fi
echo "[demo] done: $OUT/README.md" >&2
