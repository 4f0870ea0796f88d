//! `reloc-pdr localize` / `eval-loc`: bad input gives a clear error and no output; with a
//! simulated scenario and its map (`RELOC_PDR_LOC_SCENARIO`, `RELOC_PDR_LOC_MAP`, e.g. `tiny`
//! seed 7 and its `build-map --tags` map, too slow to build inside the test), the recall bound
//! and identical poses with 1 and 2 workers.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_reloc-pdr"))
}

#[test]
fn missing_map_and_bad_results_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("poses.txt");
    std::fs::create_dir(dir.path().join("imgs")).unwrap();
    std::fs::write(dir.path().join("imgs/a.png"), b"x").unwrap();
    let res = dir.path().join("r.txt");
    std::fs::write(&res, "a.png 1 0 0 0 1 2 x\n").unwrap();
    let o = bin()
        .args(["eval-loc", "--results"])
        .arg(&res)
        .arg("--scenario")
        .arg(dir.path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("r.txt:1") && err.contains("tz"), "{err}");

    // A map with a scenario does nothing without --align-map, which a COLMAP truth cannot use.
    for (extra, needle) in [
        (
            &["--scenario", "S", "--map", "m.db"][..],
            "--map serves --align-map only",
        ),
        (
            &["--colmap", "M", "--align-map"],
            "--align-map needs --scenario",
        ),
    ] {
        let o = bin()
            .args(["eval-loc", "--results"])
            .arg(&res)
            .args(extra)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(needle),
            "{extra:?}: {err}"
        );
    }

    // `localize` against a map that does not exist: each case fails on its own input first,
    // before the map is opened, and writes nothing.
    let localize = |images: &Path, extra: &[&str]| {
        let o = bin()
            .args(["localize", "--map"])
            .arg(dir.path().join("nope.db"))
            .arg("--images")
            .arg(images)
            .arg("--out")
            .arg(&out)
            .args(extra)
            .output()
            .unwrap();
        assert!(!out.exists(), "{extra:?}: output written");
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let folder = dir.path().join("imgs");
    // A photo listed but missing is named by its line.
    let missing = dir.path().join("images.csv");
    std::fs::write(&missing, "t,file\n0.5,imgs/a.png\n1.0,imgs/b.png\n").unwrap();
    // A prior whose times miss every photo (another walk or clock) would silently localize
    // without it: refused with both spans.
    let timed = dir.path().join("timed.csv");
    std::fs::write(&timed, "t,file\n0.5,imgs/a.png\n1.0,imgs/a.png\n").unwrap();
    let prior = dir.path().join("prior.tum");
    std::fs::write(&prior, "100 0 0 0 0 0 0 1\n101 1 0 0 0 0 0 1\n").unwrap();
    let prior = prior.to_str().unwrap();
    let cases: [(&Path, &[&str], &[&str]); 5] = [
        // The missing map itself.
        (&folder, &[], &["nope.db"]),
        // --prior-radius without --prior (its values: cli_flags).
        (&folder, &["--prior-radius", "3"], &["--prior <PRIOR>"]),
        // A clock offset for a folder, whose photos have no times.
        (
            &folder,
            &["--camera-json", "camera.json"],
            &["--camera-json need photo times"],
        ),
        (&missing, &[], &["images.csv:3", "`imgs/b.png`"]),
        (
            &timed,
            &["--prior", prior],
            &[
                "no photo falls in its time span",
                "100.000..101.000 s",
                "0.500..1.000 s",
            ],
        ),
    ];
    for (images, extra, needles) in cases {
        let (ok, err) = localize(images, extra);
        assert!(
            !ok && needles.iter().all(|n| err.contains(n)) && !err.contains("panicked"),
            "{extra:?}: {err}"
        );
    }
}

#[test]
fn results_named_unlike_the_truth_are_refused_not_counted_as_lost() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model");
    std::fs::create_dir(&model).unwrap();
    std::fs::write(
        model.join("cameras.txt"),
        "1 PINHOLE 640 480 500 500 320 240\n",
    )
    .unwrap();
    std::fs::write(
        model.join("images.txt"),
        "1 1 0 0 0 0 0 0 1 db/a.png\n\n2 1 0 0 0 1 0 0 1 db/b.png\n\n",
    )
    .unwrap();
    std::fs::write(model.join("points3D.txt"), "").unwrap();
    let eval = |results: &str| {
        let res = dir.path().join("poses.txt");
        std::fs::write(&res, results).unwrap();
        bin()
            .args(["eval-loc", "--results"])
            .arg(&res)
            .arg("--colmap")
            .arg(&model)
            .output()
            .unwrap()
    };
    // Names relative to another folder: nothing would match, which is not "0 % recall".
    let o = eval("a.png 1 0 0 0 0 0 0\nb.png 1 0 0 0 -1 0 0\n");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success()
            && err.contains("none of its 2 image names")
            && err.contains("`a.png`")
            && err.contains("`db/a.png`"),
        "{err}"
    );
    // One of two without truth: counted out, with a warning; the other is scored.
    let o = eval("db/a.png 1 0 0 0 0 0 0\nb.png 1 0 0 0 -1 0 0\n");
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("1 of 2 results have no ground truth") && err.contains("`b.png`"),
        "{err}"
    );
    assert!(
        out.contains("1 of 1 queries localized; median error 0.000"),
        "{out}"
    );
    // With `localize`'s log beside the results, its queries that have truth are the
    // denominator (here db/b.png was given and not localized; x.png has no truth).
    std::fs::write(
        dir.path().join("poses_log.csv"),
        "name,inliers\ndb/a.png,90\ndb/b.png,3\nx.png,80\n",
    )
    .unwrap();
    let o = eval("db/a.png 1 0 0 0 0 0 0\n");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("1 of 2 queries localized"), "{out}");
    std::fs::remove_file(dir.path().join("poses_log.csv")).unwrap();
    // Nothing localized: no median to give.
    let o = eval("");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && out.contains("median error n/a"),
        "{out}"
    );
}

#[test]
fn scenario_recall_bound() {
    let (Some(scn), Some(map)) = (
        std::env::var_os("RELOC_PDR_LOC_SCENARIO").map(PathBuf::from),
        std::env::var_os("RELOC_PDR_LOC_MAP").map(PathBuf::from),
    ) else {
        eprintln!("skipped: set RELOC_PDR_LOC_SCENARIO and RELOC_PDR_LOC_MAP (a simulated scenario and its map)");
        return;
    };
    assert!(
        scn.join("query/images.csv").is_file(),
        "{} is not a scenario",
        scn.display()
    );
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("poses.txt");
    let o = bin()
        .args(["localize", "--every", "6", "--map"])
        .arg(&map)
        .arg("--images")
        .arg(scn.join("query/images.csv"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json = dir.path().join("recall.json");
    let o = bin()
        .args(["eval-loc", "--align-map", "--results"])
        .arg(&out)
        .arg("--scenario")
        .arg(&scn)
        .arg("--map")
        .arg(&map)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    println!("{}", String::from_utf8_lossy(&o.stdout));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let r = v["recall"][1][2].as_f64().unwrap();
    // Measured on tiny seed 7 (all photos): 73.8 % at (0.5 m, 5 deg).
    assert!(r >= 0.6, "recall at (0.5 m, 5 deg) {r}");

    // Reproducible: two workers (each query on whichever is free, one intra-op thread each)
    // give the same poses, byte for byte, as one worker with two intra-op threads.
    let out2 = dir.path().join("poses2.txt");
    let o = bin()
        .args(["localize", "--every", "6", "--threads", "2", "--map"])
        .arg(&map)
        .arg("--images")
        .arg(scn.join("query/images.csv"))
        .arg("--out")
        .arg(&out2)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (a, b) = (
        std::fs::read_to_string(&out).unwrap(),
        std::fs::read_to_string(&out2).unwrap(),
    );
    assert!(!a.is_empty());
    assert_eq!(a, b, "poses with 1 and 2 workers differ");
}
