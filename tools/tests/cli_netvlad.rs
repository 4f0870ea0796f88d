//! `--global netvlad` end to end on the `tiny` scenario (seed 7, simulated here, about 15 s;
//! or `RELOC_PDR_TINY`): `build-map --global netvlad --global-model M` records M's sha256 and
//! no VLAD vocabulary, `localize` refuses the map without M or with another model (exit 1, no
//! poses written) and localizes with it. M is the tiny NetVLAD-interface model of
//! `core/tests/data/tiny_netvlad.py` (a mean-colour descriptor, a weak retriever: the test
//! checks the plumbing, not retrieval quality). Needs the shared XFeat model and
//! `.deps/onnx-venv` (skipped with a message without them, outside CI).

use std::path::Path;

use reloc_pdr_core::features::runtime::sha256_file;
use reloc_pdr_core::shared_data::shared_path;

#[path = "support/run_cli.rs"]
mod run_cli;
use run_cli::reloc;

#[path = "../../core/tests/support/tiny_netvlad.rs"]
mod tiny_netvlad;
use tiny_netvlad::build_tiny_netvlad;

#[path = "support/tiny_scene.rs"]
mod tiny_scene;
use tiny_scene::tiny_scenario;

fn s(p: &Path) -> &str {
    p.to_str().expect("utf8")
}

#[test]
fn a_netvlad_map_localizes_with_its_model_only() {
    let Some(xfeat) = shared_path("models/xfeat.onnx") else {
        eprintln!("RELOC_PDR_SHARED is unset: skipping");
        return;
    };
    let dir = tempfile::tempdir().expect("tmp");
    let Some(model) = build_tiny_netvlad(dir.path(), 8, None) else {
        return;
    };
    let Some(other) = build_tiny_netvlad(dir.path(), 16, None) else {
        return;
    };
    let tiny = tiny_scenario(dir.path());
    let map = dir.path().join("netvlad.db");
    let o = reloc(&[
        "build-map",
        "--colmap",
        s(&tiny.join("mapping/colmap")),
        "--images",
        s(&tiny.join("mapping/images")),
        "--tags",
        s(&tiny.join("world/tags.csv")),
        "--feature-model",
        s(&xfeat),
        "--global",
        "netvlad",
        "--global-model",
        s(&model),
        "--out",
        s(&map),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let info = reloc(&["map-info", s(&map), "--json"]);
    assert!(info.status.success());
    let j: serde_json::Value = serde_json::from_slice(&info.stdout).expect("json");
    assert_eq!(j["global_model"]["name"], "netvlad");
    assert_eq!(
        j["global_model"]["sha256"].as_str(),
        Some(sha256_file(&model).expect("sha").as_str())
    );
    let stored = reloc_pdr_maps::store::Map::open(&map).expect("open");
    assert_eq!(stored.blob("global_vocabulary").expect("blob"), None);
    assert_eq!(stored.global_descriptors().expect("globals").len(), 66);

    let queries = tiny.join("query/images.csv");
    let localize = |extra: &[&str], out: &Path| {
        let mut args = vec![
            "localize",
            "--map",
            s(&map),
            "--images",
            s(&queries),
            "--every",
            "6",
            "--feature-model",
            s(&xfeat),
            "--out",
            s(out),
        ];
        args.extend_from_slice(extra);
        reloc(&args)
    };
    let refused = dir.path().join("refused.txt");
    for (extra, needle) in [
        (vec![], "--global-model"),
        (vec!["--global-model", s(&other)], "use the map's model"),
    ] {
        let o = localize(&extra, &refused);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(err.contains(needle), "want `{needle}` in: {err}");
        assert!(!refused.exists(), "poses written by a refused run");
    }

    let poses = dir.path().join("poses.txt");
    let o = localize(&["--global-model", s(&model)], &poses);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    println!("{}", String::from_utf8_lossy(&o.stdout));
    let localized = std::fs::read_to_string(&poses)
        .expect("poses")
        .lines()
        .count();
    // 18 queries; with every third query, 28 of 35 localized (VLAD: 31 of 35).
    assert!(localized >= 9, "{localized} of 18 queries localized");
}
