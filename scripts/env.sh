# Sourced by the scripts: environment for running the tool from this checkout.
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$ROOT/.deps/libonnxruntime.so.1.31.1}"
export RELOC_PDR="$ROOT/target/release/reloc-pdr"
