//! An interrupted run leaves no partial output: `build-map` on `tiny` gets SIGTERM (what Slurm
//! and Kubernetes send on preemption) while its map's temporary file is being written; it exits
//! 130, says so, and neither the temporary file nor a map is left. Needs the shared XFeat model
//! (skipped with a message when `RELOC_PDR_SHARED` is unset); about 25 s.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use reloc_pdr_core::shared_data::shared_path;

#[path = "support/run_cli.rs"]
mod run_cli;
use run_cli::reloc_command;

#[path = "support/tiny_scene.rs"]
mod tiny_scene;
use tiny_scene::tiny_scenario;

#[test]
fn sigterm_while_the_map_is_written_leaves_no_file() {
    let Some(xfeat) = shared_path("models/xfeat.onnx") else {
        eprintln!("RELOC_PDR_SHARED is unset: skipping the interrupt test");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let tiny = tiny_scenario(dir.path());
    let out_dir = dir.path().join("out");
    std::fs::create_dir(&out_dir).unwrap();
    let map = out_dir.join("map.db");
    let s = |p: &std::path::Path| p.to_str().unwrap().to_owned();
    let mut child = reloc_command(&[
        "build-map",
        "--colmap",
        &s(&tiny.join("mapping/colmap")),
        "--images",
        &s(&tiny.join("mapping/images")),
        "--tags",
        &s(&tiny.join("world/tags.csv")),
        "--feature-model",
        &s(&xfeat),
        "--out",
        &s(&map),
    ])
    .stdout(Stdio::null())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let tmp = out_dir.join(format!(".map.db.tmp-{}", child.id()));
    let start = Instant::now();
    while !tmp.exists() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "build-map ended before writing its map"
        );
        assert!(start.elapsed() < Duration::from_secs(600), "no map written");
        std::thread::sleep(Duration::from_millis(1));
    }
    let kill = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !map.exists(),
        "the map was finished before the signal came; stderr: {err}"
    );
    assert_eq!(o.status.code(), Some(130), "stderr: {err}");
    assert!(
        err.contains("interrupted: 1 unfinished output file(s) removed"),
        "{err}"
    );
    let left: Vec<_> = std::fs::read_dir(&out_dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}
