//! `reloc-pdr localize` / `eval-loc`: bad input gives a clear error and no output; with a
//! simulated scenario and its map (`RELOC_PDR_LOC_SCENARIO`, `RELOC_PDR_LOC_MAP`, e.g. `tiny`
//! seed 7 and its `build-map --tags` map, too slow to build inside the test), the recall bound
//! and identical poses with 1 and 2 workers.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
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

    // A missing map; --prior-radius refused without --prior (its values: cli_flags).
    for (extra, needle) in [
        (&[][..], "nope.db"),
        (&["--prior-radius", "3"], "--prior <PRIOR>"),
    ] {
        let o = bin()
            .args(["localize", "--map"])
            .arg(dir.path().join("nope.db"))
            .arg("--images")
            .arg(dir.path().join("imgs"))
            .arg("--out")
            .arg(&out)
            .args(extra)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(needle) && !err.contains("panicked"),
            "{extra:?}: {err}"
        );
        assert!(!out.exists());
    }

    // A photo listed but missing is named by its line before the map or any photo is read
    // (the map here does not exist either).
    let list = dir.path().join("images.csv");
    std::fs::write(&list, "t,file\n0.5,imgs/a.png\n1.0,imgs/b.png\n").unwrap();
    let o = bin()
        .args(["localize", "--map"])
        .arg(dir.path().join("nope.db"))
        .arg("--images")
        .arg(&list)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("images.csv:3") && err.contains("`imgs/b.png`"),
        "{err}"
    );
    assert!(!out.exists());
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
