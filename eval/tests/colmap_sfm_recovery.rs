//! `scripts/colmap_sfm.sh` when COLMAP's mapper splits the images into several models: models
//! that share images are merged (`model_merger` + `bundle_adjuster`), and otherwise the images
//! are matched anew and mapped again. COLMAP's split is not reproducible on demand, so these
//! tests put a stand-in `colmap` first on `PATH`: a shell script that records each call and
//! answers as COLMAP would (model folders, `images.txt` headers with an image count).

use std::path::Path;
use std::process::Command;

/// The stand-in. Mapper attempt `k` writes models of `k + 1` and 1 images (read from the
/// `images` file in each model folder); `model_merger` succeeds when `MERGE_OK` is 1, giving 4
/// images; every call is appended to `calls.log` in the state folder.
const FAKE_COLMAP: &str = r##"#!/usr/bin/env bash
state=$FAKE_STATE
cmd=$1; shift
echo "$cmd" >> "$state/calls.log"
arg() { local want=$1; shift; while [ $# -gt 0 ]; do [ "$1" = "$want" ] && { echo "$2"; return; }; shift; done; }
case $cmd in
  mapper)
    n=$(( $(grep -c '^mapper$' "$state/calls.log") + 1 ))
    out=$(arg --output_path "$@")
    mkdir -p "$out/0" "$out/1"
    echo "$n" > "$out/0/images"; echo 1 > "$out/1/images" ;;
  model_merger)
    [ "$MERGE_OK" = 1 ] || exit 1
    echo 4 > "$(arg --output_path "$@")/images" ;;
  model_converter)
    echo "# Number of images: $(cat "$(arg --input_path "$@")/images"), mean observations per image: 1" \
      > "$(arg --output_path "$@")/images.txt" ;;
esac
exit 0
"##;

/// Runs the script on 4 blank images with the stand-in; returns (success, stderr, calls).
fn run_script(merge_ok: bool) -> (bool, String, Vec<String>) {
    let dir = tempfile::tempdir().expect("tmp");
    let bin = dir.path().join("bin");
    let images = dir.path().join("images");
    let state = dir.path().join("state");
    for d in [&bin, &images, &state] {
        std::fs::create_dir_all(d).expect("mkdir");
    }
    for i in 0..4 {
        std::fs::write(images.join(format!("{i}.png")), b"").expect("image");
    }
    let fake = bin.join("colmap");
    std::fs::write(&fake, FAKE_COLMAP).expect("fake colmap");
    Command::new("chmod")
        .arg("+x")
        .arg(&fake)
        .status()
        .expect("chmod");
    let path = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/colmap_sfm.sh");
    let out = dir.path().join("sfm");
    let o = Command::new("bash")
        .arg(&script)
        .arg(&images)
        .arg(&out)
        .env("PATH", path)
        .env("FAKE_STATE", &state)
        .env("MERGE_OK", if merge_ok { "1" } else { "0" })
        .output()
        .expect("run colmap_sfm.sh");
    let calls = std::fs::read_to_string(state.join("calls.log")).unwrap_or_default();
    let exported = std::fs::read_to_string(out.join("model/images.txt")).unwrap_or_default();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned() + &exported;
    (
        o.status.success(),
        stderr,
        calls.lines().map(str::to_owned).collect(),
    )
}

fn count(calls: &[String], cmd: &str) -> usize {
    calls.iter().filter(|c| *c == cmd).count()
}

#[test]
fn split_models_that_share_images_are_merged_and_bundle_adjusted() {
    let (ok, log, calls) = run_script(true);
    assert!(ok, "{log}");
    assert!(log.contains("registered 4 of 4 images"), "{log}");
    assert!(log.contains("/sparse/merged/"), "{log}");
    assert!(log.contains("# Number of images: 4"), "{log}");
    assert_eq!(count(&calls, "mapper"), 1, "{calls:?}");
    assert_eq!(count(&calls, "bundle_adjuster"), 1, "{calls:?}");
    assert_eq!(count(&calls, "database_cleaner"), 0, "{calls:?}");
}

#[test]
fn a_split_that_cannot_be_merged_is_matched_and_mapped_again() {
    let (ok, log, calls) = run_script(false);
    assert!(ok, "{log}");
    assert!(
        log.contains("attempt 1: largest model has 2 of 4 images"),
        "{log}"
    );
    assert!(log.contains("registered 4 of 4 images"), "{log}");
    assert_eq!(count(&calls, "mapper"), 3, "{calls:?}");
    assert_eq!(count(&calls, "database_cleaner"), 2, "{calls:?}");
    assert_eq!(count(&calls, "exhaustive_matcher"), 3, "{calls:?}");
    assert_eq!(count(&calls, "bundle_adjuster"), 0, "{calls:?}");
}
