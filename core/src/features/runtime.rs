//! ONNX Runtime set-up: the one place that loads the runtime library and opens model sessions.
//!
//! The workspace links ort with `load-dynamic`: the shared library is opened at run time from
//! the path in `ORT_DYLIB_PATH` (set by `scripts/env.sh`), falling back to the copy that
//! `scripts/setup.sh` puts in `.deps/` of this checkout. The runtime is initialised once per
//! process; every session is created against that one environment.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::environment::Environment;
use ort::session::Session;
use sha2::{Digest, Sha256};

use crate::{Error, Result};

/// Environment variable naming the ONNX Runtime shared library.
pub const ORT_DYLIB_ENV: &str = "ORT_DYLIB_PATH";

/// File name of the ONNX Runtime library that `scripts/setup.sh` installs into `.deps/`.
pub const ORT_DYLIB_NAME: &str = "libonnxruntime.so.1.31.1";

/// Default number of intra-op threads of a session (the target machine has 2 cores).
pub const DEFAULT_INTRA_THREADS: usize = 2;

/// Intra-op threads of each of `workers` extractors that share this machine's cores (at
/// least 1; 2 cores assumed when the count is unknown).
pub fn intra_threads_per_worker(workers: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(2, usize::from);
    (cores / workers.max(1)).max(1)
}

/// The root of this checkout (the workspace directory), known at compile time.
///
/// Default model and library paths (`.deps/...`) are relative to it, so that the tool and the
/// tests find what `scripts/setup.sh` installed without extra configuration.
pub fn repo_root() -> PathBuf {
    let core = Path::new(env!("CARGO_MANIFEST_DIR"));
    core.parent().unwrap_or(core).to_path_buf()
}

/// The ONNX Runtime library to load: `$ORT_DYLIB_PATH`, else `.deps/libonnxruntime.so.1.31.1`.
pub fn ort_library_path() -> PathBuf {
    match std::env::var_os(ORT_DYLIB_ENV) {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => repo_root().join(".deps").join(ORT_DYLIB_NAME),
    }
}

static ENVIRONMENT: OnceLock<std::result::Result<Environment, String>> = OnceLock::new();

/// Loads ONNX Runtime (once per process) and returns its environment.
///
/// # Errors
/// [`Error::Model`] naming the library path when it does not exist, cannot be loaded, or is a
/// version ort does not support. Later calls return the same error.
pub fn environment() -> Result<&'static Environment> {
    let path = ort_library_path();
    let env = ENVIRONMENT.get_or_init(|| {
        if !path.exists() {
            return Err(format!(
                "ONNX Runtime library not found (set {ORT_DYLIB_ENV}, e.g. `source scripts/env.sh`, \
                 after `scripts/setup.sh` has installed it)"
            ));
        }
        let builder = ort::init_from(&path).map_err(|e| format!("cannot load ONNX Runtime: {e}"))?;
        builder
            .with_name("reloc-pdr")
            .build()
            .map_err(|e| format!("cannot create the ONNX Runtime environment: {e}"))
    });
    env.as_ref().map_err(|m| Error::model(&path, m.clone()))
}

/// Opens the ONNX model at `model` with `intra_threads` intra-op threads (at least 1).
///
/// # Errors
/// [`Error::Model`] when the runtime cannot be loaded, the file is missing, or it is not a
/// valid ONNX model.
pub fn open_session(model: &Path, intra_threads: usize) -> Result<Session> {
    if !model.is_file() {
        return Err(Error::model(model, "model file not found"));
    }
    let env = environment()?;
    let fail = |e: &dyn std::fmt::Display| Error::model(model, format!("cannot open model: {e}"));
    Session::builder(env)
        .map_err(|e| fail(&e))?
        .with_intra_threads(intra_threads.max(1))
        .map_err(|e| fail(&e))?
        // Idle intra-op threads sleep instead of spinning: a spinning pool took the cores
        // from the matching and PnP that follow each extraction.
        .with_intra_op_spinning(false)
        .map_err(|e| fail(&e))?
        .commit_from_file(model)
        .map_err(|e| fail(&e))
}

/// Lower-case hex sha256 of a file (the identity of a model, recorded in maps).
///
/// # Errors
/// [`Error::Io`] naming the file when it cannot be read.
pub fn sha256_file(path: &Path) -> Result<String> {
    let mut file = crate::io::open(path)?;
    let mut hasher = Sha256::new();
    std::io::copy(&mut file, &mut hasher).map_err(|e| Error::io(path, e))?;
    Ok(hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sha256_of_known_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("abc");
        std::fs::write(&p, b"abc").unwrap();
        assert_eq!(
            sha256_file(&p).unwrap(),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn missing_model_is_a_clear_error() {
        let err = open_session(Path::new("/nonexistent/model.onnx"), 1).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("/nonexistent/model.onnx"), "{msg}");
        assert!(msg.contains("not found"), "{msg}");
    }
}
