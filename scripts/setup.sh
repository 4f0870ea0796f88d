#!/usr/bin/env bash
# Installs what the workspace needs and is missing, then builds it in release mode.
# Idempotent: a second run only checks. Called by scripts/demo.sh and scripts/test.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
DEPS="$ROOT/.deps"
mkdir -p "$DEPS"

log() { echo "[setup] $*" >&2; }

# --- Debian packages -------------------------------------------------------------------------
# Keep this list the single place where system packages are named.
APT_PACKAGES=(pkg-config unzip colmap libopencv-dev clang libclang-dev libsqlite3-dev python3-venv)
missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  log "installing Debian packages: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
fi

# --- ONNX Runtime (from the PyPI wheel; Debian has none) -------------------------------------
ORT_VERSION=1.31.1
ORT_LIB="$DEPS/libonnxruntime.so.$ORT_VERSION"
if [ ! -f "$ORT_LIB" ]; then
  log "fetching onnxruntime==$ORT_VERSION from PyPI"
  tmp=$(mktemp -d)
  python3 -m pip download --quiet --no-deps --only-binary=:all: \
    "onnxruntime==$ORT_VERSION" -d "$tmp"
  whl=$(ls "$tmp"/onnxruntime-*.whl)
  unzip -q -j -o "$whl" "onnxruntime/capi/libonnxruntime.so.$ORT_VERSION" -d "$tmp/lib"
  mv "$tmp/lib/libonnxruntime.so.$ORT_VERSION" "$ORT_LIB"
  rm -rf "$tmp"
fi

# --- GTSAM (PyPI) for the ISAM2 parity test (tools/tests/cli_fusion.rs) -----------------------
# A venv in .deps so the system Python stays untouched; a failure only skips that test.
GTSAM_VERSION=4.3.0
GTSAM_VENV="$DEPS/gtsam-venv"
if ! "$GTSAM_VENV/bin/python" -c "import gtsam" 2>/dev/null; then
  log "installing gtsam==$GTSAM_VERSION into $GTSAM_VENV"
  if ! { python3 -m venv "$GTSAM_VENV" && "$GTSAM_VENV/bin/pip" install --quiet "gtsam==$GTSAM_VERSION"; }; then
    log "warning: gtsam not installed; the GTSAM parity test will be skipped"
  fi
fi

# --- Build -----------------------------------------------------------------------------------
log "building the workspace (release)"
cargo build --release --workspace --quiet
log "done: binary at target/release/reloc-pdr, ONNX Runtime at $ORT_LIB"
