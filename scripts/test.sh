#!/usr/bin/env bash
# Installs what is missing (scripts/setup.sh), then runs every test of the workspace, then the
# format and lint checks.
# Tests on real data read ../shared through RELOC_PDR_SHARED (set it to run them; when it is set
# and the data is missing they fail and say so).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
source scripts/env.sh
echo "[test] RELOC_PDR_SHARED=${RELOC_PDR_SHARED:-<unset: real-data tests are skipped>}"
cargo test --release --workspace --no-fail-fast
if cargo fmt --version >/dev/null 2>&1; then
  echo "[test] cargo fmt --check"
  cargo fmt --all -- --check
fi
if cargo clippy --version >/dev/null 2>&1; then
  echo "[test] cargo clippy"
  cargo clippy --release --workspace --all-targets --quiet -- -D warnings
fi
