//! Builds the tiny `netvlad`-interface model of `core/tests/data/tiny_netvlad.py` with the
//! `.deps/onnx-venv` Python (numpy + onnx). Without the venv the caller skips, except under CI
//! (`CI` set), where that is a failure. Included by the core and tools tests (`#[path]`).

use std::path::{Path, PathBuf};
use std::process::Command;

/// Writes the model (`dim`-D output; input sides fixed to `fixed = (h, w)` when given) to
/// `dir`, or `None` (skip) when the venv is missing outside CI.
pub fn build_tiny_netvlad(
    dir: &Path,
    dim: usize,
    fixed: Option<(usize, usize)>,
) -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf();
    let python = root.join(".deps/onnx-venv/bin/python");
    if !python.exists() {
        let msg = format!(
            "{} is missing: run scripts/setup.sh (it creates .deps/onnx-venv with numpy and onnx)",
            python.display()
        );
        assert!(std::env::var_os("CI").is_none(), "{msg}");
        eprintln!("skipping: {msg}");
        return None;
    }
    let name = match fixed {
        Some((h, w)) => format!("tiny_netvlad_{dim}_{h}x{w}.onnx"),
        None => format!("tiny_netvlad_{dim}.onnx"),
    };
    let out = dir.join(name);
    let script = root.join("core/tests/data/tiny_netvlad.py");
    let mut cmd = Command::new(&python);
    cmd.arg(&script).arg(&out).arg(dim.to_string());
    if let Some((h, w)) = fixed {
        cmd.args([h.to_string(), w.to_string()]);
    }
    let status = cmd.status().expect("python runs");
    assert!(status.success(), "{} failed", script.display());
    Some(out)
}
