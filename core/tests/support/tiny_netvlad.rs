//! Builds the tiny `netvlad`-interface model of `core/tests/data/tiny_netvlad.py`. Included by
//! the core and tools tests (`#[path]`).

use std::path::{Path, PathBuf};

#[path = "onnx_venv.rs"]
mod onnx_venv;

/// Writes the model (`dim`-D output; input sides fixed to `fixed = (h, w)` when given) to
/// `dir`, or `None` (skip) when the venv is missing outside CI.
pub fn build_tiny_netvlad(
    dir: &Path,
    dim: usize,
    fixed: Option<(usize, usize)>,
) -> Option<PathBuf> {
    let (name, mut args) = match fixed {
        Some((h, w)) => (
            format!("tiny_netvlad_{dim}_{h}x{w}.onnx"),
            vec![h.to_string(), w.to_string()],
        ),
        None => (format!("tiny_netvlad_{dim}.onnx"), Vec::new()),
    };
    args.insert(0, dim.to_string());
    onnx_venv::build_tiny_model("tiny_netvlad.py", dir.join(name), &args)
}
