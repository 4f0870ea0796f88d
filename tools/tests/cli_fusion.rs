//! CLI tests of fusion: `reloc-pdr fuse` on factor logs, and GTSAM ISAM2 parity through
//! `scripts/gtsam_replay.py` (runs when a Python with `gtsam` is found: `RELOC_PDR_GTSAM_PYTHON`,
//! else `.deps/gtsam-venv/bin/python` as installed by scripts/setup.sh, else `python3`; when
//! none imports gtsam the parity test says so and skips, unless `RELOC_PDR_REQUIRE_GTSAM=1`).

use std::path::{Path, PathBuf};
use std::process::Command;

use reloc_pdr_core::fusion::factor_log::write_factor_log;
use reloc_pdr_core::fusion::observations::write_observations;
use reloc_pdr_core::fusion::smoother::NewFactorWeight;
use reloc_pdr_core::fusion::synthetic::{generate, SyntheticConfig};
use reloc_pdr_core::fusion::Fix;
use reloc_pdr_core::fusion::{run, FusionConfig, Method};
use reloc_pdr_core::shared_data::shared_path;
use reloc_pdr_core::trajectory::read_trajectory_csv;
use reloc_pdr_core::Step;
use reloc_pdr_eval::reference::read_humolire;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_reloc-pdr"))
}

/// `reloc-pdr fuse --factor-log LOG --out OUT`.
fn fuse(log: &Path, out: &Path) -> std::process::Output {
    bin()
        .args(["fuse", "--factor-log"])
        .arg(log)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A factor log of the paper model on a synthetic stream, and the engine's smoothed estimate.
fn synthetic_log(
    dir: &Path,
    steps: usize,
    outliers: f64,
    config: &FusionConfig,
) -> (PathBuf, Vec<[f64; 2]>) {
    let stream = generate(&SyntheticConfig {
        steps,
        outlier_fraction: outliers,
        seed: 5,
        ..SyntheticConfig::default()
    })
    .unwrap();
    let out = run(stream.steps, &stream.fixes, config, &[Method::Paper], true).unwrap();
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
    let (log, engine) = synthetic_log(dir.path(), 900, 0.3, &FusionConfig::default());
    let out = dir.path().join("est.csv");
    let o = fuse(&log, &out);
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
    // One update per step from step 1 on (the first fix is attached when step 1 arrives), plus
    // one per step whose fixes passed the innovation gate (the gate reads the marginal after the
    // step's own update): between 899 and 899 + 300 updates.
    let updates = stats["n_updates"].as_u64().unwrap();
    assert!((899..=1199).contains(&updates), "{updates} updates");
    let est = read_estimates(&out);
    // The log holds the solver settings, the first node's initial value and the final
    // convergence pass: `fuse` gives `run`'s estimate bit for bit.
    let gap = max_gap(&est, &engine);
    assert_eq!(gap, 0.0, "fuse vs run: max gap {gap:e} m");
}

#[test]
fn fuse_rejects_a_bad_log_naming_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("bad.csv");
    let out = dir.path().join("est.csv");
    let head = "kind,i,j,z0,z1,s0,s1,robust,c\nprior2,0,,0,0,1,1,none,\n";
    // A row that does not parse, and one the solver refuses, each after blank lines: the
    // error names its file line.
    for (body, at, what) in [
        ("\nbetween2,0,1,abc,0,1,1,none,\n", "bad.csv:4", "z0"),
        (
            "\n\nbetween2,0,2,1,0,1,1,none,\n",
            "bad.csv:5",
            "consecutive",
        ),
    ] {
        std::fs::write(&log, format!("{head}{body}")).unwrap();
        let o = fuse(&log, &out);
        assert_eq!(o.status.code(), Some(1));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(at) && err.contains(what), "{err}");
        assert!(!out.exists());
    }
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
    // GTSAM weighs a new robust factor at the current estimate: both sides use that rule here
    // (`new_factor_weight = at_estimate`; the default of `run` and `fuse` is `least_squares`).
    // The log's `solver` row carries it to `fuse`.
    let mut config = FusionConfig::default();
    config.smoother.new_factor_weight = NewFactorWeight::AtEstimate;
    for (steps, outliers) in [(600, 0.0), (600, 0.3), (3000, 0.1)] {
        let (log, _) = synthetic_log(dir.path(), steps, outliers, &config);
        let ours = dir.path().join("ours.csv");
        let theirs = dir.path().join("gtsam.csv");
        let o = fuse(&log, &ours);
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

#[test]
fn fusion_flags_need_observations() {
    let dir = tempfile::tempdir().unwrap();
    let o = bin()
        .args(["run", "--imu", "none.csv", "--out"])
        .arg(dir.path().join("t.csv"))
        .args(["--fusion", "paper"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--fusion needs --observations"));
    // With observations, a graph model for a method without that graph does nothing.
    let obs = dir.path().join("obs.csv");
    std::fs::write(&obs, "t,x,y,z,qw,qx,qy,qz,inliers\n").unwrap();
    for method in ["pdr", "dw", "all"] {
        let o = bin()
            .args(["run", "--imu", "none.csv", "--out"])
            .arg(dir.path().join("t"))
            .arg("--observations")
            .arg(&obs)
            .args(["--fusion", "heading", "--method", method])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            o.status.code() == Some(1)
                && err.contains("--fusion chooses the graph of --method ours"),
            "{method}: {err}"
        );
    }
}

/// Linear interpolation of a trajectory at time `t` (None outside it).
fn position_at(traj: &[Step], t: f64) -> Option<[f64; 2]> {
    let k = traj.iter().position(|s| s.t >= t)?;
    if k == 0 {
        return (traj[0].t == t).then(|| [traj[0].x, traj[0].y]);
    }
    let (a, b) = (&traj[k - 1], &traj[k]);
    let u = (t - a.t) / (b.t - a.t);
    Some([a.x + u * (b.x - a.x), a.y + u * (b.y - a.y)])
}

/// RMSE and max error of `traj` at the reference points `eval`.
fn marker_errors(traj: &[Step], eval: &[(f64, f64, f64)]) -> (f64, f64, usize) {
    let errs: Vec<f64> = eval
        .iter()
        .filter_map(|(t, x, y)| position_at(traj, *t).map(|p| (p[0] - x).hypot(p[1] - y)))
        .collect();
    let rmse = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
    (rmse, errs.iter().copied().fold(0.0, f64::max), errs.len())
}

/// Evidence 3: real IMU, real markers. On the shared humolire walks the markers at even
/// indices become fixes (an OBS.csv with a level camera at each marker time, 100 inliers, yaw =
/// direction of arrival from the previous fix point, the start position for marker 0: a marker
/// gives no yaw and this uses no odd marker), and every method is evaluated at the odd markers
/// only. `ours-heading-noyaw` is the heading model with `use_fix_yaw = false`.
#[test]
fn real_walks_fused_with_even_markers_evaluated_at_odd_markers() {
    let mut any = false;
    for walk in ["square_2x", "straight", "weinberg_1f"] {
        let Some(dir) = shared_path(&format!("data/humolire/user1/{walk}")) else {
            return;
        };
        any = true;
        let reference = read_humolire(&dir).unwrap();
        let start = &reference.points[0];
        let markers = &reference.points[1..];
        let mut fixes = Vec::new();
        let mut prev = (start.x, start.y);
        let mut eval = Vec::new();
        for (k, m) in markers.iter().enumerate() {
            if k % 2 == 0 {
                fixes.push(Fix {
                    t: m.t,
                    x: m.x,
                    y: m.y,
                    camera_yaw: Some((m.y - prev.1).atan2(m.x - prev.0)),
                    inliers: 100,
                    position_sigma_m: None,
                });
                prev = (m.x, m.y);
            } else {
                eval.push((m.t, m.x, m.y));
            }
        }
        let tmp = tempfile::tempdir().unwrap();
        let obs = tmp.path().join("obs.csv");
        write_observations(&obs, &fixes).unwrap();
        let out = tmp.path().join("all");
        let o = bin()
            .args(["run", "--imu"])
            .arg(&dir)
            .arg("--observations")
            .arg(&obs)
            .args(["--method", "all", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let cfg = tmp.path().join("noyaw.toml");
        std::fs::write(&cfg, "[fusion]\nuse_fix_yaw = false\n").unwrap();
        let noyaw = tmp.path().join("noyaw.csv");
        let o = bin()
            .args(["run", "--imu"])
            .arg(&dir)
            .arg("--observations")
            .arg(&obs)
            .args(["--fusion", "heading", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&noyaw)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let mut rows = Vec::new();
        for (label, path) in [
            ("pdr", out.join("pdr.csv")),
            ("dw", out.join("dw.csv")),
            ("ours-paper", out.join("ours-paper.csv")),
            ("ours-heading", out.join("ours-heading.csv")),
            ("ours-heading-noyaw", noyaw),
        ] {
            let traj = read_trajectory_csv(&path).unwrap();
            let (rmse, max, n) = marker_errors(&traj, &eval);
            println!(
                "{walk}: {label:>18}: RMSE {rmse:.3} m, max {max:.3} m at {n} odd markers ({} fixes)",
                fixes.len()
            );
            rows.push((label, rmse, max));
        }
        let pdr = rows[0].1;
        for (label, rmse, _) in &rows[1..] {
            assert!(
                *rmse < pdr,
                "{walk}: {label} {rmse} not better than PDR {pdr}"
            );
        }
        // The heading model (the default) beats the paper's model on every walk.
        assert!(
            rows[3].1 < rows[2].1,
            "{walk}: heading {} vs paper {}",
            rows[3].1,
            rows[2].1
        );
    }
    assert!(any);
}
