//! Flags outside their domain (numbers, and values the library parses: feature kinds, global
//! descriptors, shard specs, camera specs): clap refuses them before any file is read, naming the flag (usage
//! error, exit 2); the domain's edge value is taken (the command then fails on its missing
//! input files instead).

use std::path::Path;
use std::process::Command;

/// Each subcommand with its required arguments (files that do not exist).
fn base(cmd: &str, dir: &Path) -> Vec<String> {
    let p = |name: &str| dir.join(name).display().to_string();
    let mut args = vec![cmd.to_string()];
    let pairs: Vec<(&str, String)> = match cmd {
        "run" => vec![("--imu", p("imu.csv")), ("--out", p("traj.csv"))],
        "calibrate" => vec![
            ("--imu", p("imu.csv")),
            ("--reference", p("markers.csv")),
            ("--out-config", p("cfg.toml")),
        ],
        "eval" => vec![
            ("--reference", p("markers.csv")),
            ("--estimate", p("traj.csv")),
            ("--out", p("report")),
        ],
        "localize" => vec![
            ("--map", p("map.db")),
            ("--images", p("images")),
            ("--out", p("poses.txt")),
        ],
        "build-map" => vec![
            ("--colmap", p("sparse")),
            ("--images", p("images")),
            ("--out", p("map.db")),
        ],
        "pairs" => vec![("--images", p("images")), ("--out", p("pairs.txt"))],
        "degrade-photos" => vec![
            ("--images", p("images.csv")),
            ("--groundtruth", p("gt.tum")),
            ("--out", p("degraded")),
        ],
        "demo" => vec![("--scenario-dir", p("scenario")), ("--out", p("report"))],
        _ => unreachable!("{cmd}"),
    };
    for (flag, value) in pairs {
        args.push(flag.into());
        args.push(value);
    }
    args
}

/// A valid `--camera` spec.
const PINHOLE: &str = "PINHOLE,640,480,500,500,320,240";

/// A flag case: subcommand, extra arguments, flag, a bad value, its message, the domain's edge
/// value.
type FlagCase<'a> = (&'a str, &'a [&'a str], &'a str, &'a str, &'a str, &'a str);

fn run(args: &[String]) -> (Option<i32>, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_reloc-pdr"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn flags_outside_their_domain_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let positive = "must be a positive number";
    let non_negative = "must be 0 or a positive number";
    let at_least_one = "must be at least 1";
    #[rustfmt::skip]
    let cases: &[FlagCase] = &[
        ("run", &[], "--rate", "0", positive, "1e-3"),
        ("run", &[], "--rate", "nan", positive, "100"),
        ("calibrate", &[], "--rate", "-100", positive, "50"),
        ("eval", &["--associate", "nearest"], "--t-max-diff", "0", positive, "1e-6"),
        ("eval", &[], "--end-hold", "-1", non_negative, "0"),
        ("eval", &[], "--time-offset", "inf", "must be a finite number", "-2.5"),
        ("eval", &[], "--phone-ahead", "nan", non_negative, "0"),
        ("eval", &[], "--standstill", "-1", non_negative, "0"),
        ("localize", &["--prior", "p.tum"], "--prior-radius", "-1", positive, "0.1"),
        ("localize", &["--prior", "p.tum"], "--prior-radius", "nan", positive, "3"),
        ("localize", &[], "--top-k", "0", at_least_one, "1"),
        ("localize", &[], "--max-cluster", "-2", at_least_one, "1"),
        ("localize", &[], "--alias-distance", "0", positive, "0.5"),
        ("localize", &[], "--alias-angle", "-5", positive, "5"),
        ("localize", &[], "--pnp-threshold", "0", positive, "0.5"),
        ("localize", &[], "--every", "0", at_least_one, "1"),
        ("localize", &[], "--threads", "0", at_least_one, "1"),
        ("localize", &[], "--query-keypoints", "0", at_least_one, "1"),
        ("localize", &[], "--ransac-points", "3", "0 (all) or at least 4", "0"),
        ("localize", &[], "--ransac-iterations", "0", "not in 1..", "1"),
        ("localize", &[], "--ambiguity-distance", "-1", non_negative, "0"),
        ("localize", &[], "--camera", "PINHOLE,640", "expected MODEL,WIDTH,HEIGHT", PINHOLE),
        ("run", &["--map", "m.db"], "--threads", "0", at_least_one, "1"),
        ("run", &["--map", "m.db"], "--photo-tolerance", "-0.1", non_negative, "0"),
        ("run", &["--map", "m.db"], "--top-k", "0", at_least_one, "1"),
        ("run", &["--map", "m.db"], "--max-cluster", "0", at_least_one, "1"),
        ("run", &["--map", "m.db"], "--pnp-threshold", "inf", positive, "4"),
        ("run", &["--map", "m.db"], "--ambiguity-distance", "nan", non_negative, "0"),
        ("run", &["--map", "m.db"], "--camera", "FOO,1,2,3", "`FOO` is not supported", PINHOLE),
        ("build-map", &[], "--tag-size", "0", positive, "0.16"),
        ("build-map", &[], "--workers", "0", at_least_one, "1"),
        ("build-map", &[], "--max-keypoints", "0", at_least_one, "1"),
        ("build-map", &[], "--pairs-per-image", "-1", at_least_one, "1"),
        ("build-map", &[], "--features", "orb", "unknown local feature `orb`", "superpoint"),
        ("build-map", &[], "--global", "bow", "unknown global descriptor `bow`", "netvlad"),
        ("build-map", &[], "--shard", "3/2", "need 1 <= K <= N", "2/2"),
        ("build-map", &[], "--shard", "x", "expected K/N", "1/1"),
        ("pairs", &[], "--top", "0", at_least_one, "1"),
        ("pairs", &[], "--max-keypoints", "1.5", "is not a whole number", "1"),
        ("pairs", &[], "--workers", "0", at_least_one, "1"),
        ("pairs", &[], "--features", "XFeat", "unknown local feature `XFeat`", "xfeat"),
        ("degrade-photos", &[], "--replace", "1.5", "must be a fraction in [0, 1]", "1"),
        ("degrade-photos", &[], "--black", "-0.5", "must be a fraction in [0, 1]", "0"),
        ("degrade-photos", &[], "--min-distance", "nan", non_negative, "0"),
        ("demo", &[], "--threads", "0", at_least_one, "1"),
        ("demo", &[], "--size", "10x10", "each side must be 16..=8192 pixels", "16x16"),
    ];
    for &(cmd, extra, flag, bad, message, edge) in cases {
        let mut args = base(cmd, dir.path());
        args.extend(extra.iter().map(|s| s.to_string()));
        args.extend([flag.to_string(), bad.to_string()]);
        let (code, err) = run(&args);
        let named = format!("invalid value '{bad}' for '{flag} <");
        assert_eq!(code, Some(2), "{cmd} {flag} {bad}: {err}");
        assert!(
            err.contains(&named) && err.contains(message),
            "{cmd} {flag} {bad}: want `{named}` and `{message}` in: {err}"
        );
        *args.last_mut().unwrap() = edge.to_string();
        let (_, err) = run(&args);
        assert!(
            !err.contains("invalid value") && !err.contains("panicked"),
            "{cmd} {flag} {edge} refused: {err}"
        );
    }
    // The blackout pair: a start before the walk, and an empty stretch.
    for (start, length) in [("-1", "5"), ("0", "0")] {
        let mut args = base("degrade-photos", dir.path());
        args.extend(["--blackout-start", start, "--blackout-length", length].map(String::from));
        let (code, err) = run(&args);
        assert_eq!(code, Some(2), "{start} {length}: {err}");
        assert!(err.contains("invalid value"), "{err}");
    }
    // A tag family without tags to detect.
    let mut args = base("build-map", dir.path());
    args.extend(["--tag-family", "tag16h5"].map(String::from));
    let (code, err) = run(&args);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--tags <TAGS>|--tag-size <TAG_SIZE>"), "{err}");
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        0,
        "no output file or folder written"
    );
}
