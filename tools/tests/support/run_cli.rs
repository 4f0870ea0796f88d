//! Runs the `reloc-pdr` binary of this build with the ONNX Runtime of `.deps` (or
//! `ORT_DYLIB_PATH`); shared by the CLI tests that need the feature network.

use std::path::Path;
use std::process::{Command, Output};

/// `reloc-pdr ARGS`, to be spawned or run.
pub fn reloc_command(args: &[&str]) -> Command {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let ort = std::env::var("ORT_DYLIB_PATH").unwrap_or_else(|_| {
        root.join(".deps/libonnxruntime.so.1.31.1")
            .to_string_lossy()
            .into_owned()
    });
    let mut c = Command::new(env!("CARGO_BIN_EXE_reloc-pdr"));
    c.args(args).env("ORT_DYLIB_PATH", ort);
    c
}

/// `reloc-pdr ARGS`, waited for, its output captured.
pub fn reloc(args: &[&str]) -> Output {
    reloc_command(args).output().expect("run reloc-pdr")
}
