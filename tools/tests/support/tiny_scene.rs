//! The `tiny` scenario (seed 7) for the CLI tests that build a map from it: `RELOC_PDR_TINY`
//! when set, else simulated into the test's folder (about 15 s). Needs the including test to
//! have `mod run_cli` (`support/run_cli.rs`).

use std::path::{Path, PathBuf};

use crate::run_cli::reloc;

/// `RELOC_PDR_TINY`, or `reloc-pdr simulate --scenario tiny --seed 7 --out DIR/tiny`.
pub fn tiny_scenario(dir: &Path) -> PathBuf {
    if let Some(p) = std::env::var_os("RELOC_PDR_TINY") {
        return PathBuf::from(p);
    }
    let t = dir.join("tiny");
    let out = t.to_str().expect("utf8");
    let o = reloc(&[
        "simulate",
        "--scenario",
        "tiny",
        "--seed",
        "7",
        "--out",
        out,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    t
}
