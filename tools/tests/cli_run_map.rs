//! End to end on `tiny` from the command line: `simulate` (seed 7, 320x240 to keep the test
//! short) -> `build-map --tags` -> `run --map --method all` -> the fused trajectory against the
//! phone's true trajectory, with a bound on Ours' RMSE, and `localize --matcher lighterglue`
//! on the same map; plus bad input of `run --map` failing clearly without output. Needs the XFeat model (`scripts/setup.sh`) and ONNX Runtime
//! (`source scripts/env.sh`); skips with a message when the model is missing.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use reloc_pdr_core::features::lighterglue;
use reloc_pdr_eval::estimate::load_estimate;
use reloc_pdr_eval::evaluate::{evaluate, EvalConfig};
use reloc_pdr_eval::reference::read_tum_reference;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_reloc-pdr"))
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("run reloc-pdr")
}

fn ok(o: &Output, what: &str) {
    assert!(
        o.status.success(),
        "{what} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn p(path: &Path) -> &str {
    path.to_str().expect("utf8 path")
}

/// `run --map` on a query folder (`imu.csv`, `images.csv`) with a summary JSON, plus `extra`.
fn run_map(query: &Path, map: &Path, out: &Path, summary: &Path, extra: &[&str]) -> Output {
    let (imu, images) = (query.join("imu.csv"), query.join("images.csv"));
    let mut argv = vec![
        "run",
        "--imu",
        p(&imu),
        "--map",
        p(map),
        "--images",
        p(&images),
        "--out",
        p(out),
        "--summary-json",
        p(summary),
    ];
    argv.extend_from_slice(extra);
    run(&argv)
}

fn model() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../.deps/models/xfeat.onnx")
}

fn rmse(reference: &Path, estimate: &Path) -> (f64, f64) {
    let r = read_tum_reference(reference).expect("reference");
    let e = load_estimate(estimate, None).expect("estimate");
    let cfg = EvalConfig {
        end_hold_s: 0.0,
        ..EvalConfig::default()
    };
    let ev = evaluate(&r, &[e], &cfg).expect("evaluate");
    (ev.results[0].stats.rmse, ev.results[0].stats.max)
}

#[test]
fn tiny_end_to_end_fused_rmse_bound() {
    if !model().is_file() || std::env::var_os("ORT_DYLIB_PATH").is_none() {
        eprintln!("skipped: needs .deps/models/xfeat.onnx and ORT_DYLIB_PATH (scripts/setup.sh, source scripts/env.sh)");
        return;
    }
    let dir = tempfile::tempdir().expect("tmp");
    let sc = dir.path().join("tiny");
    ok(
        &run(&[
            "simulate",
            "--scenario",
            "tiny",
            "--seed",
            "7",
            "--size",
            "320x240",
            "--out",
            p(&sc),
        ]),
        "simulate",
    );
    let map = dir.path().join("map.db");
    ok(
        &run(&[
            "build-map",
            "--colmap",
            p(&sc.join("mapping/colmap")),
            "--images",
            p(&sc.join("mapping/images")),
            "--tags",
            p(&sc.join("world/tags.csv")),
            "--out",
            p(&map),
        ]),
        "build-map",
    );
    let out = dir.path().join("run");
    let obs = dir.path().join("obs.csv");
    let factor_log = dir.path().join("factors.csv");
    let summary = dir.path().join("summary.json");
    let o = run_map(
        &sc.join("query"),
        &map,
        &out,
        &summary,
        &[
            "--method",
            "all",
            "--observations-out",
            p(&obs),
            "--factor-log",
            p(&factor_log),
            "--threads",
            "2",
        ],
    );
    ok(&o, "run --map");
    let stderr = String::from_utf8_lossy(&o.stderr);
    eprintln!("{stderr}");
    assert!(stderr.contains("real-time factor"), "{stderr}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary")).expect("json");
    let localized = s["live"]["localized"].as_u64().expect("localized");
    assert!(localized >= 20, "only {localized} photos localized");
    let gt = sc.join("query/groundtruth.tum");
    let (pdr, _) = rmse(&gt, &out.join("pdr.csv"));
    let (dw, _) = rmse(&gt, &out.join("dw.csv"));
    let ours_model = reloc_pdr_core::fusion::FusionConfig::default().model;
    let ours_file = match ours_model {
        reloc_pdr_core::fusion::FusionModel::Paper => "ours-paper.csv",
        reloc_pdr_core::fusion::FusionModel::Heading => "ours-heading.csv",
    };
    let (ours, ours_max) = rmse(&gt, &out.join(ours_file));
    eprintln!(
        "tiny 320x240: RMSE pdr {pdr:.3} m, dw {dw:.3} m, ours {ours:.3} m (max {ours_max:.3} m)"
    );
    assert!(ours < 0.5, "Ours RMSE {ours:.3} m");
    assert!(ours < pdr, "Ours {ours:.3} vs PDR {pdr:.3}");

    // The live run's factor log replays through `fuse` to its paper-graph trajectory.
    let fused = dir.path().join("fused.csv");
    ok(
        &run(&["fuse", "--factor-log", p(&factor_log), "--out", p(&fused)]),
        "fuse the live factor log",
    );
    let columns = |path: &Path, skip: usize| -> Vec<[f64; 2]> {
        std::fs::read_to_string(path)
            .expect("csv")
            .lines()
            .skip(1)
            .map(|l| {
                let f: Vec<f64> = l.split(',').map(|v| v.parse().expect("number")).collect();
                [f[skip], f[skip + 1]]
            })
            .collect()
    };
    let (live_xy, fused_xy) = (columns(&out.join("ours-paper.csv"), 2), columns(&fused, 1));
    assert_eq!(live_xy.len(), fused_xy.len());
    let gap = live_xy
        .iter()
        .zip(&fused_xy)
        .map(|(a, b)| (a[0] - b[0]).abs().max((a[1] - b[1]).abs()))
        .fold(0.0, f64::max);
    assert!(gap < 1e-5, "fuse replay {gap} m from the live paper graph");

    // Every fix carries the PnP geometry's sigma, and the fusion uses it.
    let fixes = reloc_pdr_core::fusion::read_observations(&obs)
        .expect("observations")
        .fixes;
    assert!(!fixes.is_empty());
    assert!(
        fixes
            .iter()
            .all(|f| f.position_sigma_m.is_some_and(|s| s > 0.0 && s < 1.0)),
        "a fix without a PnP sigma"
    );

    // The observations file replays the same fusion through `run --observations`.
    let replay = dir.path().join("replay.csv");
    ok(
        &run(&[
            "run",
            "--imu",
            p(&sc.join("query/imu.csv")),
            "--observations",
            p(&obs),
            "--out",
            p(&replay),
        ]),
        "run --observations",
    );
    let (again, _) = rmse(&gt, &replay);
    // Live, a fix reaches the fusion after its step (with the next); the file replay gives it
    // before: same nodes and factors, the gate sees one step less drift, so nearly equal.
    eprintln!("replay of the observations: {again:.4} m vs live {ours:.4} m");
    assert!((again - ours).abs() < 0.02, "replay {again} vs live {ours}");

    // Photos the camera left truncated (every 10th) and photos rotated in their pixels (every
    // 10th from the 5th; portrait, so the map camera does not fit them): the live run skips
    // them, warns and counts them, and goes on with the rest.
    let cut = dir.path().join("cut");
    std::fs::create_dir_all(cut.join("images")).expect("mkdir");
    for f in ["images.csv", "camera.json", "imu.csv"] {
        std::fs::copy(sc.join("query").join(f), cut.join(f)).expect("copy");
    }
    let (mut cut_names, mut rotated_names) = (Vec::new(), Vec::new());
    for (i, e) in std::fs::read_dir(sc.join("query/images"))
        .expect("ls")
        .enumerate()
    {
        let src = e.expect("entry").path();
        let dst = cut.join("images").join(src.file_name().expect("name"));
        let bytes = std::fs::read(&src).expect("read");
        if i % 10 == 0 {
            std::fs::write(&dst, &bytes[..bytes.len() / 2]).expect("write");
            cut_names.push(
                dst.file_name()
                    .expect("name")
                    .to_string_lossy()
                    .into_owned(),
            );
        } else if i % 10 == 5 {
            rotated_names.push(
                dst.file_name()
                    .expect("name")
                    .to_string_lossy()
                    .into_owned(),
            );
            image::open(&src)
                .expect("decode")
                .rotate90()
                .save(&dst)
                .expect("write");
        } else {
            std::fs::write(&dst, &bytes).expect("write");
        }
    }
    let cut_summary = dir.path().join("cut_summary.json");
    let o = run_map(&cut, &map, &dir.path().join("cut.csv"), &cut_summary, &[]);
    ok(&o, "run --map with truncated photos");
    let stderr = String::from_utf8_lossy(&o.stderr);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cut_summary).expect("summary"))
            .expect("json");
    let count = |k: &str| {
        s["live"][k]
            .as_u64()
            .unwrap_or_else(|| panic!("{k} in {s}"))
    };
    let (jobs, unreadable, mismatch, cut_localized) = (
        count("jobs"),
        count("unreadable"),
        count("camera_mismatch"),
        count("localized"),
    );
    // The two kinds are counted apart: a truncated frame is unreadable, a rotated one does not
    // fit the camera.
    assert!(unreadable >= 1 && mismatch >= 1, "{s}\n{stderr}");
    assert!(unreadable + mismatch + cut_localized <= jobs, "{s}");
    assert!(cut_localized >= 20, "only {cut_localized} photos localized");
    assert!(
        stderr.contains(&format!(
            "{unreadable} unreadable, {mismatch} not fitting the camera"
        )),
        "{stderr}"
    );
    let skipped = stderr.matches("photo skipped").count() as u64;
    assert_eq!(skipped, unreadable + mismatch, "{stderr}");
    assert_eq!(
        stderr.matches("another aspect ratio").count() as u64,
        mismatch,
        "{stderr}"
    );
    assert!(
        cut_names.iter().any(|n| stderr.contains(n.as_str())),
        "{stderr}"
    );
    assert!(
        stderr.contains("another aspect ratio") && stderr.contains("240x320"),
        "{stderr}"
    );

    // `localize` on the same photos skips the same two kinds, names them, logs them and
    // localizes the rest; a list of only such photos is an error with no output.
    let pick = |names: &[String], n: usize| -> Vec<String> {
        names
            .iter()
            .take(n)
            .map(|f| format!("images/{f}"))
            .collect()
    };
    let all_rows = std::fs::read_to_string(cut.join("images.csv")).expect("csv");
    let row_of = |file: &str| {
        all_rows
            .lines()
            .find(|l| l.ends_with(&format!(",{file}")))
            .unwrap_or_else(|| panic!("{file} not in images.csv"))
            .to_owned()
    };
    let bad: Vec<String> = [pick(&cut_names, 2), pick(&rotated_names, 1)].concat();
    let damaged = |f: &str| {
        cut_names
            .iter()
            .chain(&rotated_names)
            .any(|n| f == format!("images/{n}"))
    };
    let good: Vec<String> = all_rows
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(1))
        .filter(|f| !damaged(f))
        .take(3)
        .map(str::to_owned)
        .collect();
    // A list of these photos' rows of images.csv.
    let write_list = |name: &str, files: &[String]| {
        let rows: Vec<String> = files.iter().map(|f| row_of(f)).collect();
        let list = cut.join(name);
        std::fs::write(&list, format!("t,file\n{}\n", rows.join("\n"))).expect("write");
        list
    };
    let list = write_list("mixed.csv", &[bad.clone(), good].concat());
    let poses = cut.join("mixed_poses.txt");
    let o = run(&[
        "localize",
        "--map",
        p(&map),
        "--images",
        p(&list),
        "--out",
        p(&poses),
    ]);
    ok(&o, "localize with unreadable and rotated photos");
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert!(
        out.contains("2 unreadable, 1 not fitting the camera"),
        "{out}"
    );
    assert_eq!(err.matches("photo skipped").count(), 3, "{err}");
    let log = std::fs::read_to_string(cut.join("mixed_poses_log.csv")).expect("log");
    let skipped_col = |l: &str| l.rsplit(',').next().unwrap_or("").to_owned();
    assert!(
        log.lines().next().is_some_and(|h| h.ends_with(",skipped")),
        "{log}"
    );
    for f in &bad {
        let row = log
            .lines()
            .find(|l| l.starts_with(f.as_str()))
            .expect("logged");
        let want = if pick(&cut_names, 2).contains(f) {
            "unreadable"
        } else {
            "camera_mismatch"
        };
        assert_eq!(skipped_col(row), want, "{row}");
    }
    let poses_text = std::fs::read_to_string(&poses).expect("poses");
    assert!(
        bad.iter().all(|f| !poses_text.contains(f.as_str())),
        "{poses_text}"
    );
    assert!(poses_text.lines().count() >= 2, "{poses_text}");
    let only_bad = write_list("bad.csv", &bad);
    let none = cut.join("bad_poses.txt");
    let o = run(&[
        "localize",
        "--map",
        p(&map),
        "--images",
        p(&only_bad),
        "--out",
        p(&none),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("none of its 3 photos could be used"),
        "{err}"
    );
    assert!(!none.exists());

    // No photo near any step (a zero tolerance): the error says what the photos gave.
    let none = dir.path().join("none.csv");
    let o = run_map(
        &sc.join("query"),
        &map,
        &none,
        &dir.path().join("none.json"),
        &["--photo-tolerance", "0"],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("no reliable fix") && err.contains("(0 of ") && err.contains("0 localized"),
        "{err}"
    );
    assert!(!none.exists());

    // The learned matcher on the same map: LighterGlue localizes every 8th photo as well.
    if lighterglue::default_model_path().is_file() {
        let poses = dir.path().join("lg/poses.txt");
        ok(
            &run(&[
                "localize",
                "--map",
                p(&map),
                "--images",
                p(&sc.join("query/images.csv")),
                "--every",
                "8",
                "--matcher",
                "lighterglue",
                "--out",
                p(&poses),
            ]),
            "localize --matcher lighterglue",
        );
        let json = dir.path().join("lg/recall.json");
        let o = run(&[
            "eval-loc",
            "--results",
            p(&poses),
            "--scenario",
            p(&sc),
            "--map",
            p(&map),
            "--align-map",
            "--json",
            p(&json),
        ]);
        ok(&o, "eval-loc");
        eprintln!("LighterGlue: {}", String::from_utf8_lossy(&o.stdout));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).expect("recall")).expect("json");
        let r = v["recall"][1][2].as_f64().expect("recall (0.5 m, 5 deg)");
        // Measured on every 4th photo: 88.5 % at (0.5 m, 5 deg), as nearest neighbours.
        assert!(r >= 0.7, "LighterGlue recall at (0.5 m, 5 deg) {r}");

        // A missing matcher model, or one given without the matcher: clear errors, no output.
        let none = dir.path().join("lg/none.txt");
        let images = sc.join("query/images.csv");
        for (extra, needle) in [
            (&["--matcher", "lighterglue"][..], "nope.onnx"),
            (&[][..], "--matcher-model needs --matcher lighterglue"),
        ] {
            let mut argv = vec![
                "localize",
                "--map",
                p(&map),
                "--images",
                p(&images),
                "--matcher-model",
                "nope.onnx",
                "--out",
                p(&none),
            ];
            argv.extend_from_slice(extra);
            let o = run(&argv);
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success() && err.contains(needle), "{err}");
            assert!(!none.exists());
        }
    } else {
        assert!(
            std::env::var_os("RELOC_PDR_SHARED").is_none(),
            "{} is missing: run scripts/setup.sh",
            lighterglue::default_model_path().display()
        );
    }
}

#[test]
fn run_map_bad_input_fails_clearly_without_output() {
    let dir = tempfile::tempdir().expect("tmp");
    let imu = dir.path().join("imu.csv");
    std::fs::write(&imu, "t,ax,ay,az,gx,gy,gz\n0,0,0,9.8,0,0,0\n").expect("write");
    let out = dir.path().join("out.csv");
    // --map without --images.
    let o = run(&[
        "run",
        "--imu",
        p(&imu),
        "--map",
        "nope.db",
        "--out",
        p(&out),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--images"));
    // A live option without --map.
    for live in [
        &["--prior"][..],
        &["--early-stop-inliers", "70"],
        &["--matcher", "lighterglue"],
        &["--top-k", "10"],
        &["--photo-tolerance", "0.3"],
    ] {
        let mut argv = vec!["run", "--imu", p(&imu), "--out", p(&out)];
        argv.extend_from_slice(live);
        let o = run(&argv);
        assert!(!o.status.success());
        let needs = format!("{} needs --map", live[0]);
        assert!(String::from_utf8_lossy(&o.stderr).contains(&needs));
    }
    // A missing map.
    let images = dir.path().join("images.csv");
    std::fs::write(&images, "t,file\n").expect("write");
    let o = run(&[
        "run",
        "--imu",
        p(&imu),
        "--map",
        "nope.db",
        "--images",
        p(&images),
        "--out",
        p(&out),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope.db"));
    // A bad photo row names file, line and field.
    let map = dir.path().join("map.db");
    std::fs::write(&map, b"not a map").expect("write");
    std::fs::write(&images, "t,file\nabc,x.png\n").expect("write");
    let o = run(&[
        "run",
        "--imu",
        p(&imu),
        "--map",
        p(&map),
        "--images",
        p(&images),
        "--out",
        p(&out),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("images.csv:2: field `t`"), "{e}");
    assert!(!out.exists(), "no output on failure");
}
