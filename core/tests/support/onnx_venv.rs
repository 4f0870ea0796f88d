//! Runs a tiny-model script of `core/tests/data` with the `.deps/onnx-venv` Python (numpy +
//! onnx). Without the venv the caller skips, except under CI (`CI` set), where that is a
//! failure. Included by the tests that build tiny ONNX models (`#[path]`).

use std::path::{Path, PathBuf};
use std::process::Command;

/// Runs `core/tests/data/SCRIPT OUT ARGS...` and returns `out`, or `None` (skip) when the venv
/// is missing outside CI.
pub fn build_tiny_model(script: &str, out: PathBuf, args: &[String]) -> Option<PathBuf> {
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
    let script = root.join("core/tests/data").join(script);
    let status = Command::new(&python)
        .arg(&script)
        .arg(&out)
        .args(args)
        .status()
        .expect("python runs");
    assert!(status.success(), "{} failed", script.display());
    Some(out)
}
