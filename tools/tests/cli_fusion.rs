//! CLI tests of fusion: `reloc-pdr fuse` on factor logs, and GTSAM ISAM2 parity through
//! `scripts/gtsam_replay.py` (runs when a Python with `gtsam` is found: `RELOC_PDR_GTSAM_PYTHON`,
//! else `.deps/gtsam-venv/bin/python` as installed by scripts/setup.sh, else `python3`; when
//! none imports gtsam the parity test says so and skips, unless `RELOC_PDR_REQUIRE_GTSAM=1`).

use std::path::{Path, PathBuf};
use std::process::Command;

use reloc_pdr_core::fusion::factor_log::write_factor_log;
use reloc_pdr_core::fusion::synthetic::{generate, SyntheticConfig};
use reloc_pdr_core::fusion::{run, FusionConfig, Method};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_reloc-pdr"))
}

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A factor log of the paper model on a synthetic stream, and the engine's smoothed estimate.
fn synthetic_log(dir: &Path, steps: usize, outliers: f64) -> (PathBuf, Vec<[f64; 2]>) {
    let stream = generate(&SyntheticConfig {
        steps,
        outlier_fraction: outliers,
        seed: 5,
        ..SyntheticConfig::default()
    })
    .unwrap();
    let out = run(
        stream.steps,
        &stream.fixes,
        &FusionConfig::default(),
        &[Method::Paper],
        true,
    )
    .unwrap();
    let path = dir.join("factors.csv");
    write_factor_log(&path, out.factor_log.as_ref().unwrap()).unwrap();
    let est = out.methods[0].smoothed.iter().map(|s| [s.x, s.y]).collect();
    (path, est)
}

fn read_estimates(path: &Path) -> Vec<[f64; 2]> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("i,x,y"));
    lines
        .enumerate()
        .map(|(k, l)| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f[0].parse::<usize>().unwrap(), k);
            [f[1].parse().unwrap(), f[2].parse().unwrap()]
        })
        .collect()
}

fn max_gap(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
        .fold(0.0, f64::max)
}

#[test]
fn fuse_replays_a_log_and_prints_timing_json() {
    let dir = tempfile::tempdir().unwrap();
    let (log, engine) = synthetic_log(dir.path(), 900, 0.3);
    let out = dir.path().join("est.csv");
    let o = bin()
        .args(["fuse", "--factor-log"])
        .arg(&log)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stats: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in [
        "n_vars",
        "n_factors",
        "total_update_seconds",
        "median",
        "p90",
        "p99",
        "max",
    ] {
        assert!(stats[key].is_number(), "missing {key}: {stats}");
    }
    assert_eq!(stats["n_vars"], 900);
    // The first fix (just after step 0) is attached when step 1 arrives: 899 updates.
    assert_eq!(stats["n_updates"], 899);
    let est = read_estimates(&out);
    assert!(max_gap(&est, &engine) < 1e-3);
}

#[test]
fn fuse_rejects_a_bad_log_naming_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("bad.csv");
    std::fs::write(
        &log,
        "kind,i,j,z0,z1,s0,s1,robust,c\nprior2,0,,0,0,1,1,none,\nbetween2,0,1,abc,0,1,1,none,\n",
    )
    .unwrap();
    let out = dir.path().join("est.csv");
    let o = bin()
        .args(["fuse", "--factor-log"])
        .arg(&log)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.csv:3") && err.contains("z0"), "{err}");
    assert!(!out.exists());
}

fn gtsam_python() -> Option<PathBuf> {
    let mut candidates = Vec::new();
    if let Ok(p) = std::env::var("RELOC_PDR_GTSAM_PYTHON") {
        candidates.push(PathBuf::from(p));
    }
    candidates.push(repo_root().join(".deps/gtsam-venv/bin/python"));
    candidates.push(PathBuf::from("python3"));
    candidates.into_iter().find(|py| {
        Command::new(py)
            .args(["-c", "import gtsam"])
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false)
    })
}

/// GTSAM ISAM2 parity: the same factor log through `reloc-pdr fuse` and through GTSAM's ISAM2
/// gives positions within 1 mm; both timings are printed (`--nocapture`).
#[test]
fn gtsam_isam2_agrees_within_a_millimetre() {
    let Some(python) = gtsam_python() else {
        assert!(
            std::env::var("RELOC_PDR_REQUIRE_GTSAM").is_err(),
            "RELOC_PDR_REQUIRE_GTSAM is set but no python imports gtsam"
        );
        eprintln!("skipped: no python with gtsam (scripts/setup.sh installs one in .deps)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    for (steps, outliers) in [(600, 0.0), (600, 0.3), (3000, 0.1)] {
        let (log, _) = synthetic_log(dir.path(), steps, outliers);
        let ours = dir.path().join("ours.csv");
        let theirs = dir.path().join("gtsam.csv");
        let o = bin()
            .args(["fuse", "--factor-log"])
            .arg(&log)
            .arg("--out")
            .arg(&ours)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let ours_stats: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let g = Command::new(&python)
            .arg(repo_root().join("scripts/gtsam_replay.py"))
            .arg("--factor-log")
            .arg(&log)
            .arg("--out")
            .arg(&theirs)
            .output()
            .unwrap();
        assert!(g.status.success(), "{}", String::from_utf8_lossy(&g.stderr));
        let gtsam_stats: serde_json::Value = serde_json::from_slice(&g.stdout).unwrap();
        let gap = max_gap(&read_estimates(&ours), &read_estimates(&theirs));
        println!(
            "{steps} steps, {:.0}% outliers: max gap {gap:.3e} m; per-update median/p99 us: \
             reloc-pdr {:.2}/{:.2}, GTSAM ISAM2 {:.1}/{:.1}",
            outliers * 100.0,
            ours_stats["median"].as_f64().unwrap(),
            ours_stats["p99"].as_f64().unwrap(),
            gtsam_stats["median"].as_f64().unwrap(),
            gtsam_stats["p99"].as_f64().unwrap(),
        );
        assert_eq!(ours_stats["n_vars"], gtsam_stats["n_vars"]);
        assert_eq!(ours_stats["n_factors"], gtsam_stats["n_factors"]);
        assert!(gap < 1e-3, "gap {gap} m");
    }
}
