//! Locating the shared real datasets (`../shared` in CI) for tests and examples.
//!
//! The folder comes from the environment variable `RELOC_PDR_SHARED`. When it is unset, tests
//! that need real data skip (and say so); when it is set but a file is missing they fail, so that
//! CI cannot pass without running them.

use std::path::PathBuf;

/// Name of the environment variable that points at the shared data folder.
pub const SHARED_ENV: &str = "RELOC_PDR_SHARED";

/// The path of `relative` inside the shared folder, or `None` when `RELOC_PDR_SHARED` is unset.
///
/// # Panics
/// When `RELOC_PDR_SHARED` is set and `relative` does not exist there: a test that needs the
/// data must not silently pass without it.
pub fn shared_path(relative: &str) -> Option<PathBuf> {
    let Some(root) = std::env::var_os(SHARED_ENV) else {
        eprintln!("{SHARED_ENV} is not set: skipping the test that needs {relative}");
        return None;
    };
    let path = PathBuf::from(root).join(relative);
    assert!(
        path.exists(),
        "{SHARED_ENV} is set but {} does not exist: the shared data is missing",
        path.display()
    );
    Some(path)
}
